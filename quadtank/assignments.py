"""The course's graded assignments: list them, release student notebooks, grade a class's submissions.

An assignment is a MyST notebook of ``book/assignments`` with three kinds
of tagged code cells: one ``variant`` cell (``VARIANT = ...``: what differs
from one student to the next), the ``answer`` cells the student fills in,
each below a markdown task, and ``check`` cells that grade the answer in the
book. :func:`release` writes the student notebooks (``.ipynb``) with the
checks and the solutions taken out and, with a roster, each student's own
variant, drawn from a seed derived from the course secret and the student's
id. :func:`grade` runs each submission in a process of its own, under a
wall-clock timeout and a memory limit, takes the answers out as plain data
(numbers, names, lists) and grades them here, in the instructor's process,
which never runs a line of the submission. The student's notebook can
redefine anything in its own kernel: nothing it does reaches the checks,
which rebuild each student's variant from the id and score every weighted
check on its own (partial credit).

A submission that is not a notebook, does not parse, crashes its kernel,
runs past the timeout or leaves an answer missing or empty gets a score of 0
with a status and a message, and the class's grading goes on.
"""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import hashlib
import hmac
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import dataset, examples, grading, identification, koopman, nmpc, pipeline, setting, settings, simulator, stats
from ._checks import atomic_write, positive, positive_int

__all__ = ["Check", "Answer", "Assignment", "ASSIGNMENTS", "STATUSES", "MEMORY_MB", "TIMEOUT", "Feedback", "plain",
           "variant", "student_variant", "edmd_snapshots", "statistics_samples", "nmpc_checks", "check", "student_notebook",
           "strip_solutions", "release", "read_roster", "grade", "extract_answers"]

#: Where the assignment notebooks are, in a source checkout.
SOURCES = Path(__file__).resolve().parent.parent / "book" / "assignments"
#: Wall-clock limit of one submission's execution by default [s].
TIMEOUT = 900.0
#: Address-space limit of a submission's processes by default [MiB].
MEMORY_MB = 8192
#: What a grade sheet's ``status`` column may say.
STATUSES = ("graded", "not_a_notebook", "wrong_assignment", "unknown_student", "syntax_error", "error", "crashed",
            "timeout", "missing_answer", "tampered")
_MARK = "<<quadtank-answers>>"
#: What a student id may hold (it names files and fills a grade sheet's cell).
_ID = re.compile(r"[A-Za-z0-9_.@+-]{1,64}")


@dataclass(frozen=True)
class Check:
    """One weighted check of an answer."""

    name: str  # what is checked
    weight: float  # points it is worth
    passed: bool  # whether the answer passes it
    message: str  # what the student reads


@dataclass(frozen=True)
class Answer:
    """One answer of an assignment: a variable of the student's notebook, read out as plain data."""

    name: str  # the variable the answer cell defines
    kind: str  # "float", "floats", "int", "str", "strs" or "dict": what it must be read as
    help: str  # what it is, for a message


@dataclass(frozen=True)
class Assignment:
    """An assignment: its notebook, its answers, how a variant is drawn, and how answers are checked."""

    name: str  # the command line's name
    title: str  # its title
    part: str  # the part of the book it belongs to
    source: str  # its MyST notebook in book/assignments
    answers: tuple  # the Answer of each variable graded
    draw: object  # seed (or None: the book's variant) -> dict of plain data
    score: object  # (answers, variant, scale) -> list of Check, whose weights sum to points
    points: float  # the most an answer scores


# ----- the five assignments ---------------------------------------------------------------------------
def _draw_edmd(seed):
    return {"seed": 1 if seed is None else int(seed % 2**31)}


def _edmd_map(v: dict) -> tuple:
    """The variant's (mu, lambda): the theory chapter's (0.9, 0.5) for the book's, else drawn from its seed."""
    if v["seed"] == 1:
        return 0.9, 0.5
    rng = np.random.default_rng([v["seed"], 7])
    return round(float(rng.uniform(0.80, 0.95)), 3), round(float(rng.uniform(0.30, 0.60)), 3)


def edmd_snapshots(v: dict) -> tuple:
    """The EDMD assignment's 200 snapshot pairs ``(X, Y)`` of the slow-manifold map of the variant.

    Parameters
    ----------
    v : dict
        The variant (:func:`variant`).

    Returns
    -------
    tuple of numpy.ndarray
        ``X`` and ``Y = F(X)``, shape (200, 2) each.
    """
    mu, lam = _edmd_map(v)
    X = np.random.default_rng(v["seed"]).uniform(-1.0, 1.0, (200, 2))
    return X, examples.slow_manifold(X, mu, lam)


