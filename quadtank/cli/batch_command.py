"""``quadtank batch``: run (or resume) a multi-seed batch and print Table V (Section V-I)."""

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
from quadtank.core.casadi_tools import compiler
from quadtank.studies.batch import BATCH_CONTROLLERS
from quadtank.studies.runspec import RunSpec

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``batch`` to the command line.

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
    p = sub.add_parser("batch", parents=[shared["fast"], shared["json"]],
                       help="run or resume a multi-seed batch (Table V)")
    p.add_argument("--scenario", required=True, choices=("steps", "sine", "plateaus", "long_steps"),
                   help="steps: the step cascade; sine: the MIMO sinusoid (Section V-G); plateaus: ten set-point "
                        "pairs held 150 s each (the robustness chapter); long_steps: the cascade's set-points held "
                        "600 s each (the non-minimum-phase chapter)")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    p.add_argument("--controllers", nargs="+", default=list(BATCH_CONTROLLERS), choices=CONTROLLER_NAMES,
                   metavar="NAME", help=f"controllers to run, of {', '.join(CONTROLLER_NAMES)} "
                   f"(default: {' '.join(BATCH_CONTROLLERS)})")
    p.add_argument("--jobs", type=int, default=None, help="parallel workers (default: one per core)")
    p.add_argument("--scheduler", default=None,
                   help="address of a dask.distributed scheduler (tcp://HOST:8786): run on its workers instead of "
                        "the local pool; they need the package and access to --dir")
    p.add_argument("--dir", default=None, help="where runs are stored (default: the cache); reruns resume")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 1500)")
    add_solver_options(p)
    add_plant_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank batch`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    from quadtank.controllers import pid
    from quadtank.studies import batch

    if args.seeds < 2:
        raise ValueError(f"seeds must be at least 2 for a confidence interval, got {args.seeds}")
    if args.seeds > batch.MAX_SEEDS:
        raise ValueError(f"seeds must be at most {batch.MAX_SEEDS}, got {args.seeds}")
    if args.jobs is not None and not 1 <= args.jobs <= batch.MAX_JOBS:
        raise ValueError(f"jobs must be between 1 and {batch.MAX_JOBS}, got {args.jobs}")
    names = tuple(dict.fromkeys(args.controllers))
    params = plant_params(args)
    loop = loop_config(args, estimator_name(args))
    config = nmpc_config(args)
    gains = pid.book_gains(params)
    if args.scheduler is not None:
        batch.connect(args.scheduler).close()  # an unreachable scheduler is named before any model is built
    if args.jit:
        compiler()  # named before any model is built
    fitted = models_for(names, args)
    spec = RunSpec(args.scenario, loop=loop, config=config, params=params, gains=gains)
    out = batch.run_batch(spec, fitted, names, range(args.seeds), directory=args.dir, n_jobs=args.jobs, progress=None,
                          scheduler=args.scheduler)
    table = batch.summarize(out)
    result = {"scenario": args.scenario, "plant": args.plant, "offset_free": args.offset_free,
              "steady_weight": args.steady_weight,
              "plant_params": json.loads(args.plant_params) if args.plant_params else {},
              "seeds": out["seeds"], "directory": out["directory"],
              "ran": out["ran"], "reused": out["reused"], "wall_time_s": out["wall_time"],
              "controllers": {name: {m: {"mean": s["mean"], "std": s["std"], "ci99": list(s["ci"]),
                                         "values": s["values"]} for m, s in per.items()}
                              for name, per in table.items()},
              "solver_failures": {name: int(sum(out["metrics"][name]["solver_failures"])) for name in names}}
    if args.json:
        print(json.dumps(finite(result)))
    else:
        for name, per in result["controllers"].items():
            cells = "  ".join(f"{m} {v['mean']:.4g} ± {v['std']:.2g}" for m, v in per.items())
            print(f"{name:17s} {cells}")
    return 0
