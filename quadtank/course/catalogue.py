"""The course's graded assignments: their answers, variants and checks."""

from __future__ import annotations

import dataclasses
import functools
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadtank import koopman, nmpc, plant
from quadtank.core import scales
from quadtank.core.validate import positive
from quadtank.course import checks
from quadtank.course.checks import Check
from quadtank.data import dataset, setting
from quadtank.loop import simulator
from quadtank.studies import book_models, stats, toys
from quadtank.sysid import identification

__all__ = ["TIMEOUT", "MEMORY_MB", "STATUSES", "Answer", "Assignment", "nmpc_checks", "ASSIGNMENTS", "plain",
           "NMPC_FIELDS", "dictionary_record"]

#: Where the assignment notebooks are: package data (the book's ``book/assignments``, which the package links to).
SOURCES = Path(__file__).resolve().parent / "assignments"

#: Wall-clock limit of one submission's execution by default [s].
TIMEOUT = 900.0

#: Address-space limit of a submission's processes by default [MiB].
MEMORY_MB = 8192

#: What a grade sheet's ``status`` column may say.
STATUSES = ("graded", "not_a_notebook", "wrong_assignment", "unknown_student", "identity_mismatch",
            "duplicate_student", "variant_mismatch", "syntax_error", "error", "crashed", "timeout", "missing_answer",
            "tampered", "grader_error")

STUDENT_MARK = "<<quadtank-answers>>"

#: What a student id may hold (it names files and fills a grade sheet's cell).
STUDENT_ID = re.compile(r"[A-Za-z0-9_.@+-]{1,64}")


@dataclass(frozen=True)
class Answer:
    """One answer of an assignment: a variable of the student's notebook, read out as plain data, and its schema."""

    name: str  # the variable the answer cell defines
    kind: str  # "float", "floats", "int", "str", "strs" or "dict": what it must be read as
    help: str  # what it is, for a message
    low: float = -1e6  # least value of a number, or of each number of a list [the answer's unit]
    high: float = 1e6  # largest value of a number, or of each number of a list [the answer's unit]
    size: int = 16  # most items of a list or a dict, or characters of a text [-]
    read: object = None  # a further reader of a dict (value -> value, raising ValueError); None: none


#: The NMPC settings a student gives, each with its bounds; every other field keeps NMPCConfig's default.
NMPC_FIELDS = {"horizon": (1, 60), "control_horizon": (1, 60), "move_block": (1, 60), "q": (0.0, 1e7),
               "r": (0.0, 1e7), "rd": (0.0, 1e7), "level_max": (1.0, 100.0), "u_low": (-100.0, 100.0),
               "u_high": (-100.0, 100.0), "du_max": (-100.0, 100.0)}


def _nmpc_schema(given: dict) -> dict:
    """NMPC settings as a student may give them: known fields, bounded; the solver's own left at their defaults."""
    default = dataclasses.asdict(nmpc.NMPCConfig())
    for key, value in given.items():
        if key not in default:
            raise ValueError(f"{key!r} is not a field of quadtank.nmpc.NMPCConfig")
        if key not in NMPC_FIELDS:
            if (tuple(value) if isinstance(value, list) else value) != default[key]:
                raise ValueError(f"{key} is not yours to change (keep {default[key]!r})")
            continue
        if key == "level_max" and value is None:
            continue
        numbers = value if key == "q" and isinstance(value, list) else [value]
        low, high = NMPC_FIELDS[key]
        if (key == "q" and len(numbers) != 4) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and low <= x <= high for x in numbers):
            raise ValueError(f"{key} must be {'four numbers' if key == 'q' else 'a number'} in [{low:g}, {high:g}], "
                             f"got {value!r}")
    return given


@dataclass(frozen=True)
class Assignment:
    """An assignment: its notebook, its answers, how a variant is drawn, and how answers are checked."""

    name: str  # the command line's name
    title: str  # its title
    part: str  # the part of the book it belongs to
    source: str  # its MyST notebook in the course's assignments folder
    answers: tuple  # the Answer of each variable graded
    draw: object  # seed (or None: the book's variant) -> dict of plain data
    score: object  # (answers, variant, scale) -> list of Check, whose weights sum to points; a missing answer is None
    points: float  # the most an answer scores
    shown: tuple  #: the variant's keys a student's notebook carries; the others stay with the instructor


def _missing(answers: dict, *names) -> str | None:
    """Why a check cannot be scored: the first of ``names`` whose answer is missing, or None."""
    for name in names:
        if answers.get(name) is None:
            return f"`{name}` is not answered yet: this part earns no points."
    return None