def _score_edmd(answers, v, scale):
    mu, lam = _edmd_map(v)
    exact = np.sort(np.linalg.eigvals(examples.slow_manifold_koopman(mu, lam)).real)[::-1]
    ev = np.sort(np.asarray(answers["eigenvalues"], float))[::-1]
    out = [Check("three eigenvalues", 1, ev.size == 3, f"{ev.size} eigenvalues given; the invariant subspace has 3.")]
    if ev.size == 3:
        err = float(np.abs(ev - exact).max())
        out.append(Check("the Koopman eigenvalues", 3, err < 1e-3,
                         f"largest error {err:.1e} against the exact mu, mu^2 and lambda (needed: below 1e-3)."))
    else:
        out.append(Check("the Koopman eigenvalues", 3, False, "give three eigenvalues, largest first."))
    w = np.asarray(answers["eigenfunction"], float)
    ok = w.shape == (3,) and abs(w[1]) > 1e-12 and float(np.abs(w / w[1] - [0.0, 1.0, -1.0]).max()) < 1e-2
    out.append(Check("the eigenfunction of lambda", 2, bool(ok),
                     "its coefficients on (x1, x2, x1^2), scaled so that x2's is 1, match phi = x2 - x1^2."
                     if ok else "not yet: which combination of (x1, x2, x1^2) does the map multiply by lambda?"))
    return out


def _draw_dictionary(seed):
    return {"record_seed": 100 if seed is None else 1000 + seed % 9000}


def _score_dictionary(answers, v, scale):
    data = dataset.generate(dataset.ExcitationConfig.at(scale, seed=v["record_seed"]))
    h_est = identification.estimate(data, "ekf")
    try:
        dictionary = koopman.dictionary_from(answers["families"], answers["rbf"], answers["sigma"],
                                             h_est[: data.n_train])
        alpha = positive(answers["alpha"], "alpha")
    except ValueError as exc:
        return [Check("a dictionary", 5, False, str(exc))]
    g = grading.check_dictionary(dictionary, data, h_est, alpha)
    worst, base = g.figures.get("worst_vaf", float("nan")), g.figures.get("baseline_worst_vaf", float("nan"))
    said = " ".join(g.messages)
    return [Check("a model that runs free without diverging", 1, bool(np.isfinite(worst)), said),
            Check("a worst-tank VAF of at least 99 %", 2, bool(worst >= 99.0), f"worst tank {worst:.2f} %."),
            Check("better than the default on the worst tank", 2, bool(worst > base),
                  f"{worst:.2f} % against the default's {base:.2f} %.")]


def _draw_nmpc(seed):
    return {"seed": 0 if seed is None else seed % 1000}


def _nmpc_config(given) -> tuple:
    """The NMPC settings of an answer, or the failed check that says why they are not settings of the plant."""
    try:
        config = nmpc.NMPCConfig(**{k: tuple(x) if isinstance(x, list) else x for k, x in given.items()})
    except (TypeError, ValueError) as exc:
        return None, [Check("NMPC settings", 4, False, f"not valid NMPC settings: {exc}")]
    if (config.u_low, config.u_high, config.du_max) != (0.0, 6.0, 0.5):
        return None, [Check("NMPC settings", 4, False, "keep the plant's limits: u_low = 0, u_high = 6 and "
                                                        "du_max = 0.5 V are not yours to change.")]
    return config, None


def _score_nmpc(answers, v, scale):
    config, refused = _nmpc_config(answers["my_config"])
    if refused:  # said before any model is built
        return refused
    data = dataset.generate(dataset.ExcitationConfig.at(scale))
    h_est = identification.estimate(data, "ekf")
    setup = pipeline.control_setup(data, scale=scale, h_est=h_est)
    model = pipeline.control_models(data, setup, h_est=h_est, with_pinn=False, progress=False)["bilinear_koopman"]
    return nmpc_checks(answers["my_config"], model, v["seed"], simulator.LoopConfig.at(scale))


