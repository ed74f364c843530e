"""Command line: ``python -m quadtank <command>``.

Commands
--------
data
    Generate the identification record of Section V-B and write it as CSV.
identify
    Fit the four surrogates and the oracle and print Table III (Section V-E).
tune
    Run (or resume) an Optuna study of the Koopman or PINN settings.
control
    Run one closed-loop scenario with one controller (Sections V-F, V-G).
batch
    Run (or resume) a multi-seed batch and print Table V (Section V-I).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, replace

from . import dataset
from .batch import BATCH_CONTROLLERS
from .controllers import CONTROLLER_NAMES


def _data(args) -> int:
    config = dataset.ExcitationConfig(seed=args.seed)
    data = dataset.generate(config)
    data.to_csv(args.out)
    print(json.dumps({"out": args.out, "samples": int(data.t.size), "seed": config.seed,
                      "duration_s": config.duration, "dt_s": config.dt}))
    return 0


def _finite(x):
    """JSON has no inf/NaN: a diverged score is written as null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _setup(args):
    from . import identification

    config = dataset.ExcitationConfig.fast(seed=args.seed) if args.fast else dataset.ExcitationConfig(seed=args.seed)
    setup = identification.Setup(protocol=getattr(args, "protocol", "holdout"), filter=args.filter)
    return dataset.generate(config), (setup.fast() if args.fast else setup)


def _identify(args) -> int:
    from . import identification

    data, setup = _setup(args)
    h_est = identification.estimate(data, setup.filter, setup.params)
    if args.koopman_trials < 0:
        raise ValueError(f"koopman-trials must be non-negative, got {args.koopman_trials}")
    if args.koopman_trials:
        from . import tuning

        # the study scores candidates on 2000-2500 s after fitting on 0-2000 s, whatever the protocol
        study = tuning.tune_koopman(data, h_est, args.koopman_trials, setup, storage=args.storage,
                                    progress=not args.json)
        setup = replace(setup, koopman=tuning.koopman_config(study))
    ident = identification.fit_models(data, setup, h_est=h_est, use_cache=not args.no_cache, progress=not args.json)
    res = identification.evaluate(ident, data)
    keep = ("rmse", "mae", "nrmse", "vaf")
    pick = lambda table: {m: {t: {k: s[k] for k in keep} for t, s in tanks.items()} for m, tanks in table.items()}  # noqa: E731
    spectra = identification.spectra(ident.models["bilinear_koopman"])
    out = {
        "protocol": setup.protocol, "seed": args.seed, "filter": setup.filter, "fast": bool(args.fast),
        "dt_s": ident.models["bilinear_koopman"].dt,
        "n_observables": ident.models["bilinear_koopman"].n_state,
        "koopman": asdict(setup.koopman),
        "spectral_radius": spectra["spectral_radius"],
        "worst_spectral_radius": spectra["worst_spectral_radius"],
        "models": pick(res["headline"]),
        "headline_depth": res["headline_depth"],
        "depths": {d: pick(table) for d, table in res["depths"].items()},
        "fit_seconds": ident.timings,
    }
    if args.json:
        print(json.dumps(_finite(out)))
    else:
        print(f"protocol {setup.protocol}, filter {setup.filter}, seed {args.seed}, n_obs {out['n_observables']}, "
              f"rho(A) {out['spectral_radius']:.5f}, worst rho {out['worst_spectral_radius']:.5f}")
        for name, tanks in out["models"].items():
            cells = "  ".join(f"{t} {s['rmse']:.4f} cm {s['vaf']:7.2f} %" for t, s in tanks.items())
            print(f"{name:17s} [{out['headline_depth'][name]}]  {cells}")
    return 0


