"""The processes one submission is graded in: the worker that drives its sandboxed kernel, and the check's.

The grader starts, for each submission, a worker process (``python -m
quadtank.course.worker``) that executes the notebook with nbclient; the
student's code runs only in the kernel, which the worker starts inside the
bubblewrap sandbox of :mod:`quadtank.course.sandbox`. The answers that come
back are checked in another process of their own (``--check``), under the
same memory and time limits. Each of these processes dies with the grader's
thread that started it, and :func:`stop_all` ends every one at once (the
grader does so when it is interrupted).
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from quadtank.core import scales
from quadtank.core.files import atomic_write
from quadtank.course import sandbox
from quadtank.course.catalogue import MEMORY_MB, STUDENT_MARK, TIMEOUT, plain
from quadtank.course.release import variant_cell
from quadtank.course.variants import check

if TYPE_CHECKING:
    from quadtank.course.catalogue import Assignment
    from quadtank.course.settings import GradingSettings

__all__ = ["extract_answers", "execute", "package_digest", "run_submission", "limited_check", "allow_starts",
           "stop_all", "kill", "ANSWERS_MAX", "STDERR_TAIL", "RESULT_MARK",
           "WORKER_MB"]

#: Longest answers a submission may give, as JSON [bytes].
ANSWERS_MAX = 1_000_000

#: Most of a worker's stderr read back, from its end [bytes].
STDERR_TAIL = 4096

#: Least address space of the grader's worker for one submission (nbclient and the outputs it collects) [MiB].
WORKER_MB = 2048


class _Processes:
    """The worker and check processes running now; once stopped, a new one is ended as soon as it starts."""

    def __init__(self):
        self.lock = threading.Lock()
        self._running = set()
        self.stopped = False

    def start(self, cmd, **kwargs):
        proc = subprocess.Popen(cmd, **kwargs)
        with self.lock:
            self._running.add(proc)
            stopped = self.stopped
        if stopped:
            kill(proc)
        return proc

    def end(self, proc) -> None:
        kill(proc)
        with self.lock:
            self._running.discard(proc)

    def stop(self) -> None:
        with self.lock:
            self.stopped, running = True, list(self._running)
        for proc in running:
            kill(proc)


_PROCESSES = _Processes()


def allow_starts() -> None:
    """Let worker and check processes start again (a grading begins)."""
    with _PROCESSES.lock:
        _PROCESSES.stopped = False


def stop_all() -> None:
    """End every worker and check process of this grader, and any it starts from now on.

    The grader calls it when it is interrupted (a SIGTERM, Ctrl-C): the
    submissions being graded stop at once, their temporary folders are
    removed as their threads unwind, and the journal keeps the finished ones.
    """
    _PROCESSES.stop()


def kill(proc) -> None:
    """End a worker or check process and everything in its session; a sandbox dies with its worker.

    Parameters
    ----------
    proc : subprocess.Popen
        A process started in a session of its own.
    """
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        pass
    proc.wait()


def package_digest() -> str:
    """A digest of the package's source, file by file: what a grader and its cluster's workers must share.

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    import hashlib

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


@functools.cache
def _sandbox_here(memory_mb: int) -> None:
    """The sandbox starts on this machine (checked once per process: a cluster's worker checks its own)."""
    sandbox.check_sandbox(memory_mb)


def execute(name: str, notebook: str, v: dict, settings: GradingSettings, scale, row: dict) -> dict:
    """Run one prepared submission and check its answers: its row of the sheet (this machine's or a cluster worker's).

    Parameters
    ----------
    name : str
        The assignment.
    notebook : str
        The submission as nbformat JSON, its outputs cleared.
    v : dict
        The student's whole variant.
    settings : GradingSettings
        The limits.
    scale : Scale
        The scale of the checks.
    row : dict
        The row so far (submission, student, assignment, max_score).

    Returns
    -------
    dict
        The row, with its status, score, feedback and checks.
    """
    import nbformat

    from quadtank.course.catalogue import assignment_named

    a = assignment_named(name)
    if settings.sandbox:
        _sandbox_here(settings.memory_mb)
    ran = run_submission(a, nbformat.reads(notebook, as_version=4), v, settings)
    errors = ran.get("errors", [])
    if ran["status"] == "timeout" or ran["status"].startswith("crashed"):
        status = "timeout" if ran["status"] == "timeout" else "crashed"
        return {**row, "status": status, "feedback": ran.get("message", ran["status"])}
    syntax = [e for e in errors if e["ename"] in ("SyntaxError", "IndentationError", "TabError")]
    if syntax:
        return {**row, "status": "syntax_error", "feedback": f"{syntax[0]['ename']}: {syntax[0]['evalue']}"}
    if ran.get("answers") is None:
        first = errors[0] if errors else {"ename": "", "evalue": "no answers came out"}
        return {**row, "status": "error", "feedback": f"{first['ename']}: {first['evalue']}".strip(": ")}
    result = limited_check(a, ran["answers"], v, scale, settings)
    if result["status"] == "timeout":
        return {**row, "status": "timeout", "feedback": result["message"]}
    if result["status"] == "missing_answer" and errors:
        result["message"] += f" (a cell raised {errors[0]['ename']}: {errors[0]['evalue']})"
    return {**row, "score": result["score"], "max_score": result["max_score"], "status": result["status"],
            "feedback": result["message"], "checks": result["checks"]}




