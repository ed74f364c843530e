"""Execute the book's chapters, several at a time, into the build's execution cache.

``scripts/book.sh`` runs this before ``jupyter-book build``. Each chapter of
``_toc.yml`` that is a notebook runs in a process of its own, as many at once as
the cores this process may use (``--jobs`` to change that), the longest ones
first; the executed notebooks go into ``_build/.jupyter_cache`` exactly as
myst-nb's ``execute_notebooks: cache`` would put them there, so the build then
reads every chapter from the cache instead of running them one after another.
A chapter's result does not depend on what runs beside it: every training has
a thread count fixed by the package, and every random draw its own seed.

A chapter that fails stops the others and ends this script with exit status 1
and the cell's error; SIGTERM or Ctrl-C stops every chapter and its kernel and
leaves no temporary file.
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
#: Chapters known to take longest, started first so that the last one to finish is a short one.
LONGEST_FIRST = ("book/robustness", "book/nonminimum", "book/identification", "book/nmpc", "book/statistics",
                 "book/plant", "book/assignments/nmpc_tuning")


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
    return sorted(paths, key=lambda p: rank.get(str(p.relative_to(ROOT).with_suffix("")), len(rank)))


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


def _timeout(nb) -> int:
    return int(nb.metadata.get("mystnb", {}).get("execution_timeout", _config()["execute"].get("timeout", 30)))


def _worker(source: str, out: str) -> int:
    """Execute one chapter and write the executed notebook to ``out`` (run in a process of its own)."""
    import nbformat
    from jupyter_cache.executors.utils import single_nb_execution

    def stop(signum, frame):  # the kernel is shut down on the way out
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    path = Path(source)
    nb = read(path)
    result = single_nb_execution(nb, cwd=str(path.parent), timeout=_timeout(nb),
                                 allow_errors=bool(_config()["execute"].get("allow_errors", False)), meta_override=True)
    if result.err is not None:
        sys.stderr.write(f"{path.relative_to(ROOT)}: {type(result.err).__name__}\n{result.exc_string}\n")
        return 1
    nb.metadata["quadtank_execution_seconds"] = result.time
    tmp = Path(out).with_name(f".{Path(out).name}.tmp")
    try:
        nbformat.write(nb, str(tmp))
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return 0


def _cache(path: Path, executed: Path) -> None:
    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    nb = nbformat.read(str(executed), as_version=4)
    seconds = nb.metadata.pop("quadtank_execution_seconds")
    cache = get_cache(str(ROOT / _config()["execute"]["cache"]))
    cache.cache_notebook_bundle(CacheBundleIn(nb, str(path), data={"execution_seconds": seconds}),
                                check_validity=False, overwrite=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=None, help="chapters at once (default: the cores this process may use)")
    parser.add_argument("--worker", nargs=2, metavar=("SOURCE", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return _worker(*args.worker)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    jobs = cores if args.jobs is None else args.jobs
    if not 1 <= jobs <= 64:
        print(f"error: --jobs must be between 1 and 64, got {jobs}", file=sys.stderr)
        return 2
    todo = chapters()
    print(f"== executing {len(todo)} chapters, {jobs} at a time, into {_config()['execute']['cache']}", flush=True)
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
                    path = todo.pop(0)
                    out = Path(tmp) / (str(path.relative_to(ROOT)).replace(os.sep, "__") + ".ipynb")
                    proc = subprocess.Popen([sys.executable, __file__, "--worker", str(path), str(out)])
                    running[proc] = (path, out, time.perf_counter())
                time.sleep(0.5)
                for proc in [p for p in running if p.poll() is not None]:
                    path, out, t0 = running.pop(proc)
                    name = path.relative_to(ROOT)
                    if proc.returncode != 0:
                        failed.append(str(name))
                        continue
                    _cache(path, out)
                    out.unlink()
                    print(f"   {name}: executed in {time.perf_counter() - t0:.0f} s", flush=True)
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
