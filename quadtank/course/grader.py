"""Grading a class's submissions, each out of process."""

from __future__ import annotations

import concurrent.futures
import csv
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from quadtank.core import scales
from quadtank.core.files import atomic_write
from quadtank.core.validate import positive, positive_int
from quadtank.course import sandbox
from quadtank.course.catalogue import MEMORY_MB, STUDENT_ID, STUDENT_MARK, TIMEOUT, assignment_named, plain
from quadtank.course.release import read_roster, variant_cell
from quadtank.course.variants import check, feedback_markdown, student_variant, variant, variant_digest

if TYPE_CHECKING:
    from quadtank.course.catalogue import Assignment

__all__ = ["GradingSettings", "extract_answers", "grade", "submission_paths", "WORKER_MB", "ANSWERS_MAX", "STDERR_TAIL",
           "NOTEBOOK_MAX"]

#: Longest answers a submission may give, as JSON [bytes].
ANSWERS_MAX = 1_000_000

#: Most of a worker's stderr read back, from its end [bytes].
STDERR_TAIL = 4096

#: Largest notebook graded [bytes].
NOTEBOOK_MAX = 16_000_000

#: Least address space of the grader's worker for one submission (nbclient and the outputs it collects) [MiB].
WORKER_MB = 2048


@dataclass(frozen=True)
class GradingSettings:
    """How a class's submissions are graded: their limits, how many at once, the checks' scale, the extra outputs.

    Examples
    --------
    >>> GradingSettings(jobs=2).timeout
    900.0
    >>> GradingSettings(timeout=0)
    Traceback (most recent call last):
    ...
    ValueError: timeout must be positive and finite, got 0
    """

    timeout: float = TIMEOUT  # wall-clock limit of one submission's execution [s]
    memory_mb: int = MEMORY_MB  # address-space limit of a submission's processes [MiB]
    jobs: int = 1  # submissions run at once [-]
    feedback: str | os.PathLike | None = None  # folder for each submission's feedback (markdown); None: none
    gradescope: str | os.PathLike | None = None  # a Gradescope results.json to write (one submission only)
    scale: scales.Scale | None = None  # of the checks' records and runs; None: quadtank.core.scales.scale()
    sandbox: bool = True  # each kernel in the bubblewrap sandbox; False: not isolated, said in every row

    def __post_init__(self):
        positive(self.timeout, "timeout")
        positive_int(self.memory_mb, "memory_mb")
        positive_int(self.jobs, "jobs")
        for name in ("feedback", "gradescope"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise ValueError(f"{name} must be a path or None, got {type(value).__name__}")
        if self.scale is not None and not isinstance(self.scale, scales.Scale):
            raise ValueError(f"scale must be a quadtank.core.scales.Scale or None, got {type(self.scale).__name__}")
        if not isinstance(self.sandbox, bool):
            raise ValueError(f"sandbox must be a bool, got {self.sandbox!r}")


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


def extract_answers(path, out, cell_timeout: float = TIMEOUT, memory_mb: int = MEMORY_MB, isolated: bool = True) -> None:
    """Execute a prepared submission with nbclient and write its answers as JSON (the worker's job).

    This runs in the worker process :func:`grade` starts for one
    submission, outside the sandbox; the student's code runs only in the
    kernel, which this starts inside the bubblewrap sandbox of
    :mod:`quadtank.course.sandbox` and talks to over Unix sockets in a folder
    of ``path``'s. The JSON holds ``answers`` (the last cell's plain data),
    ``errors`` (each failing cell's error name and message) and ``status``.

    Parameters
    ----------
    path : str or os.PathLike
        The prepared notebook (the submission with its variant and the extraction cell).
    out : str or os.PathLike
        Where to write the JSON.
    cell_timeout : float
        Limit of one cell [s].
    memory_mb : int
        Address-space limit of the kernel's processes [MiB].
    isolated : bool
        Start the kernel in the sandbox (``False``: only under its limits).
    """
    import nbclient
    import nbformat

    nb = nbformat.read(str(path), as_version=4)
    folder = Path(path).parent
    client = nbclient.NotebookClient(nb, km=_kernel_manager(folder, cell_timeout, memory_mb, isolated),
                                     timeout=cell_timeout, allow_errors=True, resources={"metadata": {"path": str(folder)}},
                                     on_notebook_start=lambda **_: sandbox.lock_folder(folder / "sockets"))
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
    with atomic_write(out, "w") as fh:
        json.dump({"status": status, "answers": answers, "errors": errors}, fh)


def _package_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _run_submission(a: Assignment, nb, v: dict, settings: GradingSettings) -> dict:
    """Execute one submission (its notebook, read) in a worker process of its own and read its answers back."""
    import nbformat

    timeout = settings.timeout
    with tempfile.TemporaryDirectory(prefix="quadtank-grade-") as tmp:
        for cell in nb.cells:
            if cell.cell_type == "code" and "variant" in cell.get("metadata", {}).get("tags", []):
                cell.source = variant_cell(a.name, v)  # the grader's variant, whatever the submission says
        nb.cells.append(nbformat.v4.new_code_cell(_extraction_cell(a)))
        prepared, result = Path(tmp) / "submission.ipynb", Path(tmp) / "answers.json"
        nbformat.write(nb, str(prepared))
        env = {k: x for k, x in os.environ.items() if not k.startswith("QUADTANK_FINDINGS")}
        env.update(QUADTANK_CACHE=str(Path(tmp) / "cache"), HOME=tmp, TQDM_DISABLE="1")  # the worker's: trusted
        cmd = [sys.executable, "-m", "quadtank.course.grader", str(prepared), str(result), str(timeout),
               str(settings.memory_mb), "sandbox" if settings.sandbox else "plain"]
        group = sandbox.task_group(Path(tmp).name)  # a fork bomb meets MAX_TASKS, where cgroups allow it
        with open(Path(tmp) / "worker.err", "w+b") as err:
            proc = subprocess.Popen(cmd, cwd=tmp, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=err, start_new_session=True)
            try:
                if group is not None:
                    try:
                        (group / "cgroup.procs").write_text(str(proc.pid))
                    except OSError:  # the group cannot take it: the time limit and the PID namespace still hold
                        pass
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                return {"status": "timeout", "message": f"the notebook ran past the {timeout:g} s limit"}
            finally:
                _kill(proc)
                sandbox.end_group(group)
            err.seek(max(0, err.seek(0, os.SEEK_END) - STDERR_TAIL))
            tail = err.read().decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
        if not result.is_file():
            return {"status": "crashed", "message": f"the notebook's execution stopped: {tail[0][:300]}"}
        return json.loads(result.read_text())


def _kill(proc) -> None:
    """End the worker; its sandbox dies with it (``--die-with-parent``), and every process inside with the sandbox."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        pass
    proc.wait()


def _read_submission(path: Path) -> tuple:
    """A submission's bytes, or why they are not read: a link, not a regular file (a FIFO, a device), too large.

    The file is opened without following a link and without blocking, and
    checked on the descriptor before a byte is read.
    """
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        return None, ("a symbolic link, not a notebook: submit the file itself" if os.path.islink(path)
                      else f"cannot be read: {exc.strerror}")
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        return None, "not a regular file"
    with os.fdopen(fd, "rb") as fh:
        data = fh.read(NOTEBOOK_MAX + 1)
    if len(data) > NOTEBOOK_MAX:
        return None, f"over {NOTEBOOK_MAX} bytes"
    return data, ""


def _row_of(a: Assignment, path: Path, roster, secret, settings: GradingSettings, scale) -> dict:
    """:func:`_grade_one`, or a ``grader_error`` row when the grader itself fails on this submission."""
    try:
        return _grade_one(a, path, roster, secret, settings, scale)
    except Exception as exc:  # noqa: BLE001 - one submission's failure must not stop the class
        return {**_blank_row(a, path), "status": "grader_error",
                "feedback": f"the grader failed on this submission ({type(exc).__name__}: {exc})"[:300]}


def _blank_row(a: Assignment, path: Path) -> dict:
    """A submission's row before it is graded: no student, no points, no checks."""
    return {"submission": str(path), "student": "", "assignment": a.name, "score": 0.0,
            "max_score": float(a.points), "status": "", "feedback": "", "checks": []}


def _identity(a: Assignment, path: Path, meta: dict, roster) -> tuple:
    """The submission's student, or the status and feedback of a row that is not graded.

    With a roster, the student is the folder the instructor put the file in,
    ``submitted/<student>/<assignment>.ipynb``; the notebook's metadata must
    name the same student. Without one, the metadata's student (or none).
    """
    student = meta.get("student")
    if student is not None and not (isinstance(student, str) and STUDENT_ID.fullmatch(student)):
        return "", "unknown_student", "the notebook's student id is not an id"
    if meta.get("assignment") != a.name:
        return student or "", "wrong_assignment", f"this notebook is {meta.get('assignment')!r}, not the {a.name!r} assignment"
    if roster is None:
        return student or "", "", ""
    folder = path.parent.name
    if path.name != f"{a.name}.ipynb" or not STUDENT_ID.fullmatch(folder):
        return "", "identity_mismatch", (f"not where a submission goes: each is submitted/<student>/{a.name}.ipynb, "
                                         "in the folder of its student")
    if folder not in roster:
        return folder, "unknown_student", f"student {folder!r} is not on the roster"
    if student is None:
        return folder, "unknown_student", ("this notebook names no student: it is not one released to a student (a "
                                           "notebook downloaded from the book is not); each student's own comes from "
                                           "`quadtank assignments release`")
    if student != folder:
        return folder, "identity_mismatch", f"this notebook was released to {student!r}, not to {folder!r}"
    return folder, "", ""


def _grade_one(a: Assignment, path: Path, roster, secret, settings: GradingSettings, scale) -> dict:
    """One submission's row of the grade sheet (and its checks)."""
    import nbformat

    row = _blank_row(a, path)
    data, refused = _read_submission(path)
    if refused:
        return {**row, "status": "not_a_notebook", "feedback": refused}
    try:
        nb = nbformat.reads(data.decode(), as_version=4)
        nbformat.validate(nb)
    except Exception as exc:  # noqa: BLE001 - whatever makes the file unreadable is the submission's
        return {**row, "status": "not_a_notebook", "feedback": f"not a Jupyter notebook: {type(exc).__name__}"}
    meta = nb.metadata.get("quadtank", {}) if isinstance(nb.metadata.get("quadtank"), dict) else {}
    student, status, said = _identity(a, path, meta, roster)
    row["student"] = student
    if status:
        return {**row, "status": status, "feedback": said}
    own = bool(secret and student)
    v = student_variant(a.name, student, secret) if own else variant(a.name)
    if meta.get("variant") != variant_digest(a.name, v, secret if own else None):
        return {**row, "status": "variant_mismatch",
                "feedback": "this notebook's variant is not the one the grader draws for it: it was released with "
                            "another course secret (or none), or by another version of quadtank; it is not scored"}
    ran = _run_submission(a, nb, v, settings)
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
    result = check(a.name, ran["answers"], v, scale)
    if result["status"] == "missing_answer" and errors:
        result["message"] += f" (a cell raised {errors[0]['ename']}: {errors[0]['evalue']})"
    return {**row, "score": result["score"], "max_score": result["max_score"], "status": result["status"],
            "feedback": result["message"], "checks": result["checks"]}


def grade(name: str, submissions, out, settings: GradingSettings = GradingSettings(), students=None,
          secret: str | None = None, progress: bool = False) -> list:
    """Grade a class's submissions: each run in its own process, its answers checked here; a CSV grade sheet.

    Parameters
    ----------
    name : str
        The assignment.
    submissions : sequence of str or os.PathLike
        The notebooks, and folders laid out as ``<student>/NAME.ipynb``
        (:func:`submission_paths`); a file that is not a notebook is graded 0
        as ``not_a_notebook``. With a roster, a notebook's student is its
        folder's name, and its metadata must agree (``identity_mismatch``).
    out : str or os.PathLike
        The grade sheet (CSV: submission, student, assignment, score, max_score, status, feedback).
    settings : GradingSettings
        The limits of one submission's execution, the submissions run at
        once, the checks' scale, and the feedback folder and Gradescope file
        to write besides the sheet.
    students : str or os.PathLike or list, optional
        The roster: a submission of another id is graded 0 (``unknown_student``).
    secret : str, optional
        The course secret the variants were released with.
    progress : bool
        Say on stderr what will run, and show a progress bar there (unless progress bars are disabled).

    Returns
    -------
    list of dict
        One row per submission, with its checks.
    """
    a = assignment_named(name)
    if not isinstance(settings, GradingSettings):
        raise ValueError(f"settings must be a quadtank.course.grader.GradingSettings, got {type(settings).__name__}")
    timeout, jobs, feedback, gradescope = settings.timeout, settings.jobs, settings.feedback, settings.gradescope
    paths = submission_paths(name, submissions)
    if gradescope is not None and len(paths) != 1:
        raise ValueError("gradescope: a results.json is for one submission; give one")
    roster = None if students is None else set(read_roster(students) if isinstance(students, (str, os.PathLike))
                                               else students)
    if roster is not None and not secret:
        raise ValueError("secret: a roster's variants were drawn with the course secret (--secret-file)")
    scale = scales.scale() if settings.scale is None else settings.scale
    if feedback is not None:
        Path(feedback).mkdir(parents=True, exist_ok=True)  # a folder that cannot be made is said before any run
    if settings.sandbox:  # bwrap missing or unable to start: said before any submission runs
        sandbox.check_sandbox(settings.memory_mb)
    probe = sandbox.task_group(f"probe-{os.getpid()}-{id(paths)}")
    if probe is None:
        print(f"note: no pids cgroup can be made here, so a submission's processes are not capped at "
              f"{sandbox.MAX_TASKS}; its time limit and PID namespace still hold", file=sys.stderr)
    sandbox.end_group(probe)
    progress = progress and not scales.progress_disabled()
    if progress:
        print(f"grading {len(paths)} submission(s) of {name}: each runs for up to {timeout:g} s, {jobs} at a time",
              file=sys.stderr)
    before = _package_digest()
    rows = [None] * len(paths)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(paths), desc=f"grading {name}", file=sys.stderr)
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_row_of, a, p, roster, secret, settings, scale): i
                   for i, p in enumerate(paths)}
        for fut in concurrent.futures.as_completed(futures):
            rows[futures[fut]] = fut.result()
            if bar is not None:
                bar.update()
    if bar is not None:
        bar.close()
    _flag_duplicates(rows)
    if progress and rows and all(r["status"] == "variant_mismatch" for r in rows):
        print("note: no submission's variant is the one this secret draws: is it the secret the notebooks were "
              "released with?", file=sys.stderr)
    if not settings.sandbox:
        for r in rows:
            r["feedback"] = f"{r['feedback']} (graded without a sandbox)".strip()
    if _package_digest() != before:
        for r in rows:
            r.update(status="tampered", score=0.0, feedback="the package's source changed while grading")
        raise RuntimeError("the quadtank package changed on disk while submissions ran: no grade is written; "
                           "grade as a user who cannot write to the package")
    _write_sheet(rows, Path(out))
    if feedback is not None:
        _write_feedback(rows, a, Path(feedback))
    if gradescope is not None:
        _write_gradescope(rows[0], gradescope)
    return rows


