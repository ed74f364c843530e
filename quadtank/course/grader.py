"""Grading a class's submissions, each out of process."""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import hashlib
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from quadtank.core import scales
from quadtank.core.files import atomic_write
from quadtank.course import sandbox, worker
from quadtank.course.catalogue import STUDENT_ID, assignment_named
from quadtank.course.journal import Journal
from quadtank.course.release import read_roster
from quadtank.course.settings import GradingSettings
from quadtank.course.variants import feedback_markdown, student_variant, variant, variant_digest

if TYPE_CHECKING:
    from quadtank.course.catalogue import Assignment

__all__ = ["grade", "submission_paths", "NOTEBOOK_MAX", "CELL_MAX"]

#: Largest notebook graded [bytes].
NOTEBOOK_MAX = 16_000_000

#: Longest cell source graded [characters].
CELL_MAX = 1_000_000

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


@dataclass(frozen=True)
class _Grading:
    """What every row of one grading shares."""

    a: Assignment  # the assignment
    roster: frozenset | None  # the ids of the class, or None
    secret: str | None  # the course secret
    settings: GradingSettings  # the limits
    scale: scales.Scale  # of the checks
    client: object = None  # a dask.distributed Client that runs the submissions; None: this machine

    def execute(self, notebook: str, v: dict, row: dict) -> dict:
        """:func:`quadtank.course.worker.execute`, here or on the cluster's next free worker."""
        if self.client is None:
            return worker.execute(self.a.name, notebook, v, self.settings, self.scale, row)
        return self.client.submit(worker.execute, self.a.name, notebook, v, self.settings, self.scale, row,
                                  pure=False).result()


def _row_of(g: _Grading, path: Path, journal: Journal) -> dict:
    """A submission's row: the journal's, if an earlier run of the same request finished it, else graded now.

    A failure of the grader itself is the row's ``grader_error``, and is not
    kept: a resumed grading tries that submission again.
    """
    data, refused = _read_submission(path)
    key = journal.key(path, data if data is not None else refused.encode())
    kept = journal.get(key)
    if kept is not None:
        return kept
    try:
        row = _grade_one(g, path, data, refused)
    except Exception as exc:  # noqa: BLE001 - one submission's failure must not stop the class
        return {**_blank_row(g.a, path), "status": "grader_error",
                "feedback": f"the grader failed on this submission ({type(exc).__name__}: {exc})"[:300]}
    journal.put(key, row)
    return row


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


def _grade_one(g: _Grading, path: Path, data: bytes | None, refused: str) -> dict:
    """One submission's row of the grade sheet (and its checks), from its bytes or why they were not read."""
    import nbformat

    a, roster, secret = g.a, g.roster, g.secret
    row = _blank_row(a, path)
    if refused:
        return {**row, "status": "not_a_notebook", "feedback": refused}
    try:
        nb = nbformat.reads(data.decode(), as_version=4)
        nbformat.validate(nb)
    except Exception as exc:  # noqa: BLE001 - whatever makes the file unreadable is the submission's
        return {**row, "status": "not_a_notebook", "feedback": f"not a Jupyter notebook: {type(exc).__name__}"}
    for i, cell in enumerate(nb.cells):
        if len(cell.source) > CELL_MAX:
            return {**row, "status": "not_a_notebook", "feedback": f"cell {i + 1} is over {CELL_MAX} characters"}
        if cell.cell_type == "code":  # what the student's own run printed is not graded, nor carried along
            cell.outputs, cell.execution_count = [], None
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
    return g.execute(nbformat.writes(nb), v, row)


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
        Say on stderr what will run, what an earlier run of the same request
        finished (the journal, ``OUT.journal``, which a killed grading leaves
        and the next one resumes from), and show a progress bar there
        (unless progress bars are disabled).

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
    Path(out).parent.mkdir(parents=True, exist_ok=True)  # the sheet's folder holds the journal as rows finish
    if feedback is not None:
        Path(feedback).mkdir(parents=True, exist_ok=True)  # a folder that cannot be made is said before any run
    if settings.sandbox and settings.scheduler is None:  # bwrap missing or unable to start: said before any run
        sandbox.check_sandbox(settings.memory_mb)
    probe = sandbox.task_group(f"probe-{os.getpid()}-{id(paths)}")
    if probe is None:
        print(f"note: no pids cgroup can be made here, so a submission's processes are not capped at "
              f"{sandbox.MAX_TASKS}; its time limit and PID namespace still hold", file=sys.stderr)
    sandbox.end_group(probe)
    tell, progress = progress, progress and not scales.progress_disabled()  # notes are said without a bar too
    if progress:
        print(f"grading {len(paths)} submission(s) of {name}: each runs for up to {timeout:g} s, {jobs} at a time",
              file=sys.stderr)
    before = worker.package_digest()
    g = _Grading(a, None if roster is None else frozenset(roster), secret, settings, scale)
    journal = Journal(Path(out), _request_digest(g, before))
    if tell and journal.resumed:
        print(f"resuming: {journal.resumed} submission(s) were graded by an earlier run of this request",
              file=sys.stderr)
    rows = _grade_all(g, paths, journal, progress)
    _flag_duplicates(rows)
    if tell and rows and all(r["status"] == "variant_mismatch" for r in rows):
        print("note: no submission's variant is the one this secret draws: is it the secret the notebooks were "
              "released with?", file=sys.stderr)
    if not settings.sandbox:
        for r in rows:
            r["feedback"] = f"{r['feedback']} (graded without a sandbox)".strip()
    if worker.package_digest() != before:
        journal.remove()
        for r in rows:
            r.update(status="tampered", score=0.0, feedback="the package's source changed while grading")
        raise RuntimeError("the quadtank package changed on disk while submissions ran: no grade is written; "
                           "grade as a user who cannot write to the package")
    _write_sheet(rows, Path(out))
    if feedback is not None:
        _write_feedback(rows, a, Path(feedback))
    if gradescope is not None:
        _write_gradescope(rows[0], gradescope)
    journal.remove()
    return rows


