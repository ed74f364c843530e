"""The course's graded assignments: their answers, variants and checks."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadtank import koopman, nmpc
from quadtank.core.validate import positive
from quadtank.course import checks
from quadtank.course.checks import Check
from quadtank.data import dataset, setting
from quadtank.loop import simulator
from quadtank.studies import book_models, stats, toys
from quadtank.sysid import identification

__all__ = [
    "TIMEOUT", "MEMORY_MB", "STATUSES", "Answer", "Assignment", "edmd_snapshots", "nmpc_checks",
    "statistics_samples", "ASSIGNMENTS", "plain",
]

#: Where the assignment notebooks are, in a source checkout.
SOURCES = Path(__file__).resolve().parent.parent.parent / "book" / "assignments"

#: Wall-clock limit of one submission's execution by default [s].
TIMEOUT = 900.0

#: Address-space limit of a submission's processes by default [MiB].
MEMORY_MB = 8192

#: What a grade sheet's ``status`` column may say.
STATUSES = ("graded", "not_a_notebook", "wrong_assignment", "unknown_student", "syntax_error", "error", "crashed",
            "timeout", "missing_answer", "tampered", "grader_error")

STUDENT_MARK = "<<quadtank-answers>>"

#: What a student id may hold (it names files and fills a grade sheet's cell).
STUDENT_ID = re.compile(r"[A-Za-z0-9_.@+-]{1,64}")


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
    return X, toys.slow_manifold(X, mu, lam)


def _score_edmd(answers, v, scale):
    mu, lam = _edmd_map(v)
    exact = np.sort(np.linalg.eigvals(toys.slow_manifold_koopman(mu, lam)).real)[::-1]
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
                     if ok else "which combination of (x1, x2, x1^2) does the map multiply by lambda?"))
    return out


def _draw_dictionary(seed):
    return {"record_seed": 100 if seed is None else 1000 + seed % 9000}


def _score_dictionary(answers, v, scale):
    data = dataset.generate(dataset.ExcitationConfig.at(scale, seed=v["record_seed"]))
    h_est = identification.estimate(data, "ekf")
    try:
        dictionary = koopman.dictionary(h_est[: data.n_train], answers["families"], answers["rbf"], answers["sigma"])
        alpha = positive(answers["alpha"], "alpha")
    except ValueError as exc:
        return [Check("a dictionary", checks.DICTIONARY_POINTS, False, str(exc))]
    return checks.check_dictionary(dictionary, data, h_est, alpha)


def _draw_nmpc(seed):
    return {"seed": 0 if seed is None else seed % 1000}


def _nmpc_config(given) -> tuple:
    """The NMPC settings of an answer, or the failed check that says why they are not settings of the plant."""
    try:
        config = nmpc.NMPCConfig(**{k: tuple(x) if isinstance(x, list) else x for k, x in given.items()})
    except (TypeError, ValueError) as exc:
        return None, [Check("NMPC settings", checks.NMPC_POINTS, False, f"not valid NMPC settings: {exc}")]
    refused = checks.settings_check(config)
    return (None, refused) if refused else (config, None)


def _score_nmpc(answers, v, scale):
    config, refused = _nmpc_config(answers["my_config"])
    if refused:  # said before any model is built
        return refused
    data = dataset.generate(dataset.ExcitationConfig.at(scale))
    h_est = identification.estimate(data, "ekf")
    setup = book_models.control_setup(data, scale=scale, h_est=h_est)
    model = book_models.control_models(data, setup, h_est=h_est, names=("bilinear_koopman",),
                                       progress=False)["bilinear_koopman"]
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
        Tracking (2 points), calm inputs (1), and no solver failure with
        every constraint met (1): :func:`quadtank.course.checks.check_nmpc_weights`.
    """
    config, refused = _nmpc_config(plain(given))
    if refused:
        return refused
    return checks.check_nmpc_weights(config, model, "sine", seed=seed, loop=loop)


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
    gap = (0.0, 0.006, 0.016)[v["seed"] % 3]  # B's mean above A's [cm]: not told, the student is to find out
    # B spreads 2.5 times as much as A: the pooled variance of Student's t is then not Welch's, on every variant
    return (np.round(0.300 + 0.004 * rng.standard_normal(10), 5),
            np.round(0.300 + gap + 0.010 * rng.standard_normal(10), 5))


#: Relative tolerance of a Welch p-value: far below Student's t's or a one-sided test's difference on any variant.
WELCH_RTOL = 1e-6


def _score_statistics(answers, v, scale):
    a, b = statistics_samples(v)
    c = stats.compare(a, b)
    ratio, p = float(answers["ratio"]), float(answers["welch_p"])
    return [Check("the ratio of the means", 1, bool(abs(ratio - c["ratio"]) <= 1e-4 * c["ratio"]),
                  f"yours {ratio:.5f}."),
            Check("Welch's p-value", 2, bool(abs(p - c["welch_p"]) <= WELCH_RTOL * c["welch_p"]),
                  f"yours {p:.6g}: Welch's two-sided test, which does not assume equal variances."),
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
def assignment_named(name: str) -> Assignment:
    if name not in ASSIGNMENTS:
        raise ValueError(f"assignment must be one of {tuple(ASSIGNMENTS)}, got {name!r}")
    return ASSIGNMENTS[name]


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
