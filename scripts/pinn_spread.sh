#!/usr/bin/env bash
# Measure how far the book's figures move with the PINNs' training seed, and store that spread.
#
#   bash scripts/pinn_spread.sh [SEED ...]      (default: seeds 1 2 3; the book itself uses 0)
#
# A trained PINN depends on its seed and, in its last digits and then chaotically through L-BFGS,
# on the CPU that trains it, so another CPU is one more draw of the same spread. For each seed this
# builds the whole book at paper scale with QUADTANK_PINN_SEED=SEED (about as long as scripts/book.sh;
# the cache folder is shared, so only the PINNs and what depends on them are computed again), keeps
# its findings in _build/spread/seed-SEED, and runs the chapters' statement tests on them. Then it
# writes tests/reference/spread.json: every figure that moved beyond its kind's tolerance, with the
# value each seed gave (scripts/store_findings.py --spread; tests/findings_compare.py has the rules).
# Run it after every change of tests/reference/findings.json. It leaves _build/html from the last
# seed's build: run scripts/book.sh again for the book.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
seeds=("$@")
[ ${#seeds[@]} -eq 0 ] && seeds=(1 2 3)
for s in "${seeds[@]}"; do
  if ! [[ "$s" =~ ^[1-9][0-9]{0,8}$ ]]; then
    echo "error: seed: each must be a positive integer (the reference uses 0), got '$s'" >&2
    exit 2
  fi
done
export QUADTANK_CACHE="${QUADTANK_CACHE:-$ROOT/_build/cache}"
folders=()
failed=()
for s in "${seeds[@]}"; do
  echo "== PINN seed $s: building the book at paper scale"
  QUADTANK_PINN_SEED="$s" bash "$ROOT/scripts/book.sh"
  out="$ROOT/_build/spread/seed-$s"
  rm -rf "$out" && mkdir -p "$(dirname "$out")"
  mv "$ROOT/_build/findings" "$out"
  echo "$s" > "$out/pinn-seed.txt"
  folders+=("$out")
  echo "== PINN seed $s: the chapters' statements"
  if ! QUADTANK_FINDINGS="$out" python -m pytest -q tests/test_book.py -p no:cacheprovider \
       -k "not stored_reference and not spread"; then
    failed+=("$s")
  fi
done
python "$ROOT/scripts/store_findings.py" --spread "${folders[@]}"
if [ ${#failed[@]} -gt 0 ]; then
  echo "error: with PINN seed(s) ${failed[*]} a statement of the chapters does not hold: it depends on the seed" >&2
  exit 1
fi
