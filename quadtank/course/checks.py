"""The course's one result type, :class:`Check`, and the checks of the dictionary and NMPC assignments.

Every check of an answer is a weighted :class:`Check`: what is checked, the
points it is worth, whether the answer passes, and what the student reads.
A check function never raises on a wrong answer (an answer that is not even
the right kind of object fails a check that says so); it refuses only the
instructor's own bad settings. Tests run every check against a reference
solution, which must pass, and against wrong answers, which must fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadtank import koopman, models, nmpc
from quadtank.controllers.registry import NMPCController
from quadtank.core.validate import as_finite_array, non_negative_int, positive
from quadtank.data import dataset, references
from quadtank.loop import results, simulator
from quadtank.models import evaluation
from quadtank.sysid import experiment

__all__ = ["Check", "DICTIONARY_TARGET", "check_dictionary", "check_nmpc_weights", "dictionary_baseline", "holdout_score",
           "settings_check", "weights_baseline", "DICTIONARY_POINTS", "NMPC_POINTS"]

#: Worst-tank hold-out VAF the dictionary assignment asks for [%]. Every student's record must
#: allow it: over 30 students' records, h and sqrt|h| alone reach 98.4 % at the worst.
DICTIONARY_TARGET = 98.0

#: Points of the dictionary assignment's checks, and of the NMPC assignment's.
DICTIONARY_POINTS, NMPC_POINTS = 5.0, 4.0


@dataclass(frozen=True)
class Check:
    """One weighted check of an answer."""

    name: str  # what is checked
    weight: float  # points it is worth
    passed: bool  # whether the answer passes it
    message: str  # what the student reads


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


def holdout_score(data: dataset.IdentificationData, h_est, dictionary, alpha: float) -> dict:
    """Hold-out free-run score of a bilinear model with ``dictionary``: fitted on 0-2500 s, run over 2500-5000 s.

    Parameters
    ----------
    data : IdentificationData
        The record.
    h_est : array_like, shape (n, 4)
        Level estimates [cm].
    dictionary : Dictionary
        The observables.
    alpha : float
        Ridge penalty.

    Returns
    -------
    dict
        Per-tank scores of :func:`quadtank.models.evaluation.score`, against the true levels.
    """
    h_est = _record(data, h_est)
    if not isinstance(dictionary, koopman.Dictionary):
        raise ValueError(f"dictionary must be a quadtank.koopman.Dictionary, got {type(dictionary).__name__}")
    return _holdout(data, h_est, dictionary, positive(alpha, "alpha"))[1]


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
                     baseline: dict | None = None, target_vaf: float | None = None, score: dict | None = None) -> list:
    """Assignment 1: a Koopman dictionary whose hold-out free run beats the default's.

    The bilinear model fitted with ``dictionary`` on 0-2500 s runs free over
    2500-5000 s. It must not diverge (1 point), reach a worst-tank VAF of at
    least ``target_vaf`` (2 points) and beat the baseline's worst-tank VAF
    (2 points).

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
    target_vaf : float, optional
        Worst-tank VAF to reach [%]; :data:`DICTIONARY_TARGET` by default.
    score : dict, optional
        :func:`holdout_score` of this very dictionary and ``alpha``, when the
        caller has it already (computed when not given).

    Returns
    -------
    list of Check
        The weighted checks, :data:`DICTIONARY_POINTS` in all.
    """
    h_est = _record(data, h_est)
    alpha = positive(alpha, "alpha")
    target_vaf = DICTIONARY_TARGET if target_vaf is None else target_vaf
    if not 0.0 < float(target_vaf) <= 100.0:
        raise ValueError(f"target_vaf must be in (0, 100] %, got {target_vaf!r}")
    baseline = _baseline(baseline, ("vaf",))
    refused = _dictionary_refused(dictionary, h_est)
    if refused is None and score is None:
        try:
            score = _holdout(data, h_est, dictionary, alpha)[1]
        except (ValueError, np.linalg.LinAlgError) as exc:
            refused = f"The model could not be fitted: {exc}"
    if refused is not None:
        return [Check("a dictionary", DICTIONARY_POINTS, False, refused)]
    base = dictionary_baseline(data, h_est) if baseline is None else baseline
    worst = min(s["vaf"] for s in score.values())
    base_worst = min(s["vaf"] for s in base.values())
    if not np.isfinite(worst):
        said = ("The free run diverged: check the spectral radius of A + u1 B1 + u2 B2 "
                "(koopman.worst_spectral_radius); fewer observables (h and sqrt|h| alone are stable here) "
                "help more than a larger ridge penalty.")
        return [Check("a model that runs free without diverging", 1, False, said),
                Check(f"a worst-tank VAF of at least {target_vaf:g} %", 2, False, "no VAF: the free run diverged."),
                Check("better than the default on the worst tank", 2, False, "no VAF: the free run diverged.")]
    cells = ", ".join(f"{t} {s['vaf']:.2f} %" for t, s in score.items())
    reach = f"worst tank {worst:.2f} % (needed: {target_vaf:g} %)."
    beat = f"{worst:.2f} % against the default's {base_worst:.2f} %."
    if worst <= base_worst:
        beat += (" It does not beat the default yet: look at the tank with the lowest VAF and at what its "
                 "observables can express.")
    return [Check("a model that runs free without diverging", 1, True,
                  f"Your dictionary ({dictionary.size} observables): hold-out free-run VAF {cells}."),
            Check(f"a worst-tank VAF of at least {target_vaf:g} %", 2, bool(worst >= target_vaf), reach),
            Check("better than the default on the worst tank", 2, bool(worst > base_worst), beat)]


def _dictionary_refused(dictionary, h_est) -> str | None:
    """Why ``dictionary`` cannot even be fitted, or None: not a dictionary, not of four levels, or it raises."""
    if not isinstance(dictionary, koopman.Dictionary):
        return f"`dictionary` must be a quadtank.koopman.Dictionary, got {type(dictionary).__name__}."
    if dictionary.n_x != 4:
        return f"The dictionary must lift the four levels (n_x = 4), it has n_x = {dictionary.n_x}."
    try:  # the student's own code runs first, on the record: whatever it raises is graded, never passed on
        dictionary.numpy(h_est)
    except Exception as exc:  # noqa: BLE001 - any error of an untrusted observable is the answer's, and graded
        return f"Your dictionary raised {type(exc).__name__} on the record's levels: {exc}"
    return None


def _experiment(model, scenario: str, seed: int, loop) -> None:
    """The instructor's model, scenario, seed and loop, checked before any run."""
    if not isinstance(model, models.Model):
        raise ValueError(f"model must be a quadtank.models.Model, got {type(model).__name__}")
    references.scenario(scenario)
    non_negative_int(seed, "seed")
    if not isinstance(loop, simulator.LoopConfig):
        raise ValueError(f"loop must be a quadtank.loop.simulator.LoopConfig, got {type(loop).__name__}")


