#!/usr/bin/env bash
# Build the student edition into _build/student/_build/html: the book with every solution removed.
# It reads the chapters executed by the last `bash scripts/book.sh` from their cache
# (_build/.jupyter_cache), so run that first; a chapter missing from the cache would run again.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
unset QUADTANK_FAST
export QUADTANK_CACHE="${QUADTANK_CACHE:-$ROOT/_build/cache}"
if [ ! -d "$ROOT/_build/.jupyter_cache" ]; then
  echo "no executed chapters in _build/.jupyter_cache: run 'bash scripts/book.sh' first" >&2
  exit 1
fi
start=$(date +%s)
rm -rf "$ROOT/_build/student"
jupyter-book build --all --warningiserror --nitpick --keep-going "$ROOT" \
  --config "$ROOT/_config_student.yml" --path-output "$ROOT/_build/student"
echo "== student edition built in $(( $(date +%s) - start )) s: open $ROOT/_build/student/_build/html/index.html"
