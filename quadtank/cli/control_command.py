"""``quadtank control``: run one closed-loop scenario with one controller (Sections V-F, V-G)."""

from __future__ import annotations

import argparse
import json

from quadtank.cli.options import (
    add_plant_options,
    add_solver_options,
    estimator_name,
    finite,
    loop_config,
    models_for,
    nmpc_config,
    plant_params,
)
from quadtank.controllers.registry import CONTROLLER_NAMES
from quadtank.core.casadi_tools import can_compile, compiler
from quadtank.core.files import writable_path

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``control`` to the command line.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The command line's subcommands.
    shared : dict of argparse.ArgumentParser
        The shared options, as parents (:func:`quadtank.cli.options.shared_options`).

    Returns
    -------
    argparse.ArgumentParser
        The command's parser.
    """
    p = sub.add_parser("control", parents=[shared["fast"], shared["json"]],
                       help="run a closed-loop scenario (Table V's metrics)")
    p.add_argument("--controller", required=True, choices=CONTROLLER_NAMES, metavar="NAME",
                   help=f"the controller: {', '.join(CONTROLLER_NAMES)}")
    p.add_argument("--scenario", required=True, choices=("steps", "sine", "plateaus", "long_steps"),
                   help="steps: the step cascade; sine: the MIMO sinusoid (Section V-G); plateaus: ten set-point "
                        "pairs held 150 s each (the robustness chapter); long_steps: the cascade's set-points held "
                        "600 s each (the non-minimum-phase chapter)")
    p.add_argument("--seed", type=int, default=0, help="seed of the loop's noise (default 0)")
    p.add_argument("--estimator", choices=("ekf", "ekf_disturbance", "random_walk", "none"), default=None,
                   help="what the controller sees (default: the plant EKF; with --offset-free, the EKF with "
                        "integrating disturbances)")
    p.add_argument("--mode", choices=("rti", "converged"), default="rti", help="NMPC iterations per sample")
    add_solver_options(p)
    add_plant_options(p)
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default 1500; 60 with --fast)")
    p.add_argument("--save", default=None, help="write the logged run to this .npz file")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank control`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    from quadtank import controllers
    from quadtank.controllers import pid
    from quadtank.data import references, signals
    from quadtank.loop import results, simulator

    signals.make_rng(args.seed)  # every argument is checked before any model is built
    if args.save is not None:
        writable_path(args.save, "--save")
    params = plant_params(args)
    if args.controller == "dpid":  # NMPC options the DPID has no use for are refused, never dropped
        for flag, value, default in (("--mode", args.mode, "rti"), ("--rti", args.rti, "fused"),
                                     ("--steady-weight", args.steady_weight, 0.0),
                                     ("--offset-free", args.offset_free, False)):
            if value != default:
                raise ValueError(f"{flag}: an NMPC option; the DPID does not take it")
    estimator = estimator_name(args)
    loop = loop_config(args, estimator)
    config = nmpc_config(args, mode=args.mode)
    if args.jit:
        compiler()  # named before any model is built
    fitted = models_for([args.controller], args)
    ctrl = controllers.make_controller(args.controller, fitted, config, loop.dt, gains=pid.book_gains(params))
    result = simulator.run(ctrl, references.scenario(args.scenario), loop, seed=args.seed, scenario=args.scenario,
                           progress=None, truth=simulator.SimulatedPlant(params))
    perf = results.performance(result)
    keys = ("rmse", "nrmse", "ise", "rtf", "solve_time_median_ms", "solve_time_p99_ms", "solver_failures", "steps")
    out = {k: perf[k] for k in keys}
    out.update({"controller": args.controller, "scenario": args.scenario, "seed": args.seed,
                "estimator": estimator, "mode": args.mode if args.controller != "dpid" else None,
                "plant": args.plant, "offset_free": args.offset_free,
                "steady_weight": args.steady_weight if args.controller != "dpid" else None,
                "plant_params": json.loads(args.plant_params) if args.plant_params else {},
                "rti": (args.rti if args.mode == "rti" else None) if args.controller != "dpid" else None,
                "jit": config.compiles if args.controller != "dpid" else can_compile(say=False),
                "constraint_violation": results.constraint_violation(result)})
    if args.json:
        print(json.dumps(finite(out)))
    else:
        print("\n".join(f"{k}: {v}" for k, v in out.items()))
    if args.save is not None:
        try:  # the metrics are printed first: a failed save loses nothing but the file
            results.save(result, args.save)
        except OSError as exc:
            raise ValueError(f"--save: cannot write {args.save} ({exc.strerror})") from None
    return 0
