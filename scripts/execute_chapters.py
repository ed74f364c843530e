"""Execute the book's chapters, several at a time, into the build's execution cache.

``scripts/book.sh`` runs this before ``jupyter-book build``. Each chapter of
``_toc.yml`` that is a notebook runs in a process of its own, two at once (or
one, on one core; ``--jobs`` to change that: see :data:`DEFAULT_JOBS`), the
longest ones first; the executed notebooks go into ``_build/.jupyter_cache`` exactly as
myst-nb's ``execute_notebooks: cache`` would put them there, so the build then
reads every chapter from the cache instead of running them one after another.
A chapter's result does not depend on what runs beside it: every training has
a thread count fixed by the package, and every random draw its own seed.

The cores are split between the chapters that run at once (``QUADTANK_THREADS``,
one each on two cores, and the OpenMP and BLAS thread counts with it), so that
neither a chapter's batch pool nor its matrix products put two threads on a
core that another chapter's work already uses. Chapters that
share the machine still run slower than alone, so a cell's timeout
is the chapter's own (``mystnb: execution_timeout``) times the chapters run at
once. A chapter that fails stops the others and ends this script with exit status 1
and the cell's error; SIGTERM or Ctrl-C stops every chapter and its kernel and
leaves no temporary file.

Each chapter's running time, and each of its code cells', goes into
``_build/execution-times.json`` (``--times``) as the chapter ends, and the
slowest cell of each chapter is printed beside its time.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Chapters at once by default, at most. Two chapters that ask for the same Optuna study at once do not
#: share its trials: the cache's study runs in one process at a time, and the other waits for it and reads it
#: (quadtank.sysid), so the order below changes what a build costs, never what it finds. A PINN or the EKF
#: estimates of a record that two chapters ask for at once are computed once the same way (quadtank.core.cache.claim),
#: and so is a closed-loop run of a batch in the cache (quadtank.studies.batch: the chapter that waits copies it).
DEFAULT_JOBS = 2
#: The thread counts of OpenMP, OpenBLAS and MKL, which numpy's and torch's arithmetic outside a training or a
#: batch pool runs on: a chapter's share of the cores, like QUADTANK_THREADS. Left at the core count, a second
#: thread of a matrix product waits whenever the chapter beside it holds the other core, and a numpy-heavy
#: cell (a PINN's or a Koopman model's predictions from every start) takes far longer than alone.
BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Chapters known to take longest, started first so that the last one to finish is a short one. The order also
#: shares work. Robustness, which starts when the non-minimum-phase plant ends, runs the controllers' Koopman
#: study within its first minute, while identification is still training the PINNs it fits before its own
#: studies (so neither waits for the other), and it trains the controllers' collocation PINN, which the
#: chapters after it read back. Generalisation, which reads nothing another chapter makes, starts when
#: robustness ends. The collocation chapter starts when the first of identification and generalisation ends:
#: by then identification has trained Table II's hold-out PINN and robustness the controllers' PINN, which
#: it reads back. The offset-free chapter starts after robustness too, whose paper-formulation runs it reads
#: back (started at the same time, it would wait for each of those runs in turn rather than make it again).
#: The study on the non-minimum-phase plant reads back the models its chapter identified, and the statistics
#: chapter the runs of the offset-free chapter's step cascade.
LONGEST_FIRST = ("book/identification", "book/nonminimum", "book/robustness", "book/generalisation",
                 "book/collocation", "book/offsetfree", "book/nonminimum_study", "book/nmpc", "book/statistics",
                 "book/plant", "book/assignments/nmpc_tuning")


#: Chapters that run in real time (a simulated rig and its controller keep a wall clock's deadlines): each is
#: executed last, on its own, so that no other chapter's work takes the cores its deadlines need.
ALONE = ("book/rig",)


def _config() -> dict:
    import yaml

    return yaml.safe_load((ROOT / "_config.yml").read_text())


def chapters() -> list:
    """The notebooks of ``_toc.yml`` (MyST markdown with a jupytext header), longest first.

    Returns
    -------
    list of pathlib.Path
        Their source files.
    """
    import yaml
    from myst_nb.core.read import is_myst_markdown_notebook

    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    files = [toc["root"]]
    stack = list(toc.get("chapters", []))
    while stack:
        entry = stack.pop(0)
        files.append(entry["file"])
        stack[:0] = entry.get("sections", [])
    paths = [ROOT / f"{f}.md" for f in files if (ROOT / f"{f}.md").exists()]
    paths = [p for p in paths if is_myst_markdown_notebook(p.read_text())]
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    return sorted(paths, key=lambda p: (_alone(p), rank.get(str(p.relative_to(ROOT).with_suffix("")), len(rank))))


def _alone(path: Path) -> bool:
    """The chapter runs in real time: it is executed on its own (:data:`ALONE`)."""
    return str(path.relative_to(ROOT).with_suffix("")) in ALONE


def read(path: Path):
    """A chapter as the notebook myst-nb builds from it (the cache matches its code cells and kernel).

    Parameters
    ----------
    path : pathlib.Path
        The chapter's MyST markdown.

    Returns
    -------
    nbformat.NotebookNode
        The notebook.
    """
    from myst_nb.core.read import read_myst_markdown_notebook
    from myst_parser.config.main import MdParserConfig

    extensions = _config().get("parse", {}).get("myst_enable_extensions", [])
    return read_myst_markdown_notebook(path.read_text(), config=MdParserConfig(enable_extensions=set(extensions)),
                                       add_source_map=True, path=str(path))


def _timeout(nb, jobs: int) -> int:
    """A cell's timeout: the chapter's own (or the book's), times the chapters that share the machine with it."""
    own = int(nb.metadata.get("mystnb", {}).get("execution_timeout", _config()["execute"].get("timeout", 30)))
    return own * max(1, jobs)


def _worker(source: str, out: str, jobs: int) -> int:
    """Execute one chapter and write the executed notebook to ``out`` (run in a process of its own)."""
    import nbformat
    from jupyter_cache.executors.utils import single_nb_execution

    def stop(signum, frame):  # the kernel is shut down on the way out
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    path = Path(source)
    nb = read(path)
    result = single_nb_execution(nb, cwd=str(path.parent), timeout=_timeout(nb, jobs),
                                 allow_errors=bool(_config()["execute"].get("allow_errors", False)), meta_override=True,
                                 record_timing=True)
    if result.err is not None:
        sys.stderr.write(f"{path.relative_to(ROOT)}: {type(result.err).__name__}\n{result.exc_string}\n")
        return 1
    nb.metadata["quadtank_execution_seconds"] = result.time
    nb.metadata["quadtank_cell_seconds"] = cell_seconds(nb)
    tmp = Path(out).with_name(f".{Path(out).name}.tmp")
    try:
        nbformat.write(nb, str(tmp))
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return 0


def cell_seconds(nb) -> list:
    """Each code cell's running time, from nbclient's timing record, which this removes from the cells.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        A notebook executed with ``record_timing=True``.

    Returns
    -------
    list of [int, float, str]
        ``[index among the code cells, seconds, first line of the source]`` for every code cell that ran.
    """
    from datetime import datetime

    out = []
    for i, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        timing = cell.metadata.pop("execution", {})
        start, end = timing.get("iopub.execute_input"), timing.get("shell.execute_reply")
        if start and end:
            seconds = (datetime.fromisoformat(end.replace("Z", "+00:00"))
                       - datetime.fromisoformat(start.replace("Z", "+00:00"))).total_seconds()
            lines = [line for line in cell.source.splitlines() if line.strip() and not line.startswith(":")]
            out.append([i, round(seconds, 1), lines[0][:80] if lines else ""])
    return out


def _record(times: Path, chapter: str, seconds: float, cells: list) -> None:
    """Add one chapter's running time and its cells' to the build's JSON record (written atomically)."""
    import json

    record = json.loads(times.read_text()) if times.exists() else {}
    record[chapter] = {"seconds": round(seconds, 1), "cells": cells}
    tmp = times.with_name(f".{times.name}.tmp")
    try:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
        tmp.replace(times)
    finally:
        tmp.unlink(missing_ok=True)


def _cache(path: Path, executed: Path, folder: Path) -> list:
    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    nb = nbformat.read(str(executed), as_version=4)
    seconds = nb.metadata.pop("quadtank_execution_seconds")
    cells = nb.metadata.pop("quadtank_cell_seconds")
    cache = get_cache(str(folder))
    cache.cache_notebook_bundle(CacheBundleIn(nb, str(path), data={"execution_seconds": seconds}),
                                check_validity=False, overwrite=True)
    return cells


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=None,
                        help=f"chapters at once (default: {DEFAULT_JOBS}, or 1 on one core)")
    parser.add_argument("--only", nargs="+", metavar="CHAPTER", default=None,
                        help="execute only these chapters (file names without .md, e.g. robustness)")
    parser.add_argument("--execution-cache", default=None, metavar="DIR",
                        help="jupyter-cache folder to put the executed chapters in (default: the book's, _config.yml)")
    parser.add_argument("--times", default=None, metavar="FILE",
                        help="JSON record of each chapter's and each cell's running time, updated as chapters end "
                             "(default: _build/execution-times.json)")
    parser.add_argument("--worker", nargs=3, metavar=("SOURCE", "OUT", "JOBS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return _worker(args.worker[0], args.worker[1], int(args.worker[2]))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    jobs = min(cores, DEFAULT_JOBS) if args.jobs is None else args.jobs
    if not 1 <= jobs <= 64:
        print(f"error: --jobs must be between 1 and 64, got {jobs}", file=sys.stderr)
        return 2
    folder = Path(args.execution_cache) if args.execution_cache else ROOT / _config()["execute"]["cache"]
    todo = chapters()
    if args.only is not None:
        known = {p.stem for p in todo}
        unknown = sorted(set(args.only) - known)
        if unknown:
            print(f"error: --only: no chapter named {unknown[0]!r}; choose from {', '.join(sorted(known))}", file=sys.stderr)
            return 2
        todo = [p for p in todo if p.stem in args.only]
    times = Path(args.times) if args.times else ROOT / "_build" / "execution-times.json"
    times.parent.mkdir(parents=True, exist_ok=True)
    # the cores are split between the chapters that run at once: each batch's pool and each fit get their share
    env = dict(os.environ)
    env["TQDM_DISABLE"] = "1"  # a page shows results, not the progress bars of their computation
    env.setdefault("QUADTANK_THREADS", str(max(1, cores // jobs)))
    for name in BLAS_THREADS:  # numpy's and torch's own threads too: never more than the chapter's share
        env.setdefault(name, env["QUADTANK_THREADS"])
    print(f"== executing {len(todo)} chapters, {jobs} at a time, {env['QUADTANK_THREADS']} compute thread(s) each, "
          f"into {folder}", flush=True)
    running = {}  # process -> (chapter, executed notebook, start)
    failed = []
    stopping = []

    def stop(signum, frame):
        stopping.append(signum)

    signal.signal(signal.SIGTERM, stop)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="quadtank-chapters-") as tmp:
        try:
            while (todo or running) and not failed and not stopping:
                while todo and len(running) < jobs:
                    if running and (_alone(todo[0]) or any(_alone(p) for p, _, _ in running.values())):
                        break  # a real-time chapter runs with nothing beside it
                    path = todo.pop(0)
                    out = Path(tmp) / (str(path.relative_to(ROOT)).replace(os.sep, "__") + ".ipynb")
                    proc = subprocess.Popen([sys.executable, __file__, "--worker", str(path), str(out), str(jobs)],
                                            env=env)
                    running[proc] = (path, out, time.perf_counter())
                time.sleep(0.5)
                for proc in [p for p in running if p.poll() is not None]:
                    path, out, t0 = running.pop(proc)
                    name = path.relative_to(ROOT)
                    if proc.returncode != 0:
                        failed.append(str(name))
                        continue
                    cells = _cache(path, out, folder)
                    out.unlink()
                    seconds = time.perf_counter() - t0
                    _record(times, str(name.with_suffix("")), seconds, cells)
                    slowest = max(cells, key=lambda c: c[1], default=None)
                    print(f"   {name}: executed in {seconds:.0f} s"
                          + (f" (slowest cell {slowest[1]:.0f} s: {slowest[2]})" if slowest else ""), flush=True)
        except KeyboardInterrupt:
            stopping.append(signal.SIGINT)
        finally:
            for proc in running:
                proc.terminate()
            for proc in running:
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    if stopping:
        print("error: stopped: no chapter is left running", file=sys.stderr)
        return 128 + stopping[0]
    if failed:
        print(f"error: {', '.join(failed)} failed (the cell's error is above)", file=sys.stderr)
        return 1
    print(f"== chapters executed in {time.perf_counter() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
