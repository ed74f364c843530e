"""Checks for the assignment notebooks: each grades a student's answer with clear messages.

A check returns a :class:`Grade`; it never raises on a wrong answer (an
answer that is not even the right kind of object gets a failing grade that
says so). Tests run every check against a reference solution, which must
pass, and against wrong answers, which must fail.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadtank import koopman, models, nmpc
from quadtank.controllers.registry import NMPCController
from quadtank.core.validate import as_finite_array, non_negative_int, positive
from quadtank.data import dataset, references
from quadtank.loop import results, simulator
from quadtank.models import evaluation
from quadtank.sysid import experiment

__all__ = ["Grade", "check_dictionary", "check_nmpc_weights", "dictionary_baseline", "weights_baseline"]


@dataclass
class Grade:
    """The outcome of a check."""

    passed: bool
    messages: list = field(default_factory=list)
    figures: dict = field(default_factory=dict)  # the numbers the verdict rests on

    def __str__(self) -> str:
        head = "PASSED" if self.passed else "NOT YET PASSED"
        return "\n".join([head] + [f"- {m}" for m in self.messages])

    def _repr_markdown_(self) -> str:
        head = "**Passed.**" if self.passed else "**Not yet passed.**"
        return "\n".join([head, ""] + [f"- {m}" for m in self.messages])


def _record(data, h_est) -> np.ndarray:
    """The instructor's record and level estimates, checked before any fit."""
    if not isinstance(data, dataset.IdentificationData):
        raise ValueError(f"data must be a quadtank.data.dataset.IdentificationData, got {type(data).__name__}")
    h_est = as_finite_array(h_est, "h_est", last=4)
    if h_est.shape != data.h.shape:
        raise ValueError(f"h_est must have the record's shape {data.h.shape}, got {h_est.shape}")
    return h_est


def _baseline(baseline, keys: tuple) -> dict | None:
    """A stored baseline: ``None`` (compute it), or a dict whose ``keys`` hold numbers.

    A dictionary baseline's VAF may be NaN (its free run diverged, as the
    default's does on a short record); RMSE and input variation must be finite.
    """
    if baseline is None:
        return None
    if not isinstance(baseline, dict):
        raise ValueError(f"baseline must be a dict, got {type(baseline).__name__}")
    for key in keys:
        entries = [baseline] if key in ("rmse", "variation") else list(baseline.values())
        for entry in entries:
            value = entry.get(key) if isinstance(entry, dict) else None
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"baseline: every entry needs a number {key!r}, got {value!r}")
            if key != "vaf" and not np.isfinite(value):
                raise ValueError(f"baseline: {key!r} must be finite, got {value!r}")
    return baseline


def _holdout(data: dataset.IdentificationData, h_est, dictionary, alpha: float, stride: int = 4):
    """Fit a bilinear model on 0-2500 s and score its free run on 2500-5000 s (true levels)."""
    stop = data.n_train
    model = koopman.fit_bilinear(h_est[:stop], data.v[: stop - 1], dictionary, alpha, data.dt, stride)
    _, score = evaluation.holdout(model, evaluation.on_grid(data, h_est, stride), data.split)
    return model, score


def dictionary_baseline(data: dataset.IdentificationData, h_est) -> dict:
    """Hold-out free-run score of the paper's dictionary with Table II's settings (the bar to beat).

    Parameters
    ----------
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].

    Returns
    -------
    dict
        Per-tank scores of :func:`quadtank.models.evaluation.score`.
    """
    h_est = _record(data, h_est)
    cfg = experiment.KoopmanConfig()
    _, score = _holdout(data, h_est, cfg.dictionary(h_est[: data.n_train]), cfg.alpha)
    return score


