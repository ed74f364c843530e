"""``quadtank tune``: run (or resume) an Optuna study of the Koopman or PINN settings."""

from __future__ import annotations

import argparse
import json

from quadtank.cli.options import finite, setup_of

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``tune`` to the command line.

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
    p = sub.add_parser("tune", parents=[shared["seed"], shared["record"], shared["fast"], shared["json"]],
                       help="run or resume an Optuna study")
    p.add_argument("--model", choices=("koopman", "pinn"), required=True, help="which settings to tune")
    p.add_argument("--space", choices=("dictionary", "paper"), default="dictionary",
                   help="Koopman search space: dictionary (default: the observables too, stable candidates first) "
                        "or paper (RBFs, bandwidth and penalty on Table II's observables)")
    p.add_argument("--trials", type=int, default=40, help="completed trials the study should hold")
    p.add_argument("--storage", default=None, help="Optuna storage URL (default: SQLite in the cache folder)")
    p.add_argument("--study-name", default=None,
                   help="name of the study (default: one from a hash of the model, data and settings)")
    p.add_argument("--jobs", type=int, default=1,
                   help="parallel trials, threads of this process that share its cores (default: 1)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank tune`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    from quadtank.core.threads import check_jobs
    from quadtank.sysid import identification, storage, tuning

    check_jobs(args.jobs, "jobs")
    if not 1 <= args.trials <= storage.MAX_TRIALS:
        raise ValueError(f"--trials must be between 1 and {storage.MAX_TRIALS}, got {args.trials}")
    if args.storage is not None:
        storage.check_storage(args.storage)
    data, setup = setup_of(args)
    h_est = identification.estimate(data, setup.filter, setup.params)
    settings = storage.StudySettings(args.storage, args.study_name, args.seed, args.jobs)
    if args.model == "koopman":
        study = tuning.tune_koopman(data, h_est, args.trials, setup, settings=settings, progress=None, space=args.space)
    else:
        kw = dict(adam_epochs=40, lbfgs_iterations=10) if args.fast else {}
        study = tuning.tune_pinn(data, h_est, args.trials, setup, settings=settings, progress=None, **kw)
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