def nmpc_checks(given: dict, model, seed: int, loop: simulator.LoopConfig) -> list:
    """The NMPC assignment's weighted checks of settings given as plain data, on a model and a noise seed.

    Parameters
    ----------
    given : dict
        The NMPC settings (fields of :class:`quadtank.nmpc.NMPCConfig`; lists become tuples).
    model : Model
        The NMPC's model.
    seed : int
        The noise seed of the variant.
    loop : LoopConfig
        Closed-loop settings.

    Returns
    -------
    list of Check
        Tracking (2 points), calm inputs (1) and no solver failure (1).
    """
    config, refused = _nmpc_config(plain(given))
    if refused:
        return refused
    g = grading.check_nmpc_weights(config, model, "sine", seed=seed, loop=loop)
    f = g.figures
    return [Check("tighter tracking than Table IV", 2, f["rmse"] <= 0.97 * f["baseline_rmse"], g.messages[0]),
            Check("inputs no busier than Table IV's", 1, f["variation"] <= 1.1 * f["baseline_variation"], g.messages[1]),
            Check("no solver failure", 1, f["solver_failures"] == 0, f"{f['solver_failures']} solver failures.")]


def _draw_statistics(seed):
    return {"seed": 7 if seed is None else int(seed % 2**31)}


def statistics_samples(v: dict) -> tuple:
    """The two RMSE samples over ten seeds of the statistics assignment's variant.

    Parameters
    ----------
    v : dict
        The variant (:func:`variant`).

    Returns
    -------
    tuple of numpy.ndarray
        Controller A's and controller B's RMSE over ten seeds [cm].
    """
    rng = np.random.default_rng(v["seed"])
    gap = (0.0, 0.004, 0.012)[v["seed"] % 3]  # B's mean above A's [cm]: not told, the student is to find out
    return (np.round(0.300 + 0.004 * rng.standard_normal(10), 5),
            np.round(0.300 + gap + 0.004 * rng.standard_normal(10), 5))


def _score_statistics(answers, v, scale):
    a, b = statistics_samples(v)
    c = stats.compare(a, b)
    ratio, p = float(answers["ratio"]), float(answers["welch_p"])
    return [Check("the ratio of the means", 1, bool(abs(ratio - c["ratio"]) <= 1e-4 * c["ratio"]),
                  f"yours {ratio:.5f}."),
            Check("Welch's p-value", 2, bool(abs(p - c["welch_p"]) <= 1e-3 * c["welch_p"] + 1e-12),
                  f"yours {p:.3g}: Welch's test does not assume equal variances."),
            Check("the verdict", 2, answers["lower"] == ("yes" if c["a_lower"] else "no"),
                  "A is lower only when both Welch and Mann-Whitney reject equality at 1 % and A's mean is below.")]


def _draw_offset_free(seed):
    if seed is None:
        return {"r": nmpc.NMPCConfig().r}
    return {"r": float(np.round(10 ** np.random.default_rng(seed).uniform(-3, -1), 5))}


def _score_offset_free(answers, v, scale):
    want = nmpc.effort_offset(nmpc.NMPCConfig(r=v["r"]))
    offset = float(answers["offset"])
    return [Check("the offset of the effort term", 3, bool(abs(offset - want) <= 0.02 * want),
                  f"yours {offset:.3e} cm (within 2 % of the steady state's)."),
            Check("the estimator of the offset-free formulation", 2,
                  answers["estimator"] == setting.FORMULATION_ESTIMATORS["offset_free"],
                  "a name of quadtank.estimation's loop estimators: which one estimates a disturbance?")]


#: The assignments, one per main part of the book.
ASSIGNMENTS = {a.name: a for a in (
    Assignment("edmd", "Koopman eigenvalues by EDMD", "theory", "edmd.md",
               (Answer("eigenvalues", "floats", "the three eigenvalues, largest first"),
                Answer("eigenfunction", "floats", "the coefficients of lambda's eigenfunction on (x1, x2, x1^2)")),
               _draw_edmd, _score_edmd, 6),
    Assignment("dictionary", "A Koopman dictionary of your own", "identification", "dictionary.md",
               (Answer("families", "strs", "the elementwise families"), Answer("rbf", "int", "the RBF centres"),
                Answer("sigma", "float", "their width"), Answer("alpha", "float", "the ridge penalty")),
               _draw_dictionary, _score_dictionary, 5),
    Assignment("nmpc_tuning", "Tune the NMPC", "NMPC", "nmpc_tuning.md",
               (Answer("my_config", "dict", "the NMPC settings (horizon, control_horizon, q, r, rd)"),),
               _draw_nmpc, _score_nmpc, 4),
    Assignment("significance", "Is the difference real?", "statistics", "significance.md",
               (Answer("ratio", "float", "mean of A over mean of B"), Answer("welch_p", "float", "Welch's p-value"),
                Answer("lower", "str", "'yes' or 'no': is A significantly lower?")),
               _draw_statistics, _score_statistics, 5),
    Assignment("offset_free", "The offset the effort term leaves", "robustness", "offset_free.md",
               (Answer("offset", "float", "the steady-state offset [cm]"),
                Answer("estimator", "str", "the estimator the offset-free NMPC needs")),
               _draw_offset_free, _score_offset_free, 5),
)}


