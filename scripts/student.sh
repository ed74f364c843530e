#!/usr/bin/env bash
# Build the student edition into _build/student/_build/html: the book with every solution removed.
# It reuses the chapters executed by the last `bash scripts/book.sh`, so run that first.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
executed="$ROOT/_build/jupyter_execute"
if [ ! -d "$executed/book" ]; then
  echo "no executed chapters in $executed: run 'bash scripts/book.sh' first" >&2
  exit 1
fi
stage="$ROOT/_build/student"
rm -rf "$stage" && mkdir -p "$stage"
cp "$ROOT/_config_student.yml" "$stage/_config.yml"
cp "$ROOT/_toc.yml" "$ROOT/references.bib" "$stage/"
cp -r "$ROOT/book" "$ROOT/quadtank" "$stage/"   # quadtank/ for the literalinclude of the NMPC chapter
# every executed chapter replaces its MyST source, outputs included
(cd "$executed" && find book -name '*.ipynb') | while read -r nb; do
  rm -f "$stage/${nb%.ipynb}.md"
  cp "$executed/$nb" "$stage/$nb"
done
start=$(date +%s)
jupyter-book build --all --warningiserror --nitpick --keep-going "$stage"
echo "== student edition built in $(( $(date +%s) - start )) s: open $stage/_build/html/index.html"
