"""``quadtank control``: run one closed-loop scenario with one controller (Sections V-F, V-G)."""

from __future__ import annotations

import argparse
import json
import signal

from quadtank.cli.options import (
    add_login_options,
    add_plant_options,
    add_solver_options,
    estimator_name,
    finite,
    loop_config,
    models_for,
    nmpc_config,
    nominal_params,
    password_of,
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
    rig = p.add_argument_group("on a rig", "run against an OPC UA rig instead of the simulator "
                                           "(quadtank rig serve, or a PLC)")
    rig.add_argument("--rig", default=None, metavar="URL", help="the rig's endpoint, opc.tcp://HOST:PORT")
    rig.add_argument("--rig-map", default=None, metavar="TOML",
                     help="its node ids and scalings (default: the simulated rig's own nodes)")
    rig.add_argument("--speed", type=float, default=None, metavar="X",
                     help="rig seconds per wall second (default 1: real hardware)")
    add_login_options(rig)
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
    rig = _rig_config(args)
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
    if rig is None:
        result = simulator.run(ctrl, references.scenario(args.scenario), loop, seed=args.seed, scenario=args.scenario,
                               progress=None, truth=simulator.SimulatedPlant(params))
        timing = {}
    else:
        done = _on_rig(ctrl, references.scenario(args.scenario), loop, rig, args)
        result, timing = done.result, done.summary()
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
    if rig is not None:
        out.update({"rig": rig.url, "speed": rig.speed, **timing})
    if args.json:
        print(json.dumps(finite(out)))
    else:
        print("\n".join(f"{k}: {v}" for k, v in out.items()))
    if args.save is not None:  # the metrics are printed first: a failed save loses nothing but the file
        _save(result, args.save)
    return 0


def _save(result, path: str) -> None:
    from quadtank.loop import results

    try:
        results.save(result, path)
    except OSError as exc:
        raise ValueError(f"--save: cannot write {path} ({exc.strerror})") from None


def _rig_config(args):
    """The rig's settings from ``--rig`` and its options, checked; None without ``--rig`` (then they are refused)."""
    from quadtank.rig import client, nodes

    if args.rig is None:
        for flag, value in (("--rig-map", args.rig_map), ("--speed", args.speed), ("--user", args.user),
                            ("--password-file", args.password_file)):
            if value is not None:
                raise ValueError(f"{flag}: an option of a run on a rig; give --rig opc.tcp://HOST:PORT")
        return None
    if args.plant_params is not None:
        raise ValueError("--plant-params: the rig is the plant; its parameters are the rig's (quadtank rig serve "
                         "--plant-params sets the simulated one's)")
    node_map = nodes.load_map(args.rig_map) if args.rig_map is not None else nodes.SIMULATED
    user, password = password_of(args)
    return client.RigConfig(args.rig, node_map=node_map, speed=1.0 if args.speed is None else args.speed,
                            user=user, password=password, estimator_params=nominal_params(args))


def _on_rig(ctrl, reference, loop, rig, args):
    """The run on the rig; the run so far is saved with ``--save`` when the rig is lost or a signal stops it."""
    import sys

    from quadtank.rig import client

    try:
        return client.run(ctrl, reference, loop, rig, seed=args.seed, scenario=args.scenario)
    except (client.RigLost, client.RigStopped) as exc:
        if args.save is not None and exc.run is not None:
            _save(exc.run.result, args.save)
            print(f"saved the {exc.run.result.steps} samples so far to {args.save}", file=sys.stderr)
        if isinstance(exc, client.RigStopped):
            if exc.signum == signal.SIGINT:
                raise KeyboardInterrupt from None
            raise SystemExit(128 + exc.signum) from None
        raise