def submission_paths(name: str, submissions) -> list:
    """The notebooks to grade: each file given, and under each folder given its ``<student>/NAME.ipynb``.

    A folder is a class's ``submitted/`` folder, laid out as nbgrader's:
    one subfolder per student, holding that student's ``NAME.ipynb``
    (another assignment's notebooks beside it are not this one's to grade).
    A path that does not exist is refused before anything runs.

    Parameters
    ----------
    name : str
        The assignment.
    submissions : sequence of str or os.PathLike
        Notebooks and folders.

    Returns
    -------
    list of pathlib.Path
        The notebooks, a folder's in order of their student.
    """
    if isinstance(submissions, (str, os.PathLike)):
        submissions = [submissions]
    paths = []
    for given in submissions:
        p = Path(given)
        if p.is_dir() and not p.is_symlink():
            found = sorted(q for q in p.glob(f"*/{name}.ipynb") if os.path.lexists(q))
            if not found:
                raise ValueError(f"submissions: no <student>/{name}.ipynb under the folder {p}")
            paths += found
        elif os.path.lexists(p):
            paths.append(p)
        else:
            raise ValueError(f"submissions: no such file or folder: {p}")
    if not paths:
        raise ValueError("submissions: give at least one notebook")
    return paths


def _flag_duplicates(rows: list) -> None:
    """Two or more submissions of one student: none is scored, and every one says why."""
    by = {}
    for r in rows:
        if r["student"]:
            by.setdefault(r["student"], []).append(r)
    for student, same in by.items():
        if len(same) > 1:
            where = ", ".join(r["submission"] for r in same)
            for r in same:
                r.update(status="duplicate_student", score=0.0, checks=[],
                         feedback=f"{len(same)} submissions are {student!r}'s ({where}): keep one")