# ----- variants --------------------------------------------------------------------------------------
def _assignment(name: str) -> Assignment:
    if name not in ASSIGNMENTS:
        raise ValueError(f"assignment must be one of {tuple(ASSIGNMENTS)}, got {name!r}")
    return ASSIGNMENTS[name]


def variant(name: str) -> dict:
    """The book's variant of an assignment (what a notebook without a roster uses).

    Parameters
    ----------
    name : str
        An assignment of :data:`ASSIGNMENTS`.

    Returns
    -------
    dict
        The variant, as plain data.
    """
    return _assignment(name).draw(None)


def student_variant(name: str, student: str, secret: str) -> dict:
    """A student's variant: drawn from a seed derived from the course secret, the assignment and the id.

    Parameters
    ----------
    name : str
        An assignment.
    student : str
        The student's id.
    secret : str
        The course secret (kept by the instructor: without it the variants cannot be told).

    Returns
    -------
    dict
        The variant.
    """
    a = _assignment(name)
    if not isinstance(student, str) or not student.strip():
        raise ValueError(f"student must be a non-empty id, got {student!r}")
    if not isinstance(secret, str) or not secret:
        raise ValueError("secret: a roster's variants need the course secret (--secret)")
    digest = hmac.new(secret.encode(), f"{name}\0{student.strip()}".encode(), hashlib.sha256).digest()
    return a.draw(int.from_bytes(digest[:4], "big"))


# ----- reading answers as plain data -----------------------------------------------------------------
def _plain(kind: str, value, help_: str):
    """An answer read as ``kind``; raises ValueError with what is wrong (missing, empty, the wrong kind)."""
    if isinstance(value, dict) and "__missing__" in value:
        raise ValueError(f"missing ({value['__missing__']})")
    if value is None or value == "..." or (isinstance(value, (list, dict, str)) and len(value) == 0):
        raise ValueError("empty")
    try:
        if kind == "float":
            if isinstance(value, (bool, str, list, dict)):
                raise ValueError("not a number")
            out = float(value)
            if not np.isfinite(out):
                raise ValueError("not a finite number")
            return out
        if kind == "floats":
            if not isinstance(value, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                      for x in value):
                raise ValueError("not a list of numbers")
            out = [float(x) for x in value]
            if not np.all(np.isfinite(out)):
                raise ValueError("not finite numbers")
            return out
        if kind == "int":
            if isinstance(value, bool) or float(value) != int(value):
                raise ValueError("not a whole number")
            return int(value)
        if kind == "str":
            if not isinstance(value, str):
                raise ValueError("not text")
            return value.strip()
        if kind == "strs":
            if isinstance(value, str) or not all(isinstance(x, str) for x in value):
                raise ValueError("not a list of names")
            return [x.strip() for x in value]
        if kind == "dict":
            if not isinstance(value, dict):
                raise ValueError("not a set of named values")
            return value
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{exc} (it should be {help_})") from None
    raise ValueError(f"unknown answer kind {kind!r}")


