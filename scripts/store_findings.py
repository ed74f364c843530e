"""Store a paper-scale build's findings as the reference of tests/test_book.py.

Run after ``bash scripts/book.sh``: it merges ``_build/findings/<chapter>.json``
into ``tests/reference/findings.json``. Do this only after a deliberate change
of results, and say in the commit what changed and why.

``--only CHAPTER [CHAPTER ...]`` replaces those chapters' references and keeps
the others (for a chapter executed on its own, at paper scale).
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHAPTERS = ("theory", "plant", "identification", "nmpc", "statistics", "robustness", "nonminimum")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default=str(ROOT / "_build" / "findings"))
    parser.add_argument("out", nargs="?", default=str(ROOT / "tests" / "reference" / "findings.json"))
    parser.add_argument("--only", nargs="+", choices=CHAPTERS, default=None, help="chapters to replace")
    args = parser.parse_args(argv)
    folder, out = Path(args.folder), Path(args.out)
    chapters = args.only or CHAPTERS
    missing = [c for c in chapters if not (folder / f"{c}.json").exists()]
    if missing:
        print(f"error: {folder} has no findings of {', '.join(missing)}: run bash scripts/book.sh first", file=sys.stderr)
        return 2
    merged = json.loads(out.read_text()) if args.only and out.exists() else {}
    merged.update({c: json.loads((folder / f"{c}.json").read_text()) for c in chapters})
    merged = {c: merged[c] for c in CHAPTERS if c in merged}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(json.dumps(merged, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"stored {sum(len(merged[c]) for c in chapters)} figures of {len(chapters)} chapter(s) in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