def _tune(args) -> int:
    from . import identification, tuning

    data, setup = _setup(args)
    h_est = identification.estimate(data, setup.filter)
    if args.model == "koopman":
        study = tuning.tune_koopman(data, h_est, args.trials, setup, storage=args.storage, study_name=args.study_name,
                                    seed=args.seed, progress=not args.json)
    else:
        kw = dict(adam_epochs=40, lbfgs_iterations=10) if args.fast else {}
        study = tuning.tune_pinn(data, h_est, args.trials, setup, storage=args.storage, study_name=args.study_name,
                                 seed=args.seed, progress=not args.json, **kw)
    complete = [t for t in study.trials if t.value is not None]
    out = {"study": study.study_name, "trials": len(complete), "best_value": study.best_value,
           "best_params": study.best_params, "first_trial": {"params": complete[0].params, "value": complete[0].value}}
    print(json.dumps(_finite(out)) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


def _control(args) -> int:
    from . import controllers, nmpc, pipeline, references, results, simulator

    if args.duration is not None and args.duration <= 0:
        raise ValueError(f"duration must be positive, got {args.duration}")
    loop = simulator.LoopConfig(estimator=args.estimator,
                                duration=args.duration or (60.0 if args.fast else simulator.LoopConfig.duration))
    config = nmpc.NMPCConfig(mode=args.mode)
    fitted = None
    if controllers.REGISTRY[args.controller].needs_model:
        data_config = dataset.ExcitationConfig.fast() if args.fast else dataset.ExcitationConfig()
        fitted = pipeline.control_models(dataset.generate(data_config), fast=args.fast,
                                         progress=False if args.json else None)
    ctrl = controllers.make_controller(args.controller, fitted, config, loop.dt)
    result = simulator.run(ctrl, references.scenario(args.scenario), loop, seed=args.seed, scenario=args.scenario,
                           progress=not args.json)
    if args.save:
        results.save(result, args.save)
    perf = results.performance(result)
    keys = ("rmse", "nrmse", "ise", "rtf", "solve_time_median_ms", "solve_time_p99_ms", "solver_failures", "steps")
    out = {k: perf[k] for k in keys}
    out.update({"controller": args.controller, "scenario": args.scenario, "seed": args.seed,
                "estimator": args.estimator, "mode": args.mode if args.controller != "dpid" else None,
                "constraint_violation": results.constraint_violation(result)})
    if args.json:
        print(json.dumps(_finite(out)))
    else:
        print("\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


def _batch(args) -> int:
    from . import batch, controllers, pipeline, simulator

    if args.seeds < 2:
        raise ValueError(f"seeds must be at least 2 for a confidence interval, got {args.seeds}")
    names = tuple(args.controllers)
    loop = simulator.LoopConfig(duration=args.duration or (60.0 if args.fast else simulator.LoopConfig.duration))
    fitted = None
    if any(controllers.REGISTRY[c].needs_model for c in names):
        data_config = dataset.ExcitationConfig.fast() if args.fast else dataset.ExcitationConfig()
        fitted = pipeline.control_models(dataset.generate(data_config), fast=args.fast,
                                         progress=False if args.json else None)
    out = batch.run_batch(args.scenario, fitted, names, range(args.seeds), directory=args.dir, loop=loop,
                          n_jobs=args.jobs, progress=not args.json)
    table = batch.summarize(out)
    result = {"scenario": args.scenario, "seeds": out["seeds"], "directory": out["directory"],
              "ran": out["ran"], "reused": out["reused"], "wall_time_s": out["wall_time"],
              "controllers": {name: {m: {"mean": s["mean"], "std": s["std"], "ci99": list(s["ci"]),
                                         "values": s["values"]} for m, s in per.items()}
                              for name, per in table.items()},
              "solver_failures": {name: int(sum(out["metrics"][name]["solver_failures"])) for name in names}}
    if args.json:
        print(json.dumps(_finite(result)))
    else:
        for name, per in result["controllers"].items():
            cells = "  ".join(f"{m} {v['mean']:.4g} ± {v['std']:.2g}" for m, v in per.items())
            print(f"{name:17s} {cells}")
    return 0


def main(argv=None) -> int:
    """Entry point of ``python -m quadtank``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (``sys.argv[1:]`` by default).

    Returns
    -------
    int
        Exit status: 0, or 2 for a rejected argument.
    """
    parser = argparse.ArgumentParser(prog="python -m quadtank", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("data", help="write the identification dataset (Section V-B) as CSV")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed, help="MT19937 seed (default 100)")
    p.set_defaults(func=_data)

    def common(p):
        p.add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed, help="dataset seed (default 100)")
        p.add_argument("--filter", choices=("random_walk", "rts", "ekf", "none"), default="random_walk",
                       help="level estimates the models are fitted on (default: the paper's random-walk filter)")
        p.add_argument("--fast", action="store_true", help="short record and schedule (for tests only)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("identify", help="fit and score the surrogates (Table III)")
    p.add_argument("--protocol", choices=("paper", "holdout"), default="paper")
    p.add_argument("--no-cache", action="store_true", help="retrain the PINN even if a cached one exists")
    p.add_argument("--koopman-trials", type=int, default=0, metavar="N",
                   help="tune the Koopman settings with an N-trial Optuna study first (default 0: Table II)")
    p.add_argument("--storage", default=None, help="Optuna storage URL of that study (default: SQLite in the cache)")
    common(p)
    p.set_defaults(func=_identify)

    p = sub.add_parser("tune", help="run or resume an Optuna study")
    p.add_argument("--model", choices=("koopman", "pinn"), required=True)
    p.add_argument("--trials", type=int, default=40, help="completed trials the study should hold")
    p.add_argument("--storage", default=None, help="Optuna storage URL (default: SQLite in the cache folder)")
    p.add_argument("--study-name", default=None)
    common(p)
    p.set_defaults(func=_tune)

    p = sub.add_parser("control", help="run a closed-loop scenario (Table V's metrics)")
    p.add_argument("--controller", required=True, choices=CONTROLLER_NAMES)
    p.add_argument("--scenario", required=True, choices=("steps", "sine"))
    p.add_argument("--seed", type=int, default=0, help="seed of the loop's noise (default 0)")
    p.add_argument("--estimator", choices=("ekf", "random_walk", "none"), default="ekf",
                   help="what the controller sees (default: the plant EKF)")
    p.add_argument("--mode", choices=("rti", "converged"), default="rti", help="NMPC iterations per sample")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default 1500; 60 with --fast)")
    p.add_argument("--save", default=None, help="write the logged run to this .npz file")
    p.add_argument("--fast", action="store_true", help="short record, schedule and run (for tests only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_control)

    p = sub.add_parser("batch", help="run or resume a multi-seed batch (Table V)")
    p.add_argument("--scenario", required=True, choices=("steps", "sine"))
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    p.add_argument("--controllers", nargs="+", default=list(BATCH_CONTROLLERS), choices=CONTROLLER_NAMES)
    p.add_argument("--jobs", type=int, default=None, help="parallel workers (default: one per core)")
    p.add_argument("--dir", default=None, help="where runs are stored (default: the cache); reruns resume")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 1500)")
    p.add_argument("--fast", action="store_true", help="short record, schedule and runs (for tests only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_batch)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