def _write_feedback(rows: list, a: Assignment, folder: Path) -> None:
    """One markdown file of feedback per submission, named after its student (two of one student: both kept)."""
    folder.mkdir(parents=True, exist_ok=True)
    used = set()
    for r in rows:
        stem = re.sub(r"[^A-Za-z0-9_.@+-]", "_", r["student"] or Path(r["submission"]).stem).lstrip(".") or "x"
        while f"{stem}-{a.name}.md" in used:
            stem += "_"
        used.add(f"{stem}-{a.name}.md")
        with atomic_write(folder / f"{stem}-{a.name}.md", "w") as fh:
            fh.write(feedback_markdown({"score": r["score"], "max_score": r["max_score"], "status": r["status"],
                                         "message": r["feedback"], "checks": r["checks"]}, f"{a.title}: {stem}"))


def _write_gradescope(row: dict, path) -> None:
    """Gradescope's results.json of one graded submission: its score and one test per weighted check."""
    tests = [{"name": c["name"], "score": c["weight"] if c["passed"] else 0.0, "max_score": c["weight"],
              "output": c["message"]} for c in row["checks"]]
    with atomic_write(path, "w") as fh:
        json.dump({"score": row["score"], "output": f"{row['status']}: {row['feedback']}", "tests": tests}, fh, indent=1)


def _write_sheet(rows: list, out: Path) -> None:
    cols = ("submission", "student", "assignment", "score", "max_score", "status", "feedback")
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({c: r[c] for c in cols})


def _worker(argv) -> int:
    """``python -m quadtank.course.grader NOTEBOOK OUT.json TIMEOUT MEMORY_MB sandbox|plain``: one submission's worker.

    The worker's own address space is limited too (to the kernel's, or :data:`WORKER_MB` if that is more):
    a kernel that floods it with output cannot take the machine's memory.
    """
    import resource

    path, out, timeout, memory_mb, isolation = argv
    size = max(int(memory_mb), WORKER_MB) * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (size, size))
    extract_answers(path, out, float(timeout), int(memory_mb), isolation == "sandbox")
    return 0


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1:]))
