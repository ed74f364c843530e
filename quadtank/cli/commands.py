"""What each command does, once its arguments are parsed and checked."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, replace

from quadtank.cli.options import estimator_name, finite, loop_config, models_for, nmpc_config, plant_params, setup_of
from quadtank.core.casadi_tools import can_compile, compiler
from quadtank.core.files import writable_path
from quadtank.data import dataset

__all__ = []


def data_command(args) -> int:
    writable_path(args.out, "--out")
    config = dataset.ExcitationConfig(seed=args.seed)
    data = dataset.generate(config)
    data.to_csv(args.out)
    print(json.dumps({"out": args.out, "samples": int(data.t.size), "seed": config.seed,
                      "duration_s": config.duration, "dt_s": config.dt}))
    return 0


def cache_command(args) -> int:
    from quadtank.core import cache

    if args.action == "clear":
        removed = cache.clear(args.kind)
        if args.json:
            print(json.dumps({"folder": str(cache.cache_dir()), "removed": removed}))
        else:
            for kind, n in removed.items():
                print(f"removed {kind}: {n['files']} files, {n['bytes'] / 1e6:.1f} MB")
        return 0
    if args.kind:
        raise ValueError("--kind: only with clear")
    info = cache.summary()
    if args.json:
        print(json.dumps(info))
    else:
        print(f"cache folder {info['folder']} (QUADTANK_CACHE); entries are keyed by their data, settings and code")
        for kind, n in info["kinds"].items():
            print(f"  {kind:9s} {n['files']:6d} files {n['bytes'] / 1e6:10.1f} MB")
    return 0


def assignments_command(args) -> int:
    from quadtank import course

    if args.action == "list":
        rows = [{"name": a.name, "title": a.title, "part": a.part, "points": a.points,
                 "answers": [x.name for x in a.answers]} for a in course.ASSIGNMENTS.values()]
        if args.json:
            print(json.dumps(rows))
        else:
            for r in rows:
                print(f"{r['name']:14s} {r['part']:15s} {r['points']:g} points  {r['title']}")
        return 0
    if args.name is None:
        raise ValueError(f"NAME: {args.action} needs an assignment, one of {tuple(course.ASSIGNMENTS)}")
    if args.action == "release":
        if args.out is None:
            raise ValueError("--out: the folder to write the student notebooks to")
        if args.submissions:
            raise ValueError("SUBMISSION: only grade takes submissions")
        if args.students is not None and not args.secret:
            raise ValueError("--secret: a roster's variants need the course secret")
        paths = course.release(args.name, args.out, args.students, args.secret)
        if args.json:
            print(json.dumps({"assignment": args.name, "notebooks": [str(p) for p in paths]}))
        else:
            print(f"released {len(paths)} notebook(s) of {args.name} to {args.out}")
        return 0
    if args.out is None:
        raise ValueError("--out: the grade sheet (CSV) to write")
    if not args.submissions:
        raise ValueError("SUBMISSION: give the notebooks to grade")
    writable_path(args.out, "--out")
    if args.gradescope is not None:
        writable_path(args.gradescope, "--gradescope")
    try:
        rows = course.grade(args.name, args.submissions, args.out, timeout=args.timeout, jobs=args.jobs,
                                 feedback=args.feedback, memory_mb=args.memory, students=args.students,
                                 secret=args.secret, gradescope=args.gradescope, progress=True)
    except RuntimeError as exc:  # the package changed under the grader: no sheet is written
        print(f"error: {exc}", file=sys.stderr)
        return 1
    keys = ("submission", "student", "assignment", "score", "max_score", "status", "feedback")
    if args.json:
        print(json.dumps([{k: r[k] for k in keys} for r in rows]))
    else:
        for r in rows:
            print(f"{r['score']:4g}/{r['max_score']:g}  {r['status']:15s} {r['submission']}")
    return 0


def diverged(headline: dict, spectra: dict) -> dict:
    """Models whose headline prediction diverged, each with the reason."""
    out = {}
    for name, tanks in headline.items():
        bad = [t for t, sc in tanks.items() if sc.get("diverged")]
        if not bad:
            continue
        reason = f"the free run left the finite range on {', '.join(bad)}"
        if name == "bilinear_koopman" and spectra.get("worst_spectral_radius", 0.0) >= 1.0:
            reason += (f": the lifted operator is unstable (spectral radius up to {spectra['worst_spectral_radius']:.4f} "
                       "over the input box); --stability enforce, the default outside --fast, replaces it by a certified one")
        out[name] = reason
    return out


def certificate(model) -> dict:
    """What is proven about the bilinear model over the input box, beside what the grid checks."""
    from quadtank import koopman

    cert = koopman.certify(model)
    return {"certified": cert.certified, "rho": cert.rho if cert.certified else None,
            "corner_spectral_radius": cert.corner_radius, "input_box_v": [cert.low, cert.high],
            "statement": cert.describe()}


def identify_command(args) -> int:
    from quadtank.sysid import identification, storage, tuning

    if not 0 <= args.koopman_trials <= storage.MAX_TRIALS:
        raise ValueError(f"--koopman-trials must be between 0 and {storage.MAX_TRIALS}, got {args.koopman_trials}")
    if args.storage is not None:
        if not args.koopman_trials:
            raise ValueError("--storage: it holds the Koopman study, so it needs --koopman-trials N")
        storage.check_storage(args.storage)
    data, setup = setup_of(args)
    h_est = identification.estimate(data, setup.filter, setup.params)
    if args.koopman_trials:
        # the study scores candidates on 2000-2500 s after fitting on 0-2000 s, whatever the protocol
        study = tuning.tune_koopman(data, h_est, args.koopman_trials, setup, storage=args.storage,
                                    progress=None, space="dictionary")
        setup = replace(setup, koopman=tuning.koopman_config(study))
    ident = identification.fit_models(data, setup, h_est=h_est, use_cache=not args.no_cache, progress=None,
                                      with_pinn=not args.no_pinn)
    res = identification.evaluate(ident, data)
    keep = ("rmse", "mae", "nrmse", "vaf")
    pick = lambda table: {m: {t: {k: s[k] for k in keep} for t, s in tanks.items()} for m, tanks in table.items()}  # noqa: E731
    spectra = identification.spectra(ident.models["bilinear_koopman"])
    out = {
        "protocol": setup.protocol, "plant": args.plant, "seed": args.seed, "filter": setup.filter, "fast": bool(args.fast),
        "dt_s": ident.models["bilinear_koopman"].dt,
        "n_observables": ident.models["bilinear_koopman"].n_state,
        "koopman": asdict(ident.setup.koopman),
        "pinn": asdict(setup.pinn),
        "spectral_radius": spectra["spectral_radius"],
        "worst_spectral_radius": spectra["worst_spectral_radius"],
        "certificate": certificate(ident.models["bilinear_koopman"]),
        "stability": {"mode": setup.stability, "action": ident.stability["action"],
                      "regressor": ident.stability["regressor"],
                      "requested_worst_spectral_radius": ident.stability["requested"]},
        "models": pick(res["headline"]),
        "headline_depth": res["headline_depth"],
        "depths": {d: pick(table) for d, table in res["depths"].items()},
        "fit_seconds": ident.timings,
        "diverged": diverged(res["headline"], spectra),
    }
    if args.json:
        print(json.dumps(finite(out)))
    else:
        print(f"protocol {setup.protocol}, filter {setup.filter}, seed {args.seed}, Koopman {ident.setup.koopman.describe()}, "
              f"n_obs {out['n_observables']}, rho(A) {out['spectral_radius']:.5f}, worst rho {out['worst_spectral_radius']:.5f}"
              + ("" if ident.stability["action"] == "kept" else
                 f" (the settings asked for reached {ident.stability['requested']:.5f}: {ident.stability['action']})"))
        for name, tanks in out["models"].items():
            cells = "  ".join(f"{t} {s['rmse']:.4f} cm {s['vaf']:7.2f} %" for t, s in tanks.items())
            print(f"{name:17s} [{out['headline_depth'][name]}]  {cells}")
    return 0


def tune_command(args) -> int:
    from quadtank.core.threads import check_jobs
    from quadtank.sysid import identification, storage, tuning

    check_jobs(args.jobs, "jobs")
    if not 1 <= args.trials <= storage.MAX_TRIALS:
        raise ValueError(f"--trials must be between 1 and {storage.MAX_TRIALS}, got {args.trials}")
    if args.storage is not None:
        storage.check_storage(args.storage)
    data, setup = setup_of(args)
    h_est = identification.estimate(data, setup.filter, setup.params)
    if args.model == "koopman":
        study = tuning.tune_koopman(data, h_est, args.trials, setup, storage=args.storage, study_name=args.study_name,
                                    seed=args.seed, n_jobs=args.jobs, progress=None, space=args.space)
    else:
        kw = dict(adam_epochs=40, lbfgs_iterations=10) if args.fast else {}
        study = tuning.tune_pinn(data, h_est, args.trials, setup, storage=args.storage, study_name=args.study_name,
                                 seed=args.seed, n_jobs=args.jobs, progress=None, **kw)
    from quadtank.sysid.tuning import PENALTY

    complete = [t for t in study.trials if t.value is not None]
    diverged = study.best_value >= PENALTY
    out = {"study": study.study_name, "trials": len(complete), "best_value": None if diverged else study.best_value,
           "best_params": None if diverged else study.best_params,
           "first_trial": {"params": complete[0].params, "value": complete[0].value},
           "diverged": (f"every one of the {len(complete)} trials ran away in its free run (objective at the "
                        f"{PENALTY:g} cm penalty): no setting is usable on this record") if diverged else None}
    print(json.dumps(finite(out)) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


def control_command(args) -> int:
    from quadtank import controllers
    from quadtank.controllers import pid
    from quadtank.data import references, signals
    from quadtank.loop import results, simulator

    signals.make_rng(args.seed)  # every argument is checked before any model is built
    if args.save is not None:
        writable_path(args.save, "--save")
    params = plant_params(args)
    if args.controller == "dpid":  # NMPC options the DPID has no use for are refused, never dropped
        for flag, value, default in (("--mode", args.mode, "rti"), ("--rti", args.rti, "fused"), ("--jit", args.jit, None),
                                     ("--steady-weight", args.steady_weight, 0.0)):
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
                           progress=None, params=params)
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


def batch_command(args) -> int:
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
    out = batch.run_batch(args.scenario, fitted, names, range(args.seeds), directory=args.dir, loop=loop,
                          config=config, n_jobs=args.jobs, progress=None, scheduler=args.scheduler, params=params,
                          gains=gains)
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
