#!/usr/bin/env bash
# Build the quadtank book into _build/html, executing every chapter at paper scale
# (scripts/execute_chapters.py: the chapters run side by side, one per core), and print its
# PDF edition to _build/pdf/quadtank.pdf.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
# the PDF is printed by Chromium: checked before the long work starts
need_debian chromium chromium "the PDF edition is printed by headless Chromium"
unset QUADTANK_FAST
# trained models and Optuna studies live with the build, so a fresh clone measures the full cost
export QUADTANK_CACHE="${QUADTANK_CACHE:-$ROOT/_build/cache}"
# what each chapter computed and glued, for the paper-scale regression tests (tests/test_book.py)
export QUADTANK_FINDINGS="$ROOT/_build/findings"
start=$(date +%s)
# an empty execution cache: every chapter runs now, at paper scale
rm -rf "$ROOT/_build/html" "$ROOT/_build/singlehtml" "$ROOT/_build/pdf" "$ROOT/_build/.doctrees" "$ROOT/_build/jupyter_execute" "$ROOT/_build/.jupyter_cache" \
  "$QUADTANK_FINDINGS" "$ROOT/_build/execution-times.json"
# every chapter runs now, as many at once as there are cores, into that execution cache ...
python "$ROOT/scripts/execute_chapters.py"
# ... and the build reads them from it
mkdir -p "$ROOT/_build"
jupyter-book build --all --warningiserror --nitpick --keep-going "$ROOT" 2>&1 | tee "$ROOT/_build/jupyter-book.log"
if grep -q "Executing notebook" "$ROOT/_build/jupyter-book.log"; then
  echo "note: the build executed a chapter itself: scripts/execute_chapters.py read it differently from myst-nb" >&2
fi
# the PDF edition: Sphinx's single page, from the same execution cache, printed by Chromium
jupyter-book build --builder singlehtml --warningiserror --nitpick --keep-going "$ROOT" \
  > "$ROOT/_build/singlehtml.log" 2>&1 || { tail -n 40 "$ROOT/_build/singlehtml.log" >&2; exit 1; }
if grep -q "Executing notebook" "$ROOT/_build/singlehtml.log"; then
  echo "note: the single-page build executed a chapter itself" >&2
fi
python "$ROOT/scripts/pdf.py" "$ROOT/_build/singlehtml" "$ROOT/_build/pdf/quadtank.pdf"
echo "== book built in $(( $(date +%s) - start )) s: open $ROOT/_build/html/index.html, or print $ROOT/_build/pdf/quadtank.pdf"
