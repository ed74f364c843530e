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
from quadtank.course.catalogue import MEMORY_MB, STUDENT_ID, STUDENT_MARK, TIMEOUT, assignment_named, plain
from quadtank.course.release import read_roster
from quadtank.course.variants import check, feedback_markdown, student_variant, variant

if TYPE_CHECKING:
    from quadtank.course.catalogue import Assignment

__all__ = ["GradingSettings", "extract_answers", "grade"]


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


def extract_answers(path, out, cell_timeout: float = TIMEOUT) -> None:
    """Execute a prepared submission with nbclient and write its answers as JSON (the worker's job).

    This runs in the worker process :func:`grade` starts for one
    submission, under its limits; the student's code runs in the kernel
    this starts. The JSON holds ``answers`` (the last cell's plain data),
    ``errors`` (each failing cell's error name and message) and ``status``.

    Parameters
    ----------
    path : str or os.PathLike
        The prepared notebook (the submission with its variant and the extraction cell).
    out : str or os.PathLike
        Where to write the JSON.
    cell_timeout : float
        Limit of one cell [s].
    """
    import nbclient
    import nbformat

    nb = nbformat.read(str(path), as_version=4)
    def named(notebook):  # the kernel leads a session of its own: name it, so that the grader can end it
        process = getattr(getattr(client.km, "provisioner", None), "process", None)
        if process is not None:
            (Path(out).parent / f"kernel-{process.pid}.pid").write_text(str(process.pid))

    client = nbclient.NotebookClient(nb, timeout=cell_timeout, kernel_name="python3", allow_errors=True,
                                     resources={"metadata": {"path": str(Path(path).parent)}},
                                     on_notebook_start=named)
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
            answers = json.loads(text.split(STUDENT_MARK, 1)[1].strip().splitlines()[0])
    with atomic_write(out, "w") as fh:
        json.dump({"status": status, "answers": answers, "errors": errors}, fh)


def _package_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _run_submission(a: Assignment, path: Path, student, v: dict, timeout: float, memory_mb: int) -> dict:
    """Execute one submission in a worker process of its own and read its answers back."""
    import nbformat

    with tempfile.TemporaryDirectory(prefix="quadtank-grade-") as tmp:
        nb = nbformat.read(str(path), as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code" and "variant" in cell.get("metadata", {}).get("tags", []):
                cell.source = f"VARIANT = {json.dumps(v)}"  # the grader's variant, whatever the submission says
        nb.cells.append(nbformat.v4.new_code_cell(_extraction_cell(a)))
        prepared, result = Path(tmp) / "submission.ipynb", Path(tmp) / "answers.json"
        nbformat.write(nb, str(prepared))
        env = {k: x for k, x in os.environ.items() if not k.startswith("QUADTANK_FINDINGS")}
        env.update(QUADTANK_CACHE=str(Path(tmp) / "cache"), HOME=tmp, TQDM_DISABLE="1")
        cmd = [sys.executable, "-m", "quadtank.course.grader", str(prepared), str(result), str(timeout), str(memory_mb)]
        proc = subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill(proc, tmp)
            return {"status": "timeout", "message": f"the notebook ran past the {timeout:g} s limit"}
        finally:
            _kill(proc, tmp)
        if not result.is_file():
            tail = (err or b"").decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            return {"status": "crashed", "message": f"the notebook's execution stopped: {tail[0][:300]}"}
        return json.loads(result.read_text())


def _kill(proc, tmp) -> None:
    """End the worker and its kernel (the kernel leads a session of its own, which the worker's pid file names)."""
    for pid_file in Path(tmp).glob("kernel-*.pid"):
        try:
            os.killpg(int(pid_file.read_text()), signal.SIGKILL)
        except (OSError, ValueError):
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        pass
    proc.wait()


def _grade_one(a: Assignment, path: Path, roster, secret, timeout, memory_mb, scale) -> dict:
    """One submission's row of the grade sheet (and its checks)."""
    import nbformat

    row = {"submission": str(path), "student": "", "assignment": a.name, "score": 0.0,
           "max_score": float(a.points), "status": "", "feedback": "", "checks": []}
    try:
        nb = nbformat.read(str(path), as_version=4)
        nbformat.validate(nb)
    except Exception as exc:  # noqa: BLE001 - whatever makes the file unreadable is the submission's
        return {**row, "status": "not_a_notebook", "feedback": f"not a Jupyter notebook: {type(exc).__name__}"}
    meta = nb.metadata.get("quadtank", {}) if isinstance(nb.metadata.get("quadtank"), dict) else {}
    student = meta.get("student")
    if student is not None and not (isinstance(student, str) and STUDENT_ID.fullmatch(student)):
        return {**row, "status": "unknown_student", "feedback": "the notebook's student id is not an id"}
    row["student"] = student or ""
    if meta.get("assignment") != a.name:
        return {**row, "status": "wrong_assignment",
                "feedback": f"this notebook is {meta.get('assignment')!r}, not the {a.name!r} assignment"}
    if roster is not None and student not in roster:
        return {**row, "status": "unknown_student", "feedback": f"student {student!r} is not on the roster"}
    v = student_variant(a.name, student, secret) if (secret and student) else variant(a.name)
    ran = _run_submission(a, path, student, v, timeout, memory_mb)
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
        The notebooks (anything else is graded 0 as ``not_a_notebook``).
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
    paths = [Path(p) for p in submissions]
    if not paths:
        raise ValueError("submissions: give at least one notebook")
    if gradescope is not None and len(paths) != 1:
        raise ValueError("gradescope: a results.json is for one submission; give one")
    roster = None if students is None else set(read_roster(students) if isinstance(students, (str, os.PathLike))
                                               else students)
    if roster is not None and not secret:
        raise ValueError("secret: a roster's variants were drawn with the course secret (--secret)")
    scale = scales.scale() if settings.scale is None else settings.scale
    if feedback is not None:
        Path(feedback).mkdir(parents=True, exist_ok=True)  # a folder that cannot be made is said before any run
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
        futures = {pool.submit(_grade_one, a, p, roster, secret, timeout, settings.memory_mb, scale): i
                   for i, p in enumerate(paths)}
        for fut in concurrent.futures.as_completed(futures):
            rows[futures[fut]] = fut.result()
            if bar is not None:
                bar.update()
    if bar is not None:
        bar.close()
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
    """``python -m quadtank.course.grader NOTEBOOK OUT.json TIMEOUT MEMORY_MB``: the worker of one submission.

    The memory limit is set here, before the kernel starts, so that the kernel inherits it.
    """
    import resource

    path, out, timeout, memory_mb = argv
    size = int(memory_mb) * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (size, size))
    extract_answers(path, out, float(timeout))
    return 0


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1:]))
