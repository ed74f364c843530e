"""Speed of grading: what the bubblewrap sandbox costs per submission.

Run with ``python benchmarks/grading_speed.py [--n N] [--jobs J]``. Grades
``N`` copies of the right answer to the ``edmd`` assignment, once with every
kernel in the sandbox and once without (``--no-sandbox``), at the notebook
tests' scale, and prints the wall time per submission of each and their
difference. Every copy must score full marks both ways.
"""

import argparse
import tempfile
import time
from pathlib import Path

import nbformat

from quadtank import course
from quadtank.core import scales

RIGHT = "eigenvalues = [0.9, 0.81, 0.5]\neigenfunction = [0.0, 1.0, -1.0]\n"


def _class(folder: Path, n: int) -> list:
    paths = []
    for i in range(n):
        nb = course.student_notebook("edmd", None, course.variant("edmd"))
        for cell in nb.cells:
            if "answer" in cell.metadata.get("tags", []):
                cell.source = RIGHT
        paths.append(folder / f"s{i:03d}.ipynb")
        nbformat.write(nb, str(paths[-1]))
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=6, help="submissions (6)")
    parser.add_argument("--jobs", type=int, default=1, help="submissions at once (1)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="quadtank-bench-") as tmp:
        paths = _class(Path(tmp), args.n)
        per = {}
        for sandboxed in (True, False):
            settings = course.GradingSettings(timeout=300.0, jobs=args.jobs, scale=scales.FAST, sandbox=sandboxed)
            start = time.perf_counter()
            rows = course.grade("edmd", paths, Path(tmp) / "grades.csv", settings)
            per[sandboxed] = (time.perf_counter() - start) / args.n
            assert all(r["score"] == 6.0 for r in rows), [r["feedback"] for r in rows]
    print(f"{args.n} submissions, {args.jobs} at a time, per submission:")
    print(f"  sandboxed    {per[True]:.2f} s")
    print(f"  no sandbox   {per[False]:.2f} s")
    print(f"  sandbox cost {per[True] - per[False]:+.2f} s")


if __name__ == "__main__":
    main()