def check(name: str, answers: dict, variant_: dict | None = None, scale: settings.Scale | None = None) -> dict:
    """Grade answers given as plain data: every weighted check, and the score.

    Parameters
    ----------
    name : str
        An assignment.
    answers : dict
        The answers by variable name (plain data: numbers, text, lists, a dict).
    variant_ : dict, optional
        The student's variant (the book's by default).
    scale : Scale, optional
        The scale of the record and runs the checks rebuild (:func:`quadtank.settings.scale` by default).

    Returns
    -------
    dict
        ``status`` ("graded" or "missing_answer"), ``score``, ``max_score``,
        ``checks`` (each :class:`Check` as a dict) and ``message``.
    """
    a = _assignment(name)
    v = variant(name) if variant_ is None else variant_
    scale = settings.scale() if scale is None else scale
    if not isinstance(answers, dict):
        raise ValueError(f"answers must be a dict of the answers by name, got {type(answers).__name__}")
    answers = {k: plain(x) for k, x in answers.items()}
    top = float(a.points)
    read = {}
    for ans in a.answers:
        try:
            read[ans.name] = _plain(ans.kind, answers.get(ans.name, {"__missing__": "not defined"}), ans.help)
        except ValueError as exc:
            return {"status": "missing_answer", "score": 0.0, "max_score": top, "checks": [],
                    "message": f"`{ans.name}`: {exc}"}
    checks = a.score(read, v, scale)
    score = float(sum(c.weight for c in checks if c.passed))
    failed = [c.name for c in checks if not c.passed]
    return {"status": "graded", "score": score, "max_score": top, "checks": [dataclasses.asdict(c) for c in checks],
            "message": "every check passed" if not failed else "not yet: " + "; ".join(failed)}


class Feedback:
    """A check's result as the book shows it (markdown), from :func:`check`'s dict.

    Parameters
    ----------
    result : dict
        :func:`check`'s result.
    """

    def __init__(self, result: dict):
        self.result = result

    def _repr_markdown_(self) -> str:
        return _feedback_markdown(self.result, None)

    def __repr__(self) -> str:
        return f"{self.result['score']:g} of {self.result['max_score']:g}: {self.result['message']}"


def _feedback_markdown(result: dict, title: str | None) -> str:
    lines = [f"## {title}", ""] if title else []
    lines.append(f"**{result['score']:g} of {result['max_score']:g} points** ({result['status']}): {result['message']}")
    lines.append("")
    for c in result.get("checks", []):
        lines.append(f"- {'passed' if c['passed'] else 'not yet'} ({c['weight']:g} points) {c['name']}: {c['message']}")
    return "\n".join(lines) + "\n"


# ----- release ----------------------------------------------------------------------------------------
def _source(a: Assignment, book: Path | None) -> Path:
    path = (SOURCES if book is None else Path(book)) / a.source
    if not path.is_file():
        raise ValueError(f"book: no {a.source} under {path.parent} (pass the book's assignments folder)")
    return path


_SOLUTION = re.compile(r"^(`{3,})\{solution\}[^\n]*\n.*?^\1[ \t]*$\n?", re.M | re.S)
_DIRECTIVE = re.compile(r"^(`{3,})\{(exercise|admonition)\}([^\n]*)\n(.*?)^\1[ \t]*$", re.M | re.S)


def strip_solutions(text: str) -> str:
    """A page's markdown with every sphinx-exercise ``{solution}`` block taken out.

    Parameters
    ----------
    text : str
        MyST markdown.

    Returns
    -------
    str
        The markdown without solutions.
    """
    return _SOLUTION.sub("", text)


def _plain_markdown(text: str) -> str:
    """MyST as Jupyter renders it: solutions out, exercises and hints as plain markdown."""
    text = _SOLUTION.sub("", text)

    def directive(m):
        body = "\n".join(ln for ln in m.group(4).splitlines() if not ln.startswith(":")).strip()
        head = "**Exercise.**" if m.group(2) == "exercise" else f"**{m.group(3).strip() or 'Note'}.**"
        return f"{head} {body}" if m.group(2) == "exercise" else f"{head}\n\n{body}"

    return _DIRECTIVE.sub(directive, text).strip()


