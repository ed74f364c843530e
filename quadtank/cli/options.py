"""Options and argument checks shared by the commands: the plant, the loop, the NMPC, the environment."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import replace

from quadtank.data import dataset

__all__ = []


def check_environment() -> None:
    """Every environment variable the package reads, checked before any work (each error names its variable)."""
    from quadtank.core import cache, scales
    from quadtank.core.threads import compute_threads

    scales.fast_mode()
    scales.progress_disabled()
    scales.pinn_seed()
    compute_threads()
    folder = os.environ.get(cache.CACHE_ENV)
    if folder and os.path.exists(folder) and not os.path.isdir(folder):
        raise ValueError(f"{cache.CACHE_ENV}: {folder} is a file, not a folder")


def finite(x):
    """JSON has no inf/NaN: a diverged score is written as null."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def setup_of(args):
    from quadtank.core import scales
    from quadtank.data import setting
    from quadtank.models import pinn
    from quadtank.sysid import experiment

    s = setting.named(getattr(args, "plant", "minimum"))
    params, point = s.params, s.point
    config = dataset.ExcitationConfig.at(scales.FAST if args.fast else scales.PAPER, seed=args.seed, h0=s.record.h0)
    koopman = experiment.TABLE_II if getattr(args, "koopman", "default") == "table2" else experiment.DEFAULT_KOOPMAN
    net = pinn.PINNConfig() if getattr(args, "pinn", "default") == "table2" else pinn.COLLOCATION
    stability = getattr(args, "stability", None)
    setup = experiment.Setup.defaults(getattr(args, "protocol", "holdout"), params=params, linearization_voltage=point.v,
                                          filter=args.filter or experiment.DEFAULT_FILTER, koopman=koopman, pinn=net,
                                          stability=stability or "enforce")
    if args.fast:  # the short record keeps whatever bilinear model it fits, unless --stability says otherwise
        setup = setup.fast() if stability is None else replace(setup.fast(), stability=stability)
    return dataset.generate(config, params), setup


def duration_of(args, simulator) -> float:
    """``--duration``, or the default (60 s in fast mode): 0 is a value, not "unset"."""
    if args.duration is not None:
        return args.duration
    return 60.0 if args.fast else simulator.LoopConfig.duration


def models_for(names, args):
    """Only the models the requested controllers need, said up front (on stderr)."""
    from quadtank import controllers
    from quadtank.core import scales
    from quadtank.studies import book_models

    needed = [n for n in names if controllers.REGISTRY[n].needs_model]
    if not needed:
        return None
    work = []
    if {"bilinear_koopman", "linear_koopman"} & set(needed):
        work.append("a Koopman study (40 trials, about a minute, read back once stored)")
    if "pinn" in needed:
        work.append("a PINN training (minutes the first time, then cached)")
    if work:
        print(f"building {', '.join(needed)}: " + " and ".join(work), file=sys.stderr)
    nominal = nominal_params(args)
    scale = scales.FAST if args.fast else scales.PAPER
    return book_models.control_models(book_models.control_data(nominal, scale), scale=scale, names=needed,
                                   progress=None, params=nominal)


def nominal_params(args):
    """The nominal plant of the ``--plant`` setting: what the models and the estimator are built on."""
    return setting_of(args).params


def setting_of(args):
    """The ``--plant`` setting (:mod:`quadtank.data.setting`)."""
    from quadtank.data import setting

    return setting.named(getattr(args, "plant", "minimum"))


def estimator_name(args) -> str:
    """``--estimator``, or the one the setting pairs with the formulation (``--offset-free`` or the paper's)."""
    return getattr(args, "estimator", None) or setting_of(args).estimator("offset_free" if args.offset_free else "paper")


def loop_config(args, estimator: str):
    """Closed-loop settings: the duration, the estimator, and the setting's start (levels and voltages)."""
    from quadtank.loop import simulator

    s = setting_of(args)
    return simulator.LoopConfig(estimator=estimator, duration=duration_of(args, simulator), h0=s.loop_h0, u0=s.point.v)


def nmpc_config(args, **extra):
    """NMPC settings from the options."""
    from quadtank import nmpc

    return nmpc.NMPCConfig(rti=args.rti, jit=args.jit, offset_free=args.offset_free, steady_weight=args.steady_weight,
                           **extra)