# ----- the five assignments ---------------------------------------------------------------------------
def _draw_edmd(seed):
    """Snapshot pairs of a slow-manifold map whose mu, lambda and curvature c stay hidden (the book's: 0.9, 0.5, 1)."""
    if seed is None:
        mu, lam, c, rng = 0.9, 0.5, 1.0, np.random.default_rng(1)
    else:
        rng = np.random.default_rng([int(seed), 7])
        mu, lam = round(float(rng.uniform(0.80, 0.95)), 3), round(float(rng.uniform(0.30, 0.60)), 3)
        c = round(float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 5.0)), 6)
    X = np.round(rng.uniform(-1.0, 1.0, (200, 2)), 4)
    Y = np.round(toys.slow_manifold(X, mu, lam, c), 10)
    return {"X": X.tolist(), "Y": Y.tolist(), "mu": mu, "lam": lam, "c": c}


def _score_edmd(answers, v, scale):
    exact = np.sort(np.linalg.eigvals(toys.slow_manifold_koopman(v["mu"], v["lam"], v["c"])).real)[::-1]
    out = []
    blank = _missing(answers, "eigenvalues")
    ev = np.sort(np.asarray(answers["eigenvalues"] or [], float))[::-1]
    if blank:
        out += [Check("three eigenvalues", 1, False, blank), Check("the Koopman eigenvalues", 3, False, blank)]
    elif ev.size != 3:
        out += [Check("three eigenvalues", 1, False, f"{ev.size} eigenvalues given; the invariant subspace has 3."),
                Check("the Koopman eigenvalues", 3, False, "give three eigenvalues, largest first.")]
    else:
        err = float(np.abs(ev - exact).max())
        out += [Check("three eigenvalues", 1, True, "three eigenvalues given."),
                Check("the Koopman eigenvalues", 3, err < 1e-3,
                      f"largest error {err:.1e} against the exact mu, mu^2 and lambda (needed: below 1e-3).")]
    blank = _missing(answers, "eigenfunction")
    if blank:
        return out + [Check("the eigenfunction of lambda", 2, False, blank)]
    w = np.asarray(answers["eigenfunction"], float)
    ok = w.shape == (3,) and abs(w[1]) > 1e-12 and float(np.abs(w / w[1] - [0.0, 1.0, -v["c"]]).max()) < 1e-4
    return out + [Check("the eigenfunction of lambda", 2, bool(ok),
                        "its coefficients on (x1, x2, x1^2), scaled so that x2's is 1, match to within 1e-4."
                        if ok else "which combination of (x1, x2, x1^2) does the map multiply by lambda? "
                                   "Scale it so that the coefficient of x2 is 1.")]


def _draw_dictionary(seed):
    return {"record_seed": 100 if seed is None else 1000 + int(seed) % (2**31 - 1000)}  # no two of a class alike


@functools.lru_cache(maxsize=4)
def dictionary_record(record_seed: int, scale: scales.Scale) -> tuple:
    """The record of a dictionary variant and its EKF level estimates, as its notebook makes them.

    Kept for the few checks of one process.

    Parameters
    ----------
    record_seed : int
        The variant's ``record_seed``.
    scale : Scale
        The scale the record is made at.

    Returns
    -------
    tuple
        ``(data, h_est)``: the :class:`quadtank.data.dataset.IdentificationData`
        and its EKF estimates [cm], shape ``(n, 4)``.
    """
    data = dataset.generate(dataset.ExcitationConfig.at(scale, seed=record_seed))
    return data, identification.estimate(data, "ekf")


def _score_dictionary(answers, v, scale):
    blank = _missing(answers, "families", "rbf", "sigma", "alpha")
    if blank:
        return [Check("a dictionary", checks.DICTIONARY_POINTS, False, blank)]
    data, h_est = dictionary_record(v["record_seed"], scale)
    try:
        dictionary = koopman.dictionary(h_est[: data.n_train], answers["families"], answers["rbf"], answers["sigma"])
        alpha = positive(answers["alpha"], "alpha")
        score = checks.holdout_score(data, h_est, dictionary, alpha)
        worst = min(s["vaf"] for s in score.values())
    except (ValueError, np.linalg.LinAlgError) as exc:
        return [Check("a dictionary", checks.DICTIONARY_POINTS, False, str(exc))]
    given = answers.get("vaf")
    if given is None or not np.isfinite(worst) or abs(given - worst) > VAF_TOLERANCE:
        said = (_missing(answers, "vaf") or f"The VAF you report ({given:.4f} %) is not your dictionary's on your "
                f"record ({worst:.4f} %)") if np.isfinite(worst) else "The free run of your dictionary diverged"
        return [Check("a dictionary whose hold-out VAF you reproduced", checks.DICTIONARY_POINTS, False,
                      f"{said}: the points go to a result you measured on your own record.")]
    return checks.check_dictionary(dictionary, data, h_est, alpha, score=score)  # fitted once