def check_dictionary(dictionary, data: dataset.IdentificationData, h_est, alpha: float = koopman.PAPER_ALPHA,
                     baseline: dict | None = None, target_vaf: float = 99.0) -> Grade:
    """Assignment 1: a Koopman dictionary whose hold-out free run beats the default's.

    Passes when the bilinear model fitted with ``dictionary`` on 0-2500 s
    runs free over 2500-5000 s with a worst-tank VAF of at least
    ``target_vaf`` and above the baseline's worst-tank VAF, without
    diverging.

    Parameters
    ----------
    dictionary : Dictionary
        The student's dictionary.
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    alpha : float
        Ridge penalty.
    baseline : dict, optional
        :func:`dictionary_baseline` (computed when not given).
    target_vaf : float
        Worst-tank VAF to reach [%].

    Returns
    -------
    Grade
        The verdict and its figures.
    """
    msgs = []
    h_est = _record(data, h_est)
    alpha = positive(alpha, "alpha")
    if not 0.0 < float(target_vaf) <= 100.0:
        raise ValueError(f"target_vaf must be in (0, 100] %, got {target_vaf!r}")
    baseline = _baseline(baseline, ("vaf",))
    if not isinstance(dictionary, koopman.Dictionary):
        return Grade(False, [f"`dictionary` must be a quadtank.koopman.Dictionary, got {type(dictionary).__name__}."])
    if dictionary.n_x != 4:
        return Grade(False, [f"The dictionary must lift the four levels (n_x = 4), it has n_x = {dictionary.n_x}."])
    try:  # the student's own code runs first, on the record: whatever it raises is graded, never passed on
        dictionary.numpy(h_est)
    except Exception as exc:  # noqa: BLE001 - any error of an untrusted observable is the answer's, and graded
        return Grade(False, [f"Your dictionary raised {type(exc).__name__} on the record's levels: {exc}"])
    try:
        model, score = _holdout(data, h_est, dictionary, alpha)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return Grade(False, [f"The model could not be fitted: {exc}"])
    base = dictionary_baseline(data, h_est) if baseline is None else baseline
    worst = min(s["vaf"] for s in score.values())
    base_worst = min(s["vaf"] for s in base.values())
    figures = {"worst_vaf": worst, "baseline_worst_vaf": base_worst, "n_observables": dictionary.size,
               "vaf": {t: s["vaf"] for t, s in score.items()}, "rmse": {t: s["rmse"] for t, s in score.items()}}
    if not np.isfinite(worst):
        return Grade(False, ["The free run diverged: check the spectral radius of A + u1 B1 + u2 B2 "
                             "(koopman.worst_spectral_radius); fewer observables (h and sqrt|h| alone are stable here) "
                             "help more than a larger ridge penalty."], figures)
    cells = ", ".join(f"{t} {s['vaf']:.2f} %" for t, s in score.items())
    msgs.append(f"Your dictionary ({dictionary.size} observables): hold-out free-run VAF {cells}.")
    msgs.append(f"Worst tank: {worst:.2f} % against the default's {base_worst:.2f} % and the target {target_vaf:.0f} %.")
    ok = worst >= target_vaf and worst > base_worst
    if worst <= base_worst:
        msgs.append("It does not beat the default yet: look at the tank with the lowest VAF and at what its "
                    "observables can express.")
    elif worst < target_vaf:
        msgs.append(f"It beats the default but not the {target_vaf:.0f} % target on every tank.")
    else:
        msgs.append("It beats the default on the worst tank and reaches the target.")
    return Grade(ok, msgs, figures)


def _experiment(model, scenario: str, seed: int, loop) -> None:
    """The instructor's model, scenario, seed and loop, checked before any run."""
    if not isinstance(model, models.Model):
        raise ValueError(f"model must be a quadtank.models.Model, got {type(model).__name__}")
    references.scenario(scenario)
    non_negative_int(seed, "seed")
    if not isinstance(loop, simulator.LoopConfig):
        raise ValueError(f"loop must be a quadtank.loop.simulator.LoopConfig, got {type(loop).__name__}")