def plant_params(args):
    """The simulated plant: the nominal one with the ``--plant-params`` overrides (checked field by field)."""
    import dataclasses

    from quadtank import plant

    nominal = nominal_params(args)
    text = getattr(args, "plant_params", None)
    if text is None:
        return nominal
    def unique(pairs):
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"--plant-params: field {twice[0]!r} is given twice")
        return dict(pairs)

    try:
        overrides = json.loads(text, object_pairs_hook=unique)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--plant-params must be a JSON object such as '{{\"a1\": 0.0781}}' ({exc.msg})") from None
    if not isinstance(overrides, dict):
        raise ValueError(f"--plant-params must be a JSON object of QuadTankParams fields, got {text!r}")
    fields = {f.name for f in dataclasses.fields(plant.QuadTankParams)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"--plant-params: unknown field {unknown[0]!r}; choose from {', '.join(sorted(fields))}")
    try:
        params = dataclasses.replace(nominal, **overrides)
        plant.check_integrable(params, plant.MAX_SUBSTEP)
    except ValueError as exc:
        raise ValueError(f"--plant-params: {exc}") from None
    try:
        setting_of(args).with_params(params)
    except ValueError as exc:
        raise ValueError(f"--plant-params: {str(exc).removeprefix('params: ')}; choose it with --plant instead") from None
    return params


def steady_weight(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def add_plant_options(p):
    p.add_argument("--plant", choices=("minimum", "nonminimum"), default="minimum",
                   help="the setting identified and controlled: Table I's minimum-phase plant from P- (default) or "
                        "Johansson's non-minimum-phase one from P+ (its record, models, EKF, crossed DPID and start)")
    p.add_argument("--steady-weight", type=steady_weight, default=0.0, metavar="W",
                   help="NMPC weight of the tracking error at the held last move's steady state (default 0: off); "
                        "the non-minimum-phase plant needs it, e.g. --offset-free --steady-weight 1e6")
    p.add_argument("--plant-params", default=None, metavar="JSON",
                   help="overrides of QuadTankParams fields for the simulated plant only, e.g. "
                        "'{\"a1\": 0.0781, \"k1\": 2.83}' (the models and the estimator keep the nominal plant)")
    p.add_argument("--offset-free", action="store_true",
                   help="offset-free NMPC: a disturbance observer on each model and the EKF with integrating "
                        "disturbances (estimator ekf_disturbance unless --estimator says otherwise)")


def add_solver_options(p):
    p.add_argument("--rti", choices=("fused", "sqpmethod"), default="fused",
                   help="real-time iteration: one fused CasADi call per sample (default) or CasADi's sqpmethod "
                        "(the reference)")
    p.add_argument("--jit", action=argparse.BooleanOptionalAction, default=None,
                   help="compile the fused step, estimator and plant with the system C compiler (cached; the "
                        "first build of a model takes seconds); by default they are compiled when a "
                        "C compiler is found, and --no-jit runs them on CasADi's virtual machine")


def shared_options() -> dict:
    """The options several commands share, each group as an argparse parent parser.

    Returns
    -------
    dict of argparse.ArgumentParser
        ``"json"`` (``--json``), ``"fast"`` (``--fast``), ``"seed"`` (the
        record's ``--seed``, default :attr:`quadtank.data.dataset.ExcitationConfig.seed`)
        and ``"record"`` (``--filter`` and ``--plant`` of the identified record).
    """
    groups = {name: argparse.ArgumentParser(add_help=False) for name in ("json", "fast", "seed", "record")}
    groups["json"].add_argument("--json", action="store_true",
                                help="print one JSON object on stdout (progress and notes go to stderr)")
    groups["fast"].add_argument("--fast", action="store_true",
                                help="a short record, schedule and run (for tests only)")
    groups["seed"].add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed,
                                help=f"seed of the identification record (default {dataset.ExcitationConfig.seed})")
    groups["record"].add_argument("--filter", choices=("random_walk", "rts", "ekf", "none"), default=None,
                                  help="level estimates the models are fitted on (default: rts, the random-walk RTS "
                                       "smoother; random_walk is the paper's filter)")
    groups["record"].add_argument("--plant", choices=("minimum", "nonminimum"), default="minimum",
                                  help="the setting whose record is generated and identified: Table I's "
                                       "minimum-phase plant from P- (default) or Johansson's non-minimum-phase one "
                                       "from P+")
    return groups


def password_of(args, user_flag: str = "--user") -> tuple:
    """``--user`` and the password in ``--password-file`` (its first line), both or neither."""
    from quadtank.core.files import open_regular

    user, path = getattr(args, "user", None), getattr(args, "password_file", None)
    if (user is None) != (path is None):
        raise ValueError(f"{user_flag} and --password-file go together")
    if user is None:
        return None, None
    if not user.strip():
        raise ValueError(f"{user_flag} must not be empty")
    try:
        with open_regular(path, "--password-file", limit=4096) as fh:
            lines = fh.read().decode("utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"--password-file: cannot read {path} ({getattr(exc, 'strerror', None) or exc})") from None
    password = lines[0] if lines else ""
    if not password:
        raise ValueError(f"--password-file: {path} holds no password on its first line")
    return user, password


def add_login_options(p) -> None:
    p.add_argument("--user", default=None, metavar="NAME", help="the user who may write the pumps")
    p.add_argument("--password-file", default=None, metavar="F",
                   help="a file whose first line is that user's password (never on the command line)")
