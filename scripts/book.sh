#!/usr/bin/env bash
# Build the quadtank book into _build/html, executing every chapter at paper scale
# (scripts/execute_chapters.py: the chapters run side by side, one per core).
set -euo pipefail
source "$(dirname "$0")/setup.sh"
unset QUADTANK_FAST
# trained models and Optuna studies live with the build, so a fresh clone measures the full cost
export QUADTANK_CACHE="${QUADTANK_CACHE:-$ROOT/_build/cache}"
# what each chapter computed and glued, for the paper-scale regression tests (tests/test_book.py)
export QUADTANK_FINDINGS="$ROOT/_build/findings"
start=$(date +%s)
# an empty execution cache: every chapter runs now, at paper scale
rm -rf "$ROOT/_build/html" "$ROOT/_build/.doctrees" "$ROOT/_build/jupyter_execute" "$ROOT/_build/.jupyter_cache" \
  "$QUADTANK_FINDINGS" "$ROOT/_build/execution-times.json"
# every chapter runs now, as many at once as there are cores, into that execution cache ...
python "$ROOT/scripts/execute_chapters.py"
# ... and the build reads them from it
mkdir -p "$ROOT/_build"
jupyter-book build --all --warningiserror --nitpick --keep-going "$ROOT" 2>&1 | tee "$ROOT/_build/jupyter-book.log"
if grep -q "Executing notebook" "$ROOT/_build/jupyter-book.log"; then
  echo "note: the build executed a chapter itself: scripts/execute_chapters.py read it differently from myst-nb" >&2
fi
echo "== book built in $(( $(date +%s) - start )) s: open $ROOT/_build/html/index.html"