def weights_baseline(model: models.Model, scenario: str = "sine", seed: int = 0,
                     loop: simulator.LoopConfig = simulator.LoopConfig()) -> dict:
    """RMSE and input variation of Table IV's NMPC on a scenario (the bar to beat).

    Parameters
    ----------
    model : Model
        The NMPC's model.
    scenario : str
        Scenario name.
    seed : int
        Noise seed.
    loop : LoopConfig
        Closed-loop settings.

    Returns
    -------
    dict
        ``{"rmse", "variation"}``.
    """
    _experiment(model, scenario, seed, loop)
    ctrl = NMPCController(nmpc.NMPC(model, nmpc.NMPCConfig()))
    res = simulator.run(ctrl, references.scenario(scenario), loop, seed=seed, progress=False)
    return {"rmse": results.performance(res)["rmse"], "variation": results.input_variation(res)}


def check_nmpc_weights(config, model: models.Model, scenario: str = "sine", seed: int = 0,
                       loop: simulator.LoopConfig = simulator.LoopConfig(), baseline: dict | None = None,
                       improvement: float = 0.97, max_variation: float = 1.1) -> Grade:
    """Assignment 2: NMPC settings that track better than Table IV's without a nervous input.

    Passes when the NMPC with ``config`` reaches an RMSE at most
    ``improvement`` times Table IV's on the same seed, with a total input
    variation :math:`\\sum_k |\\Delta u_k|` at most ``max_variation`` times
    Table IV's, no solver failure and every constraint met.

    Parameters
    ----------
    config : NMPCConfig
        The student's settings.
    model : Model
        The NMPC's model.
    scenario : str
        Scenario name.
    seed : int
        Noise seed.
    loop : LoopConfig
        Closed-loop settings.
    baseline : dict, optional
        :func:`weights_baseline` (computed when not given).
    improvement : float
        Largest allowed ratio of the RMSE to Table IV's.
    max_variation : float
        Largest allowed ratio of the input variation to Table IV's.

    Returns
    -------
    Grade
        The verdict and its figures.
    """
    _experiment(model, scenario, seed, loop)
    improvement, max_variation = positive(improvement, "improvement"), positive(max_variation, "max_variation")
    baseline = _baseline(baseline, ("rmse", "variation"))
    if not isinstance(config, nmpc.NMPCConfig):
        return Grade(False, [f"`config` must be a quadtank.nmpc.NMPCConfig, got {type(config).__name__}."])
    if (config.u_low, config.u_high, config.du_max) != (0.0, 6.0, 0.5):
        return Grade(False, ["Keep the plant's limits: u_low = 0, u_high = 6 and du_max = 0.5 V are not yours "
                             "to change."])
    base = weights_baseline(model, scenario, seed, loop) if baseline is None else baseline
    ctrl = NMPCController(nmpc.NMPC(model, config))
    res = simulator.run(ctrl, references.scenario(scenario), loop, seed=seed, progress=False)
    perf = results.performance(res)
    variation = results.input_variation(res)
    viol = results.constraint_violation(res)
    figures = {"rmse": perf["rmse"], "baseline_rmse": base["rmse"], "variation": variation,
               "baseline_variation": base["variation"], "solver_failures": perf["solver_failures"],
               "rtf": perf["rtf"]}
    msgs = [f"RMSE {perf['rmse']:.4f} cm against Table IV's {base['rmse']:.4f} cm "
            f"(needed: at most {improvement * base['rmse']:.4f} cm).",
            f"Input variation {variation:.1f} V against Table IV's {base['variation']:.1f} V "
            f"(allowed: at most {max_variation * base['variation']:.1f} V)."]
    ok = True
    if perf["rmse"] > improvement * base["rmse"]:
        ok = False
        msgs.append("Tracking is not better enough yet. Which setting decides how hard the controller reacts?")
    if variation > max_variation * base["variation"]:
        ok = False
        msgs.append("The inputs move too much: a real pump would not thank you.")
    if perf["solver_failures"]:
        ok = False
        msgs.append(f"The solver failed {perf['solver_failures']} times: the problem may be badly scaled.")
    if viol["bounds"] > 0 or viol["slew"] > 1e-9:
        ok = False
        msgs.append(f"A constraint was violated: {viol}.")
    if ok:
        msgs.append("Passed: better tracking with an input that stays calm.")
    return Grade(ok, msgs, figures)