def student_notebook(name: str, student: str | None = None, variant_: dict | None = None, book: Path | None = None):
    """The student notebook of an assignment: checks and solutions out, the variant in, answers tagged.

    Parameters
    ----------
    name : str
        An assignment.
    student : str, optional
        The student's id, recorded in the notebook's metadata.
    variant_ : dict, optional
        The student's variant (the book's by default).
    book : pathlib.Path, optional
        The folder of the assignment notebooks (the checkout's by default).

    Returns
    -------
    nbformat.NotebookNode
        The notebook.
    """
    import jupytext

    a = _assignment(name)
    nb = jupytext.read(_source(a, book))
    v = variant(name) if variant_ is None else variant_
    cells, answers = [], 0
    for cell in nb.cells:
        tags = set(cell.get("metadata", {}).get("tags", []))
        if cell.cell_type == "code" and "check" in tags:
            if cells and cells[-1].cell_type == "markdown" and re.fullmatch(r"#+ [^\n]*", cells[-1].source):
                cells.pop()  # the check's heading goes with it
            continue  # hidden checks stay with the instructor
        if cell.cell_type == "markdown":
            cell.source = _plain_markdown(cell.source)
            if not cell.source:
                continue
        if cell.cell_type == "code" and "variant" in tags:
            cell.source = f"VARIANT = {json.dumps(v)}  # your variant of this assignment: keep it as it is"
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
            answers += "answer" in tags
        cells.append(cell)
    if answers == 0:
        raise ValueError(f"{a.source}: no cell is tagged 'answer'")
    nb.cells = cells
    nb.metadata.pop("jupytext", None)
    nb.metadata.pop("mystnb", None)
    nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python", "name": "python3"}
    nb.metadata["quadtank"] = {"assignment": name, "student": student}
    return nb