def weights_baseline(model: models.Model, scenario: str = "sine", seed: int = 0,
                     loop: simulator.LoopConfig = simulator.LoopConfig(), level_max: float | None = None) -> dict:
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
    level_max : float, optional
        The rig's soft level limit [cm] (None: none, the paper's).

    Returns
    -------
    dict
        ``{"rmse", "variation"}``.
    """
    _experiment(model, scenario, seed, loop)
    ctrl = NMPCController(nmpc.NMPC(model, nmpc.NMPCConfig(level_max=level_max)))
    res = simulator.run(ctrl, references.scenario(scenario), loop, seed=seed, progress=False)
    return {"rmse": results.performance(res)["rmse"], "variation": results.input_variation(res)}


def settings_check(config, level_max: float | None = None) -> list:
    """The failed check of NMPC settings that are not the student's to give, or none.

    Parameters
    ----------
    config : object
        The student's settings.
    level_max : float, optional
        The rig's level limit [cm], which the settings must carry as
        ``level_max`` (None: the paper's, no limit).

    Returns
    -------
    list of Check
        Empty when ``config`` is an :class:`~quadtank.nmpc.NMPCConfig` that
        keeps the plant's limits (0-6 V, 0.5 V per sample) and the rig's
        level limit; else one failed check worth every point of the assignment.
    """
    if not isinstance(config, nmpc.NMPCConfig):
        return [Check("NMPC settings", NMPC_POINTS, False,
                      f"`config` must be a quadtank.nmpc.NMPCConfig, got {type(config).__name__}.")]
    if (config.u_low, config.u_high, config.du_max) != (0.0, 6.0, 0.5):
        return [Check("NMPC settings", NMPC_POINTS, False, "Keep the plant's limits: u_low = 0, u_high = 6 and "
                                                           "du_max = 0.5 V are not yours to change.")]
    if (config.level_max is None) != (level_max is None) or (
            level_max is not None and abs(config.level_max - level_max) > 1e-9):
        said = "no level limit (level_max = None)" if level_max is None else f"level_max = {level_max:g} cm"
        return [Check("NMPC settings", NMPC_POINTS, False, f"Keep your rig's level limit: {said}, "
                                                           "as your variant says.")]
    return []


def check_nmpc_weights(config, model: models.Model, scenario: str = "sine", seed: int = 0,
                       loop: simulator.LoopConfig = simulator.LoopConfig(), baseline: dict | None = None,
                       improvement: float = 0.97, max_variation: float = 1.1) -> list:
    """Assignment 2: NMPC settings that track better than Table IV's without a nervous input.

    The NMPC with ``config`` must reach an RMSE at most ``improvement``
    times Table IV's on the same seed (2 points), with a total input
    variation :math:`\\sum_k |\\Delta u_k|` at most ``max_variation``
    times Table IV's (1 point), and with no solver failure and every
    constraint met (1 point).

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
    list of Check
        The weighted checks, :data:`NMPC_POINTS` in all.
    """
    _experiment(model, scenario, seed, loop)
    improvement, max_variation = positive(improvement, "improvement"), positive(max_variation, "max_variation")
    baseline = _baseline(baseline, ("rmse", "variation"))
    refused = settings_check(config, getattr(config, "level_max", None))  # the rig's limit is the caller's to check
    if refused:
        return refused
    base = weights_baseline(model, scenario, seed, loop, config.level_max) if baseline is None else baseline
    ctrl = NMPCController(nmpc.NMPC(model, config))
    res = simulator.run(ctrl, references.scenario(scenario), loop, seed=seed, progress=False)
    perf = results.performance(res)
    variation = results.input_variation(res)
    viol = results.constraint_violation(res)
    tight = f"RMSE {perf['rmse']:.4f} cm against Table IV's {base['rmse']:.4f} cm " \
            f"(needed: at most {improvement * base['rmse']:.4f} cm)."
    calm = f"Input variation {variation:.1f} V against Table IV's {base['variation']:.1f} V " \
           f"(allowed: at most {max_variation * base['variation']:.1f} V)."
    tracks, quiet = perf["rmse"] <= improvement * base["rmse"], variation <= max_variation * base["variation"]
    if not tracks:
        tight += " Tracking is not better enough yet. Which setting decides how hard the controller reacts?"
    if not quiet:
        calm += " The inputs move too much: a real pump would not thank you."
    failures, met = perf["solver_failures"], viol["bounds"] <= 0 and viol["slew"] <= 1e-9
    sound = f"{failures} solver failures." + ("" if met else f" A constraint was violated: {viol}.")
    if failures:
        sound += " The solver failed: the problem may be badly scaled."
    return [Check("tighter tracking than Table IV", 2, bool(tracks), tight),
            Check("inputs no busier than Table IV's", 1, bool(quiet), calm),
            Check("no solver failure and every constraint met", 1, bool(failures == 0 and met), sound)]