def _request_digest(g: _Grading, package: str) -> str:
    """A digest of everything besides a submission that its row depends on (the secret only through an HMAC)."""
    import hmac

    keyed = None if g.secret is None else hmac.new(g.secret.encode(), b"quadtank journal", hashlib.sha256).hexdigest()
    s = g.settings
    return hashlib.sha256(json.dumps([g.a.name, sorted(g.roster or []), g.roster is None, keyed, s.timeout,
                                      s.memory_mb, s.sandbox, dataclasses.asdict(g.scale), package]).encode()
                          ).hexdigest()


def _grade_all(g: _Grading, paths: list, journal: Journal, progress: bool) -> list:
    """Every submission's row, ``settings.jobs`` at a time; an interruption ends every running one at once.

    On a SIGTERM or Ctrl-C the journal stops taking rows (the killed ones are
    not finished), every worker and check process is ended, and the threads
    unwind, removing their temporary folders, before the interruption goes on.
    """
    rows, bar, jobs = [None] * len(paths), None, g.settings.jobs
    if g.settings.scheduler is not None:
        g = dataclasses.replace(g, client=_cluster(g.settings.scheduler))
        jobs = max(jobs, sum(g.client.nthreads().values()))  # one submission per worker thread at a time
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(paths), desc=f"grading {g.a.name}", file=sys.stderr)
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=jobs)
    worker.allow_starts()
    try:
        futures = {pool.submit(_row_of, g, p, journal): i for i, p in enumerate(paths)}
        for fut in concurrent.futures.as_completed(futures):
            rows[futures[fut]] = fut.result()
            if bar is not None:
                bar.update()
    except BaseException:
        journal.close()
        worker.stop_all()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if g.client is not None:
            g.client.close()
        if bar is not None:
            bar.close()
    return rows


def _cluster(address: str):
    """A client of the dask.distributed scheduler at ``address``, whose every worker runs this very package."""
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("scheduler: grading on a cluster needs dask.distributed (pip install 'dask[distributed]')"
                         ) from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"scheduler: no dask scheduler answers at {address} ({exc})") from None
    mine, theirs = worker.package_digest(), client.run(worker.package_digest)
    other = sorted(w for w, digest in theirs.items() if digest != mine)
    if not theirs or other:
        client.close()
        raise ValueError(f"scheduler: {'no worker is connected' if not theirs else other[0] + ' runs another quadtank'}"
                         " (every worker must run this package's source)")
    return client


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