def read_roster(path) -> list:
    """Student ids from a roster CSV: its ``student`` column (or its first, without that header).

    Parameters
    ----------
    path : str or os.PathLike
        The roster.

    Returns
    -------
    list of str
        The ids, in the roster's order.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"students: no roster at {path}")
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(x.strip() for x in r)]
    if not rows:
        raise ValueError(f"students: {path} is empty")
    head = [c.strip().lower() for c in rows[0]]
    col = head.index("student") if "student" in head else None
    ids = ([(r[col] if col < len(r) else "").strip() for r in rows[1:]] if col is not None
           else [r[0].strip() for r in rows])
    if not ids or not all(ids):
        raise ValueError(f"students: {path} has an empty student id")
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise ValueError(f"students: {path} lists {twice[0]!r} twice")
    for i in ids:
        if not _ID.fullmatch(i) or i.startswith(("+", "-", "@", ".")):
            raise ValueError(f"students: id {i!r} has characters a file name cannot carry")
    return ids


def release(name: str, out, students=None, secret: str | None = None, book: Path | None = None) -> list:
    """Write the student notebooks of an assignment: one, or one per student of a roster, each with its variant.

    Parameters
    ----------
    name : str
        An assignment.
    out : str or os.PathLike
        Folder to write to (``NAME.ipynb``, or ``STUDENT/NAME.ipynb`` per student).
    students : str or os.PathLike or list, optional
        A roster CSV (:func:`read_roster`) or a list of ids.
    secret : str, optional
        The course secret; needed with a roster.
    book : pathlib.Path, optional
        The folder of the assignment notebooks.

    Returns
    -------
    list of pathlib.Path
        The notebooks written.
    """
    import nbformat

    _assignment(name)
    ids = None if students is None else (read_roster(students) if isinstance(students, (str, os.PathLike))
                                         else list(students))
    if ids is not None and not secret:
        raise ValueError("secret: a roster's variants need the course secret (--secret)")
    for i in ids or []:
        if not (isinstance(i, str) and _ID.fullmatch(i)) or i.startswith(("+", "-", "@", ".")):
            raise ValueError(f"students: id {i!r} has characters a file name cannot carry")
    out = Path(out)
    written = []
    for sid in ids or [None]:
        v = variant(name) if sid is None else student_variant(name, sid, secret)
        nb = student_notebook(name, sid, v, book)
        path = out / f"{name}.ipynb" if sid is None else out / sid / f"{name}.ipynb"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w") as fh:
            nbformat.write(nb, fh)
        written.append(path)
    return written


# ----- grading -----------------------------------------------------------------------------------------
def plain(x):
    """An answer as plain data: dicts, lists, text, numbers (a dataclass becomes a dict, an array a list).

    Parameters
    ----------
    x : object
        The answer.

    Returns
    -------
    object
        JSON-ready data; a non-finite number becomes its text, anything else its ``repr``.
    """
    import math

    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if hasattr(x, "__dataclass_fields__"):
        return {k: plain(getattr(x, k)) for k in x.__dataclass_fields__}
    if isinstance(x, (str, bool)) or x is None:
        return x
    if hasattr(x, "tolist"):
        return plain(x.tolist())
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (int, float)):
        return x if math.isfinite(x) else str(x)
    if x is Ellipsis:
        return "..."
    return repr(x)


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
print({_MARK!r} + _qt_json.dumps(_qt_out))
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
        if _MARK in text:
            answers = json.loads(text.split(_MARK, 1)[1].strip().splitlines()[0])
    with atomic_write(out, "w") as fh:
        json.dump({"status": status, "answers": answers, "errors": errors}, fh)


def _package_digest() -> str:
    root = Path(__file__).resolve().parent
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
        cmd = [sys.executable, "-m", "quadtank.assignments", str(prepared), str(result), str(timeout), str(memory_mb)]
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
    if student is not None and not (isinstance(student, str) and _ID.fullmatch(student)):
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


def grade(name: str, submissions, out, timeout: float = TIMEOUT, jobs: int = 1, feedback=None,
          memory_mb: int = MEMORY_MB, students=None, secret: str | None = None, gradescope=None,
          scale: settings.Scale | None = None, progress: bool = False) -> list:
    """Grade a class's submissions: each run in its own process, its answers checked here; a CSV grade sheet.

    Parameters
    ----------
    name : str
        The assignment.
    submissions : sequence of str or os.PathLike
        The notebooks (anything else is graded 0 as ``not_a_notebook``).
    out : str or os.PathLike
        The grade sheet (CSV: submission, student, assignment, score, max_score, status, feedback).
    timeout : float
        Wall-clock limit of one submission's execution [s].
    jobs : int
        Submissions run at once.
    feedback : str or os.PathLike, optional
        Folder for each submission's feedback (markdown).
    memory_mb : int
        Address-space limit of a submission's processes [MiB].
    students : str or os.PathLike or list, optional
        The roster: a submission of another id is graded 0 (``unknown_student``).
    secret : str, optional
        The course secret the variants were released with.
    gradescope : str or os.PathLike, optional
        A Gradescope ``results.json`` (one submission only).
    scale : Scale, optional
        The scale of the checks' records and runs (:func:`quadtank.settings.scale` by default).
    progress : bool
        Say on stderr what will run, and show a progress bar there (unless progress bars are disabled).

    Returns
    -------
    list of dict
        One row per submission, with its checks.
    """
    a = _assignment(name)
    positive(timeout, "timeout")
    positive_int(jobs, "jobs")
    positive_int(memory_mb, "memory_mb")
    paths = [Path(p) for p in submissions]
    if not paths:
        raise ValueError("submissions: give at least one notebook")
    if gradescope is not None and len(paths) != 1:
        raise ValueError("gradescope: a results.json is for one submission; give one")
    roster = None if students is None else set(read_roster(students) if isinstance(students, (str, os.PathLike))
                                               else students)
    if roster is not None and not secret:
        raise ValueError("secret: a roster's variants were drawn with the course secret (--secret)")
    scale = settings.scale() if scale is None else scale
    if feedback is not None:
        Path(feedback).mkdir(parents=True, exist_ok=True)  # a folder that cannot be made is said before any run
    progress = progress and not settings.progress_disabled()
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
        futures = {pool.submit(_grade_one, a, p, roster, secret, timeout, memory_mb, scale): i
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
        folder = Path(feedback)
        folder.mkdir(parents=True, exist_ok=True)
        used = set()
        for r in rows:
            stem = re.sub(r"[^A-Za-z0-9_.@+-]", "_", r["student"] or Path(r["submission"]).stem).lstrip(".") or "x"
            while f"{stem}-{name}.md" in used:  # two submissions of one student: both kept
                stem += "_"
            used.add(f"{stem}-{name}.md")
            with atomic_write(folder / f"{stem}-{name}.md", "w") as fh:
                fh.write(_feedback_markdown({"score": r["score"], "max_score": r["max_score"], "status": r["status"],
                                             "message": r["feedback"], "checks": r["checks"]}, f"{a.title}: {stem}"))
    if gradescope is not None:
        r = rows[0]
        tests = [{"name": c["name"], "score": c["weight"] if c["passed"] else 0.0, "max_score": c["weight"],
                  "output": c["message"]} for c in r["checks"]]
        with atomic_write(gradescope, "w") as fh:
            json.dump({"score": r["score"], "output": f"{r['status']}: {r['feedback']}", "tests": tests}, fh, indent=1)
    return rows


def _write_sheet(rows: list, out: Path) -> None:
    cols = ("submission", "student", "assignment", "score", "max_score", "status", "feedback")
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({c: r[c] for c in cols})


def _worker(argv) -> int:
    """``python -m quadtank.assignments NOTEBOOK OUT.json TIMEOUT MEMORY_MB``: the worker of one submission.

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

