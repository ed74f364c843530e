#!/usr/bin/env bash
# Measure how far the book's figures move with the PINNs' training seed, and store that spread.
#
#   bash scripts/pinn_spread.sh [SEED ...] [--only CHAPTER ...]
#                                  (default: seeds 1 2 3, the book itself uses 0; every compared chapter)
#
# A trained PINN depends on its seed and, in its last digits and then chaotically through L-BFGS,
# on the CPU that trains it, so another CPU is one more draw of the same spread. For each seed this
# executes the chapters the regression tests compare at paper scale with QUADTANK_PINN_SEED=SEED
# (scripts/execute_chapters.py, no HTML; the cache folder is shared with scripts/book.sh, so only
# the PINNs and what depends on them are computed again), keeps their findings in
# _build/spread/seed-SEED, and runs the chapters' statement tests on them. Then it writes
# tests/reference/spread.json: every figure that moved beyond its kind's tolerance, with the value
# each seed gave (scripts/store_findings.py --spread; tests/findings_compare.py has the rules).
# Run it after every change of tests/reference/findings.json, after scripts/book.sh; with --only, for
# the chapters whose reference changed (the others keep their stored spread).
set -euo pipefail
source "$(dirname "$0")/setup.sh"
all=(theory plant identification generalisation collocation nmpc statistics robustness offsetfree nonminimum nonminimum_study rig)
seeds=()
only=()
while [ $# -gt 0 ]; do
  if [ "$1" = "--only" ]; then
    shift
    only=("$@")
    break
  fi
  seeds+=("$1")
  shift
done
[ ${#seeds[@]} -eq 0 ] && seeds=(1 2 3)
for c in "${only[@]}"; do
  if ! [[ " ${all[*]} " == *" $c "* ]]; then
    echo "error: --only: no compared chapter named '$c'; choose from ${all[*]}" >&2
    exit 2
  fi
done
chapters=("${all[@]}")
tests="not stored_reference and not spread"
if [ ${#only[@]} -gt 0 ]; then
  chapters=("${only[@]}")
  tests="($(printf '%s_statements or ' "${only[@]}" | sed 's/ or $//')) and $tests"
fi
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
  echo "== PINN seed $s: executing the chapters at paper scale"
  out="$ROOT/_build/spread/seed-$s"
  rm -rf "$out" && mkdir -p "$out"
  # the chapters whose findings the regression tests compare (no HTML is built)
  # (their executed notebooks go to a cache of their own: never into the book's)
  QUADTANK_PINN_SEED="$s" QUADTANK_FINDINGS="$out" python "$ROOT/scripts/execute_chapters.py" \
    --only "${chapters[@]}" --execution-cache "$out/.executed" --times "$out/execution-times.json"
  rm -rf "$out/.executed"
  echo "$s" > "$out/pinn-seed.txt"
  folders+=("$out")
  echo "== PINN seed $s: the chapters' statements"
  if ! QUADTANK_FINDINGS="$out" python -m pytest -q tests/test_book.py -p no:cacheprovider \
       -k "$tests"; then
    failed+=("$s")
  fi
done
if [ ${#only[@]} -gt 0 ]; then
  python "$ROOT/scripts/store_findings.py" --spread "${folders[@]}" --only "${only[@]}"
else
  python "$ROOT/scripts/store_findings.py" --spread "${folders[@]}"
fi
if [ ${#failed[@]} -gt 0 ]; then
  echo "error: with PINN seed(s) ${failed[*]} a statement of the chapters does not hold: it depends on the seed" >&2
  exit 1
fi
