"""Store a paper-scale build's findings as the reference of tests/test_book.py.

Run after ``bash scripts/book.sh``: it merges ``_build/findings/<chapter>.json``
into ``tests/reference/findings.json``. Do this only after a deliberate change
of results, and say in the commit what changed and why.

``--only CHAPTER [CHAPTER ...]`` replaces those chapters' references and keeps
the others (for a chapter executed on its own, at paper scale).

``--spread FOLDER [FOLDER ...]`` stores, instead, the PINNs' spread: the
findings of builds whose PINNs were trained otherwise (another seed, made by
``scripts/pinn_spread.sh``, which writes ``pinn-seed.txt``; or another
perturbation of the training, described in a ``variant.txt``) are compared
with the stored reference, and every figure that moved beyond its kind's
tolerance in one of them is written to ``tests/reference/spread.json`` with
the value each build gave (``tests/findings_compare.py`` says how
``tests/test_book.py`` uses them). With ``--only``, the seed builds need
only those chapters, and the spread of the others is kept as it was; the
builds each chapter's spread was measured over are listed per chapter.
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import findings_compare  # noqa: E402 - the comparison rules of tests/test_book.py

CHAPTERS = ("theory", "plant", "identification", "generalisation", "collocation", "nmpc", "statistics", "robustness",
            "offsetfree", "nonminimum", "nonminimum_study", "rig")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default=str(ROOT / "_build" / "findings"))
    parser.add_argument("out", nargs="?", default=str(ROOT / "tests" / "reference" / "findings.json"))
    parser.add_argument("--only", nargs="+", choices=CHAPTERS, default=None, help="chapters to replace")
    parser.add_argument("--spread", nargs="+", metavar="FOLDER", default=None,
                        help="findings folders of builds with other PINN seeds: store the seed spread instead")
    args = parser.parse_args(argv)
    if args.spread:
        return store_spread([Path(f) for f in args.spread], Path(args.out) if args.out != parser.get_default("out")
                            else ROOT / "tests" / "reference" / "findings.json", args.only)
    folder, out = Path(args.folder), Path(args.out)
    chapters = args.only or CHAPTERS
    missing = [c for c in chapters if not (folder / f"{c}.json").exists()]
    if missing:
        print(f"error: {folder} has no findings of {', '.join(missing)}: run bash scripts/book.sh first", file=sys.stderr)
        return 2
    merged = json.loads(out.read_text()) if args.only and out.exists() else {}
    merged.update({c: json.loads((folder / f"{c}.json").read_text()) for c in chapters})
    merged = {c: merged[c] for c in CHAPTERS if c in merged}
    _write(out, merged)
    print(f"stored {sum(len(merged[c]) for c in chapters)} figures of {len(chapters)} chapter(s) in {out}")
    return 0


def _write(out: Path, payload: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(json.dumps(payload, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)


def store_spread(folders: list, reference_path: Path, only=None) -> int:
    """Write ``spread.json`` beside the reference from the seed builds' findings folders (``only``: those chapters)."""
    if not reference_path.exists():
        print(f"error: {reference_path} is missing: store a reference first", file=sys.stderr)
        return 2
    out = reference_path.with_name("spread.json")
    if only and not out.exists():
        print(f"error: --only: {out} is missing: measure every chapter's spread first", file=sys.stderr)
        return 2
    measured = tuple(only or CHAPTERS)
    reference = json.loads(reference_path.read_text())
    builds, variants = [], []
    for folder in folders:
        missing = [c for c in measured if not (folder / f"{c}.json").exists()]
        if missing:
            print(f"error: {folder} has no findings of {', '.join(missing)}: build every chapter", file=sys.stderr)
            return 2
        seed_file, variant_file = folder / "pinn-seed.txt", folder / "variant.txt"
        if variant_file.exists():  # another perturbation of the PINNs' training, described in words
            variants.append(variant_file.read_text().strip())
        elif seed_file.exists():
            seed = int(seed_file.read_text())
            if seed == 0:
                print(f"error: {folder}: PINN seed 0 is the reference's own; give another seed", file=sys.stderr)
                return 2
            variants.append(f"PINN seed {seed}")
        else:
            print(f"error: {folder} says neither its PINN seed (pinn-seed.txt) nor its variant (variant.txt)",
                  file=sys.stderr)
            return 2
        builds.append({c: json.loads((folder / f"{c}.json").read_text()) for c in measured})
    if len(set(variants)) != len(variants):
        print(f"error: the builds must differ from each other, got {variants}", file=sys.stderr)
        return 2
    kept = json.loads(out.read_text()) if only else {}
    chapters, digests = dict(kept.get("chapters", {})), dict(kept.get("reference", {}))
    # which builds each chapter's spread was measured over (older files name them once, for every chapter)
    over = dict(kept.get("chapter_variants") or {c: kept.get("variants", []) for c in CHAPTERS if c in chapters})
    for c in measured:
        try:
            chapters[c] = findings_compare.seed_dependent(reference[c], [b[c] for b in builds])
        except ValueError as exc:
            print(f"error: {c}: {exc}", file=sys.stderr)
            return 2
        digests[c], over[c] = findings_compare.digest(reference[c]), variants
    order = [c for c in CHAPTERS if c in chapters]
    _write(out, {"variants": sorted({v for c in order for v in over[c]}), "factor": findings_compare.SPREAD_FACTOR,
                 "reference": {c: digests[c] for c in order}, "chapters": {c: chapters[c] for c in order},
                 "chapter_variants": {c: over[c] for c in order}})
    total = sum(len(chapters[c]) for c in measured)
    print(f"stored the spread of {total} seed-dependent figures ({', '.join(f'{c} {len(chapters[c])}' for c in measured)}) "
          f"over {'; '.join(variants)} in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