#: How far a reported hold-out VAF may be from the grader's, for the same dictionary on the same record [%].
VAF_TOLERANCE = 1e-6


def _draw_nmpc(seed):
    """The noise seed, and the level limit of the student's rig (none for the book's variant) [cm]."""
    if seed is None:
        return {"seed": 0, "level_max": None}
    return {"seed": seed % 1000, "level_max": round(float(np.random.default_rng([int(seed), 3]).uniform(17, 19)), 4)}


def _nmpc_config(given, level_max) -> tuple:
    """The NMPC settings of an answer, or the failed check that says why they are not settings of the rig."""
    try:
        config = nmpc.NMPCConfig(**{k: tuple(x) if isinstance(x, list) else x for k, x in given.items()})
    except (TypeError, ValueError) as exc:
        return None, [Check("NMPC settings", checks.NMPC_POINTS, False, f"not valid NMPC settings: {exc}")]
    refused = checks.settings_check(config, level_max)
    return (None, refused) if refused else (config, None)


def _score_nmpc(answers, v, scale):
    blank = _missing(answers, "my_config")
    if blank:
        return [Check("NMPC settings", checks.NMPC_POINTS, False, blank)]
    config, refused = _nmpc_config(answers["my_config"], v["level_max"])
    if refused:  # said before any model is built
        return refused
    data = dataset.generate(dataset.ExcitationConfig.at(scale))
    h_est = identification.estimate(data, "ekf")
    setup = book_models.control_setup(data, scale=scale, h_est=h_est)
    model = book_models.control_models(data, setup, h_est=h_est, names=("bilinear_koopman",),
                                       progress=False)["bilinear_koopman"]
    return checks.check_nmpc_weights(config, model, "sine", seed=v["seed"], loop=simulator.LoopConfig.at(scale))


def nmpc_checks(given: dict, model, v: dict, loop: simulator.LoopConfig) -> list:
    """The NMPC assignment's weighted checks of settings given as plain data, on a model and a variant.

    Parameters
    ----------
    given : dict
        The NMPC settings (fields of :class:`quadtank.nmpc.NMPCConfig`; lists become tuples).
    model : Model
        The NMPC's model.
    v : dict
        The variant: its noise ``seed`` and its rig's ``level_max`` [cm] (None: none).
    loop : LoopConfig
        Closed-loop settings.

    Returns
    -------
    list of Check
        Tracking (2 points), calm inputs (1), and no solver failure with
        every constraint met (1): :func:`quadtank.course.checks.check_nmpc_weights`.
    """
    config, refused = _nmpc_config(plain(given), v["level_max"])
    if refused:
        return refused
    return checks.check_nmpc_weights(config, model, "sine", seed=v["seed"], loop=loop)


def _draw_statistics(seed):
    """Two RMSE samples over ten seeds [cm]; B spreads 2.5 times as much as A, so Student's t is not Welch's."""
    s = 7 if seed is None else int(seed % 2**31)
    rng = np.random.default_rng(s)
    gap = (0.0, 0.006, 0.016)[s % 3]  # B's mean above A's [cm]: not told, the student is to find out
    return {"a": np.round(0.300 + 0.004 * rng.standard_normal(10), 5).tolist(),
            "b": np.round(0.300 + gap + 0.010 * rng.standard_normal(10), 5).tolist()}


#: Relative tolerance of a computed figure (a ratio, a p-value): far below what a near-miss changes on any variant.
WELCH_RTOL = 1e-6


def _close(given, want: float) -> bool:
    return given is not None and abs(float(given) - want) <= WELCH_RTOL * abs(want)


def _score_statistics(answers, v, scale):
    import scipy.stats

    a, b = np.asarray(v["a"]), np.asarray(v["b"])
    c = {**stats.compare(a, b), "welch_df": float(scipy.stats.ttest_ind(a, b, equal_var=False).df)}
    out = []
    for name, key, weight, said in (
            ("the ratio of the means", "ratio", 1, "mean of A over mean of B"),
            ("Welch's p-value", "welch_p", 2, "Welch's two-sided test, which does not assume equal variances"),
            ("Welch's degrees of freedom", "welch_df", 1, "Welch-Satterthwaite's, not Student's n_a + n_b - 2")):
        blank = _missing(answers, key)
        out.append(Check(name, weight, False, blank) if blank else
                   Check(name, weight, _close(answers[key], c[key]), f"yours {float(answers[key]):.7g}: {said}."))
    blank = _missing(answers, "lower")
    out.append(Check("the verdict", 1, False, blank) if blank else
               Check("the verdict", 1, answers["lower"] == ("yes" if c["a_lower"] else "no"),
                     "A is lower only when both Welch and Mann-Whitney reject equality at 1 % and A's mean is below."))
    return out