def _die_with_parent(parent: str) -> None:
    """Ask the kernel to SIGKILL this process when the grader's thread that started it ends (Linux)."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if parent and str(os.getppid()) != parent:  # the grader ended before the request was made
        os._exit(1)  # (in the sandbox there is no parent to ask after: bwrap dies with the grader's thread)


def _extraction_cell(a: Assignment) -> str:
    """The cell appended to a submission: it prints the answers as JSON, each read by :func:`plain`."""
    import inspect

    names = [ans.name for ans in a.answers]
    return (inspect.getsource(plain).replace("plain(", "_qt_plain(") + f"""
import json as _qt_json
_qt_out = {{}}
for _qt_name in {names!r}:
    try:
        _qt_out[_qt_name] = _qt_plain(globals()[_qt_name])
    except Exception as _qt_exc:
        _qt_out[_qt_name] = {{"__missing__": f"{{type(_qt_exc).__name__}}: {{_qt_exc}}"}}
print({STUDENT_MARK!r} + _qt_json.dumps(_qt_out))
""")


def _kernel_manager(folder: Path, cell_timeout: float, memory_mb: int, isolated: bool):
    """A kernel manager whose kernel starts in the sandbox and talks over Unix sockets in ``folder/sockets``."""
    import jupyter_client

    sockets = folder / "sockets"
    sockets.mkdir(mode=0o700)
    specs = folder / "jupyter" / "kernels" / "quadtank-sandbox"
    specs.mkdir(parents=True)
    cpu = int(cell_timeout * (os.cpu_count() or 1)) + 30  # every core busy for the whole wall-clock limit, at most
    spec = sandbox.kernel_spec(sockets, memory_mb, cpu, isolated)
    (specs / "kernel.json").write_text(json.dumps(spec))
    os.environ.update(JUPYTER_PATH=str(specs.parent.parent), JUPYTER_RUNTIME_DIR=str(sockets))
    return jupyter_client.AsyncKernelManager(kernel_name="quadtank-sandbox", transport="ipc",
                                             ip=str(sockets / "kernel"), connection_file=str(sockets / "kernel.json"))


def _short_temp() -> str | None:
    """A temporary folder whose kernel socket paths fit a Unix socket's 107 bytes: $TMPDIR's, or /tmp."""
    return None if len(tempfile.gettempdir()) <= 50 else "/tmp"


def extract_answers(path, out, cell_timeout: float = TIMEOUT, memory_mb: int = MEMORY_MB, isolated: bool = True) -> dict:
    """Execute a prepared submission with nbclient and write its answers as JSON (the worker's job).

    This runs in the worker process the grader starts for one submission,
    which the grader starts in the bubblewrap sandbox of
    :mod:`quadtank.course.sandbox`; the kernel starts beside it there
    (``isolated=False``) and talks to it over Unix sockets in a folder of
    ``path``'s. With ``isolated=True``, the worker may run outside and the
    kernel alone is started in a sandbox of its own. The result holds
    ``answers`` (the last cell's plain data), ``errors`` (each failing
    cell's error name and message) and ``status``.

    Parameters
    ----------
    path : str or os.PathLike
        The prepared notebook (the submission with its variant and the extraction cell).
    out : str or os.PathLike or None
        Where to write the JSON (None: nowhere, it is only returned).
    cell_timeout : float
        Limit of one cell [s].
    memory_mb : int
        Address-space limit of the kernel's processes [MiB].
    isolated : bool
        Start the kernel in a sandbox of its own (``False``: only under its limits).

    Returns
    -------
    dict
        The result.
    """
    import nbclient
    import nbformat

    nb = nbformat.read(str(path), as_version=4)
    folder = Path(path).parent
    client = nbclient.NotebookClient(nb, km=_kernel_manager(folder, cell_timeout, memory_mb, isolated),
                                     timeout=cell_timeout, allow_errors=True, resources={"metadata": {"path": str(folder)}},
                                     on_notebook_start=(lambda **_: sandbox.lock_folder(folder / "sockets"))
                                     if isolated else None)
    status = "ok"
    try:
        client.execute()
    except nbclient.exceptions.DeadKernelError as exc:
        status = f"crashed: {exc}"
    except nbclient.exceptions.CellTimeoutError:
        status = "timeout"
    errors, answers = [], None
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            if o.get("output_type") == "error":
                errors.append({"ename": o.get("ename", ""), "evalue": str(o.get("evalue", ""))[:500]})
    last = nb.cells[-1]
    for o in last.get("outputs", []):
        text = o.get("text", "") if o.get("output_type") == "stream" else ""
        if STUDENT_MARK in text:
            line = (text.split(STUDENT_MARK, 1)[1].strip().splitlines() or [""])[0]
            if len(line) > ANSWERS_MAX:  # only bounded data comes back
                errors.append({"ename": "ValueError", "evalue": f"the answers are over {ANSWERS_MAX} bytes as JSON"})
                continue
            try:  # the first JSON value: a thread of the kernel may write on the same line after it
                answers = json.JSONDecoder().raw_decode(line)[0]
            except ValueError:
                errors.append({"ename": "ValueError", "evalue": "the answers did not come out as JSON"})
    result = {"status": status, "answers": answers, "errors": errors}
    if out is not None:
        with atomic_write(out, "w") as fh:
            json.dump(result, fh)
    return result


def run_submission(a: Assignment, nb, v: dict, settings: GradingSettings) -> dict:
    """Execute one submission (its notebook, read) in a worker process of its own and read its answers back.

    Parameters
    ----------
    a : Assignment
        The assignment.
    nb : nbformat.NotebookNode
        The submission, read.
    v : dict
        The student's whole variant: its shown part replaces the notebook's variant cell.
    settings : GradingSettings
        The limits.

    Returns
    -------
    dict
        ``status`` ("ok", "timeout", "crashed: ..."), ``answers`` and ``errors``, or a ``message``.
    """
    import nbformat

    timeout = settings.timeout
    with tempfile.TemporaryDirectory(prefix="quadtank-grade-", dir=_short_temp()) as tmp:
        for cell in nb.cells:
            if cell.cell_type == "code" and "variant" in cell.get("metadata", {}).get("tags", []):
                cell.source = variant_cell(a.name, v)  # the grader's variant, whatever the submission says
        nb.cells.append(nbformat.v4.new_code_cell(_extraction_cell(a)))
        prepared, result = Path(tmp) / "submission.ipynb", Path(tmp) / "answers.json"
        nbformat.write(nb, str(prepared))
        cmd = _worker_command(settings)
        env = {k: x for k, x in os.environ.items() if not k.startswith("QUADTANK_FINDINGS")}
        env.update(QUADTANK_CACHE=str(Path(tmp) / "cache"), HOME=tmp, TMPDIR=tmp, TQDM_DISABLE="1",
                   QUADTANK_GRADER_PID=str(os.getpid()))  # without the sandbox only: bwrap starts with none
        group = sandbox.task_group(Path(tmp).name)  # a fork bomb meets MAX_TASKS, where cgroups allow it
        with open(prepared, "rb") as given, open(result, "w+b") as out, open(Path(tmp) / "worker.err", "w+b") as err:
            if group is not None:  # the shell joins the group before it becomes the sandbox: nothing forks outside
                cmd = ["/bin/sh", "-c", 'echo $$ > "$0" 2>/dev/null; exec "$@"', str(group / "cgroup.procs"), *cmd]
            proc = _PROCESSES.start(cmd, cwd=tmp, env=env, stdin=given, stdout=out, stderr=err, start_new_session=True)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                return {"status": "timeout", "message": f"the notebook ran past the {timeout:g} s limit"}
            finally:
                _PROCESSES.end(proc)
                sandbox.end_group(group)
            err.seek(max(0, err.seek(0, os.SEEK_END) - STDERR_TAIL))
            tail = err.read().decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            found = _worker_result(out)
        if found is None:
            return {"status": "crashed", "message": f"the notebook's execution stopped: {tail[0][:300]}"}
        return found


def _worker_command(settings: GradingSettings) -> list:
    """The worker's argv: in the sandbox, with the kernel it starts beside it, or (``--no-sandbox``) as it is."""
    tail = ["-m", "quadtank.course.worker", "-", "-", str(settings.timeout), str(settings.memory_mb)]
    if not settings.sandbox:
        return [sys.executable, *tail]
    cpu = int(settings.timeout * (os.cpu_count() or 1)) + 30  # every core busy for the whole limit, at most
    return sandbox.command(None, max(settings.memory_mb, WORKER_MB), cpu) + tail


#: The line the worker writes its result after.
RESULT_MARK = "<<quadtank-worker-result>>"


def _worker_result(out) -> dict | None:
    """The worker's result, from the end of its output (bounded: a kernel may have written there too)."""
    size = out.seek(0, os.SEEK_END)
    out.seek(max(0, size - 2 * ANSWERS_MAX - 65536))
    text = out.read().decode(errors="replace")
    if RESULT_MARK not in text:
        return None
    try:
        found = json.JSONDecoder().raw_decode(text.rsplit(RESULT_MARK, 1)[1].lstrip())[0]
    except ValueError:
        return None
    if not (isinstance(found, dict) and isinstance(found.get("status"), str) and isinstance(found.get("errors"), list)):
        return None
    return found


def limited_check(a: Assignment, answers, v: dict, scale, settings: GradingSettings) -> dict:
    """:func:`~quadtank.course.variants.check` in a process of its own, under the memory and time limits.

    The answers are plain data within their schema, but a check still fits a
    model or runs a loop on them: a check that runs past the submission's
    time limit is the answer's ``timeout``, and nothing it does can hold the
    class up. The answers go in, and the result comes back, as JSON.

    Parameters
    ----------
    a : Assignment
        The assignment.
    answers : dict
        The answers, as plain data.
    v : dict
        The student's whole variant.
    scale : Scale
        The scale of the checks' records and runs.
    settings : GradingSettings
        The limits.

    Returns
    -------
    dict
        :func:`~quadtank.course.variants.check`'s result, or a ``timeout`` status and its message.
    """
    import dataclasses

    payload = json.dumps({"name": a.name, "answers": answers, "variant": v, "scale": dataclasses.asdict(scale)})
    cmd = [sys.executable, "-m", "quadtank.course.worker", "--check", str(settings.memory_mb)]
    with tempfile.TemporaryFile("w+b") as out, tempfile.TemporaryFile("w+b") as err:
        proc = _PROCESSES.start(cmd, stdin=subprocess.PIPE, stdout=out, stderr=err, start_new_session=True,
                                env={**os.environ, "TQDM_DISABLE": "1", "QUADTANK_GRADER_PID": str(os.getpid())})
        try:
            proc.communicate(payload.encode(), timeout=settings.timeout)
        except subprocess.TimeoutExpired:
            return {"status": "timeout", "message": f"checking these answers ran past the {settings.timeout:g} s limit"}
        finally:
            _PROCESSES.end(proc)
        if proc.returncode != 0:
            err.seek(max(0, err.seek(0, os.SEEK_END) - STDERR_TAIL))
            tail = (err.read().decode(errors="replace").strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"the check stopped (rc {proc.returncode}): {tail[:300]}")
        out.seek(0)
        return json.loads(out.read().decode())


def _check_main(memory_mb: str) -> int:
    """``python -m quadtank.course.worker --check MEMORY_MB``: one check, its request on stdin, its result on stdout."""
    import resource

    _die_with_parent(os.environ.get("QUADTANK_GRADER_PID", ""))
    size = max(int(memory_mb), WORKER_MB) * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (size, size))
    request = json.loads(sys.stdin.read())
    scale = scales.Scale(**{k: tuple(x) if isinstance(x, list) else x for k, x in request["scale"].items()})
    result = check(request["name"], request["answers"], request["variant"], scale)
    sys.stdout.write(json.dumps(result))
    return 0


def _worker(argv) -> int:
    """``python -m quadtank.course.worker - - TIMEOUT MEMORY_MB``: one submission's worker, notebook in, result out.

    It reads the prepared notebook on stdin, executes it in a kernel it
    starts beside itself (in the grader's sandbox, when the grader runs it
    there), and writes its result on stdout after :data:`RESULT_MARK`. Its
    address space is limited too (to the kernel's, or :data:`WORKER_MB` if
    that is more): a kernel that floods it with output cannot take the
    machine's memory.
    """
    import resource

    _die_with_parent(os.environ.get("QUADTANK_GRADER_PID", ""))
    _, _, timeout, memory_mb = argv
    size = max(int(memory_mb), WORKER_MB) * 1024 * 1024
    hard = resource.getrlimit(resource.RLIMIT_AS)[1]
    size = size if hard == resource.RLIM_INFINITY else min(size, hard)
    resource.setrlimit(resource.RLIMIT_AS, (size, size))
    folder = Path(tempfile.mkdtemp(prefix="work-"))  # the sandbox's own /tmp, or the grader's folder without one
    notebook = folder / "submission.ipynb"
    notebook.write_bytes(sys.stdin.buffer.read())
    result = extract_answers(notebook, None, float(timeout), int(memory_mb), False)  # in memory: /tmp may fill up
    sys.stdout.write(RESULT_MARK + json.dumps(result) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(_check_main(sys.argv[2]) if sys.argv[1:2] == ["--check"] else _worker(sys.argv[1:]))
