#!/usr/bin/env bash
# The whole test suite: unit tests and doctests, every chapter under nbval (fast mode),
# the paper-scale HTML build with warnings as errors, and the built pages in headless Chromium.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
export TQDM_DISABLE=1
t0=$(date +%s)

# the grader runs every submission's kernel in a bubblewrap sandbox; the book's PDF is printed by
# Chromium and read back with poppler's pdftotext
need_debian bwrap bubblewrap "the grader's sandbox"
need_debian chromium chromium "the built pages are checked, and the PDF printed, in headless Chromium"
need_debian pdftotext poppler-utils "the PDF edition is checked with pdftotext"

if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  # the shared-study tests start a PostgreSQL server of their own in a temporary folder
  if [ "$(id -u)" = 0 ]; then
    mkdir -p /etc/postgresql-common/createcluster.d  # no system cluster: nothing is left running
    echo "create_main_cluster = false" > /etc/postgresql-common/createcluster.d/quadtank-no-main.conf
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
  else
    echo "note: PostgreSQL is missing, so its test is skipped (sudo apt-get install postgresql)" >&2
  fi
fi

echo "== 1/4 lint (ruff), unit tests and doctests"
ruff check quadtank tests benchmarks scripts
python -m pytest -q -n 2 tests --ignore=tests/browser --ignore=tests/test_book.py --doctest-modules quadtank \
  -p no:cacheprovider

echo "== 2/4 every chapter under nbval (QUADTANK_FAST=1)"
nbdir="$ROOT/_build/nbval"
rm -rf "$nbdir" && mkdir -p "$nbdir"
for md in book/*.md book/assignments/*.md; do
  if head -n 5 "$md" | grep -q '^jupytext:'; then
    jupytext --quiet --to notebook --output "$nbdir/$(basename "${md%.md}").ipynb" "$md"
  fi
done
(cd "$nbdir" && QUADTANK_FAST=1 QUADTANK_CACHE="$nbdir/cache" python -m pytest -q --nbval-lax --nbval-current-env -n 2 --dist loadfile \
   -p no:cacheprovider --nbval-cell-timeout=900 .)

echo "== 3/4 book build at paper scale (warnings are errors), then the student edition"
bash "$ROOT/scripts/book.sh"
bash "$ROOT/scripts/student.sh"

echo "== 4/4 the book's paper-scale figures against the stored reference, and the built pages in headless Chromium"
QUADTANK_FINDINGS="$ROOT/_build/findings" python -m pytest -q tests/test_book.py -p no:cacheprovider
QUADTANK_HTML="$ROOT/_build/html" QUADTANK_STUDENT_HTML="$ROOT/_build/student/_build/html" \
  QUADTANK_SINGLEHTML="$ROOT/_build/singlehtml" QUADTANK_PDF="$ROOT/_build/pdf/quadtank.pdf" \
  python -m pytest -q -n 2 tests/browser -p no:cacheprovider
echo "== test suite finished in $(( $(date +%s) - t0 )) s"