def _draw_offset_free(seed):
    """The weight R, and the flow splits of the student's rig (the book's: Table IV's R on Johansson's plant)."""
    if seed is None:
        return {"r": nmpc.NMPCConfig().r, "gamma1": plant.MINIMUM_PHASE.gamma1, "gamma2": plant.MINIMUM_PHASE.gamma2}
    rng = np.random.default_rng(seed)
    return {"r": float(np.round(10 ** rng.uniform(-3, -1), 5)),
            "gamma1": round(float(rng.uniform(0.6, 0.8)), 3), "gamma2": round(float(rng.uniform(0.6, 0.8)), 3)}


def _rig_offset(v: dict) -> float:
    """The larger tank offset the effort term leaves on the variant's rig, at P-'s voltages [cm]."""
    rig = dataclasses.replace(plant.MINIMUM_PHASE, gamma1=v["gamma1"], gamma2=v["gamma2"])
    u = np.asarray(plant.P_MINUS.v, dtype=float)
    K = plant.dc_gain(plant.linearize(plant.steady_state(u, rig), u, rig))[:2]
    Q = np.diag(np.asarray(nmpc.NMPCConfig().q, dtype=float)[:2])
    return float(np.max(np.abs(np.linalg.solve(K.T @ Q, v["r"] * u))))


def _score_offset_free(answers, v, scale):
    want, blank = _rig_offset(v), _missing(answers, "offset")
    out = [Check("the offset of the effort term", 4, False, blank) if blank else
           Check("the offset of the effort term", 4, bool(abs(float(answers["offset"]) - want) <= 1e-3 * want),
                 f"yours {float(answers['offset']):.4e} cm (within 0.1 % of your rig's steady state's).")]
    blank = _missing(answers, "estimator")
    return out + [Check("the estimator of the offset-free formulation", 1, False, blank) if blank else
                  Check("the estimator of the offset-free formulation", 1,
                        answers["estimator"] == setting.FORMULATION_ESTIMATORS["offset_free"],
                        "a name of quadtank.estimation's loop estimators: which one estimates a disturbance?")]


#: The assignments, one per main part of the book.
ASSIGNMENTS = {a.name: a for a in (
    Assignment("edmd", "Koopman eigenvalues by EDMD", "theory", "edmd.md",
               (Answer("eigenvalues", "floats", "the three eigenvalues, largest first", -1e3, 1e3, 10),
                Answer("eigenfunction", "floats",
                       "the coefficients of lambda's eigenfunction on (x1, x2, x1^2), x2's scaled to 1", size=10)),
               _draw_edmd, _score_edmd, 6, ("X", "Y")),
    Assignment("dictionary", "A Koopman dictionary of your own", "identification", "dictionary.md",
               (Answer("families", "strs", "the elementwise families", size=6),
                Answer("rbf", "int", "the RBF centres", 0, 200),
                Answer("sigma", "float", "their width [cm^2]", 1e-6, 1e6),
                Answer("alpha", "float", "the ridge penalty", 0.0, 1e3),
                Answer("vaf", "float", "your dictionary's worst-tank hold-out VAF on your record [%]", -1e6, 100.0)),
               _draw_dictionary, _score_dictionary, 5, ("record_seed",)),
    Assignment("nmpc_tuning", "Tune the NMPC", "NMPC", "nmpc_tuning.md",
               (Answer("my_config", "dict", "the NMPC settings (horizon, control_horizon, q, r, rd, level_max)",
                       size=40, read=_nmpc_schema),),
               _draw_nmpc, _score_nmpc, 4, ("seed", "level_max")),
    Assignment("significance", "Is the difference real?", "statistics", "significance.md",
               (Answer("ratio", "float", "mean of A over mean of B", 0.0, 100.0),
                Answer("welch_p", "float", "Welch's p-value", 0.0, 1.0),
                Answer("welch_df", "float", "the degrees of freedom of Welch's test", 0.0, 1e4),
                Answer("lower", "str", "'yes' or 'no': is A significantly lower?", size=8)),
               _draw_statistics, _score_statistics, 5, ("a", "b")),
    Assignment("offset_free", "The offset the effort term leaves", "robustness", "offset_free.md",
               (Answer("offset", "float", "the steady-state offset [cm]", 0.0, 1e3),
                Answer("estimator", "str", "the estimator the offset-free NMPC needs", size=64)),
               _draw_offset_free, _score_offset_free, 5, ("r", "gamma1", "gamma2")),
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
