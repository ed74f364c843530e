"""Grading a class on a dask.distributed cluster against grading it on this machine.

Run with ``python benchmarks/grading_cluster.py [--n N] [--workers W]``.
Releases the ``edmd`` assignment to a roster of ``N`` students (each with a
variant of their own), answers every notebook with code that computes the
answer from its own snapshots, lays the class out as
``submitted/<student>/edmd.ipynb``, and grades it twice at the notebook
tests' scale: here with ``--jobs W``, and on a local cluster of ``W``
single-threaded workers. Prints both wall times; the two grade sheets must
be identical, and every submission must score full marks.
"""

import argparse
import tempfile
import time
from pathlib import Path

import nbformat

from quadtank import course
from quadtank.core import scales

RIGHT = """lift = lambda x: np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])
ev, W = np.linalg.eig(toys.edmd(lift(X), lift(Y)).T)
order = np.argsort(-ev.real)
eigenvalues, W = list(ev.real[order]), W.real[:, order]
i = int(np.argmax(np.abs(W[1])))
eigenfunction = list(W[:, i] / W[1, i])
"""


def _class(folder: Path, n: int, secret: str) -> list:
    roster = [f"s{i:03d}" for i in range(n)]
    for path in course.release("edmd", folder / "released", roster, secret=secret):
        nb = nbformat.read(str(path), as_version=4)
        for cell in nb.cells:
            if "answer" in cell.metadata.get("tags", []):
                cell.source = RIGHT
        given = folder / "submitted" / path.parent.name / "edmd.ipynb"
        given.parent.mkdir(parents=True)
        nbformat.write(nb, str(given))
    return roster


def main() -> None:
    from distributed import LocalCluster

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="students (200)")
    parser.add_argument("--workers", type=int, default=2, help="jobs here, and workers of the cluster (2)")
    args = parser.parse_args()
    secret = "benchmark-secret"
    with tempfile.TemporaryDirectory(prefix="quadtank-bench-") as tmp:
        tmp = Path(tmp)
        roster = _class(tmp, args.n, secret)
        base = course.GradingSettings(timeout=300.0, jobs=args.workers, scale=scales.FAST)
        start = time.perf_counter()
        rows = course.grade("edmd", [tmp / "submitted"], tmp / "here.csv", base, students=roster, secret=secret)
        here = time.perf_counter() - start
        assert all(r["score"] == 6.0 for r in rows), [r["feedback"] for r in rows if r["score"] != 6.0][:3]
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            on = course.GradingSettings(timeout=300.0, scale=scales.FAST, scheduler=cluster.scheduler_address)
            start = time.perf_counter()
            course.grade("edmd", [tmp / "submitted"], tmp / "there.csv", on, students=roster, secret=secret)
            there = time.perf_counter() - start
        same = (tmp / "here.csv").read_text() == (tmp / "there.csv").read_text()
    print(f"{args.n} submissions of edmd, every one 6/6; the two sheets identical: {same}")
    print(f"  here, --jobs {args.workers}            {here:7.1f} s  ({here / args.n:.2f} s per submission)")
    print(f"  local cluster, {args.workers} workers     {there:7.1f} s  ({there / args.n:.2f} s per submission)")
    assert same


if __name__ == "__main__":
    main()
