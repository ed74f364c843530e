"""Store a paper-scale build's findings as the reference of tests/test_book.py.

Run after ``bash scripts/book.sh``: it merges ``_build/findings/<chapter>.json``
into ``tests/reference/findings.json``. Do this only after a deliberate change
of results, and say in the commit what changed and why.
"""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHAPTERS = ("theory", "plant", "identification", "nmpc", "statistics")


def main(folder=ROOT / "_build" / "findings", out=ROOT / "tests" / "reference" / "findings.json") -> int:
    folder, out = Path(folder), Path(out)
    missing = [c for c in CHAPTERS if not (folder / f"{c}.json").exists()]
    if missing:
        print(f"error: {folder} has no findings of {', '.join(missing)}: run bash scripts/book.sh first", file=sys.stderr)
        return 2
    merged = {c: json.loads((folder / f"{c}.json").read_text()) for c in CHAPTERS}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(merged, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
    tmp.replace(out)
    print(f"stored {sum(len(v) for v in merged.values())} figures of {len(CHAPTERS)} chapters in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
