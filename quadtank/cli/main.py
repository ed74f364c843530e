"""Command line: ``python -m quadtank <command>``."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from quadtank import __version__
from quadtank.cli.commands import (
    assignments_command,
    batch_command,
    cache_command,
    control_command,
    data_command,
    identify_command,
    tune_command,
)
from quadtank.cli.options import add_plant_options, add_solver_options, check_environment
from quadtank.controllers.registry import CONTROLLER_NAMES
from quadtank.core.interrupts import terminate_on_sigterm, terminated
from quadtank.data import dataset
from quadtank.studies.batch import BATCH_CONTROLLERS

__all__ = ["main"]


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
    parser = argparse.ArgumentParser(prog="quadtank", description="Identification and NMPC of the quadruple-tank "
                                     "process: the command line of the quadtank book (also python -m quadtank).",
                                     epilog="Every command checks its arguments before it starts; a rejected one "
                                     "ends with exit status 2 and a one-line message.")
    parser.add_argument("--version", action="version", version=f"quadtank {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("data", help="write the identification dataset (Section V-B) as CSV")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed, help="MT19937 seed (default 100)")
    p.set_defaults(func=data_command)

    def common(p):
        p.add_argument("--seed", type=int, default=dataset.ExcitationConfig.seed, help="dataset seed (default 100)")
        p.add_argument("--filter", choices=("random_walk", "rts", "ekf", "none"), default=None,
                       help="level estimates the models are fitted on (default: rts, the random-walk RTS smoother; "
                            "random_walk is the paper's filter)")
        p.add_argument("--plant", choices=("minimum", "nonminimum"), default="minimum",
                       help="the setting whose record is generated and identified: Table I's minimum-phase plant from "
                            "P- (default) or Johansson's non-minimum-phase one from P+")
        p.add_argument("--fast", action="store_true", help="short record and schedule (for tests only)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("identify", help="fit and score the surrogates (Table III)")
    p.add_argument("--protocol", choices=("paper", "holdout"), default="paper",
                   help="paper: fit on the whole record, as the paper's code; holdout: fit on 0-2500 s, score after")
    p.add_argument("--no-cache", action="store_true", help="retrain the PINN even if a cached one exists")
    p.add_argument("--no-pinn", action="store_true",
                   help="fit and score every model but the PINN (whose full training takes about 5 minutes)")
    p.add_argument("--koopman", choices=("default", "table2"), default="default",
                   help="Koopman settings: default (h and sqrt|h|, no RBF) or table2 (the paper's 24 observables "
                        "and 8 RBFs)")
    p.add_argument("--pinn", choices=("default", "table2"), default="default",
                   help="PINN: default (scaled to the operating box, unclipped, physics residual on 10 000 "
                        "collocation points over it, 500 Adam epochs, at most 2000 L-BFGS iterations) or table2 "
                        "(the paper's: scaled to the data and clipped to it)")
    p.add_argument("--stability", choices=("enforce", "off"), default=None,
                   help="enforce (the default, but off with --fast): a bilinear model not proven stable over the "
                        "input box (no Lyapunov certificate) is fitted again under the certificate's constraint, or "
                        "replaced by the default settings, and the JSON says so; off: keep it, as the paper did")
    p.add_argument("--koopman-trials", type=int, default=0, metavar="N",
                   help="choose the Koopman settings (dictionary included) with an N-trial Optuna study inside "
                        "the training window first (default 0: --koopman)")
    p.add_argument("--storage", default=None, help="Optuna storage URL of that study (default: SQLite in the cache)")
    common(p)
    p.set_defaults(func=identify_command)

    p = sub.add_parser("tune", help="run or resume an Optuna study")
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
    common(p)
    p.set_defaults(func=tune_command)

    p = sub.add_parser("control", help="run a closed-loop scenario (Table V's metrics)")
    p.add_argument("--controller", required=True, choices=CONTROLLER_NAMES, help="the controller")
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
    p.add_argument("--fast", action="store_true", help="short record, schedule and run (for tests only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=control_command)

    p = sub.add_parser("batch", help="run or resume a multi-seed batch (Table V)")
    p.add_argument("--scenario", required=True, choices=("steps", "sine", "plateaus", "long_steps"),
                   help="steps: the step cascade; sine: the MIMO sinusoid (Section V-G); plateaus: ten set-point "
                        "pairs held 150 s each (the robustness chapter); long_steps: the cascade's set-points held "
                        "600 s each (the non-minimum-phase chapter)")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    p.add_argument("--controllers", nargs="+", default=list(BATCH_CONTROLLERS), choices=CONTROLLER_NAMES,
                   help=f"controllers to run (default: {' '.join(BATCH_CONTROLLERS)})")
    p.add_argument("--jobs", type=int, default=None, help="parallel workers (default: one per core)")
    p.add_argument("--scheduler", default=None,
                   help="address of a dask.distributed scheduler (tcp://HOST:8786): run on its workers instead of "
                        "the local pool; they need the package and access to --dir")
    p.add_argument("--dir", default=None, help="where runs are stored (default: the cache); reruns resume")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 1500)")
    add_solver_options(p)
    add_plant_options(p)
    p.add_argument("--fast", action="store_true", help="short record, schedule and runs (for tests only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=batch_command)

    p = sub.add_parser("cache", help="what the cache folder holds (info), or remove it (clear)")
    p.add_argument("action", choices=("info", "clear"))
    p.add_argument("--kind", nargs="+", default=None, choices=("pinn", "estimates", "batch", "compiled", "studies"),
                   help="with clear: only these kinds (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cache_command)

    p = sub.add_parser("assignments", help="list the assignments, release student notebooks, grade submissions")
    p.add_argument("action", choices=("list", "release", "grade"))
    p.add_argument("name", nargs="?", default=None, help="the assignment (see list)")
    p.add_argument("submissions", nargs="*", help="with grade: the submitted notebooks")
    p.add_argument("--out", default=None, help="release: the folder; grade: the grade sheet (CSV)")
    p.add_argument("--students", default=None, help="a roster CSV (a 'student' column): one variant per student")
    p.add_argument("--secret", default=None, help="the course secret the variants are drawn from")
    p.add_argument("--timeout", type=float, default=900.0, help="grade: seconds one submission may run (900)")
    p.add_argument("--memory", type=int, default=8192, help="grade: MiB of memory one submission may use (8192)")
    p.add_argument("--jobs", type=int, default=1, help="grade: submissions run at once (1)")
    p.add_argument("--feedback", default=None, help="grade: a folder for each submission's feedback (markdown)")
    p.add_argument("--gradescope", default=None, help="grade: a Gradescope results.json (one submission)")
    p.add_argument("--json", action="store_true", help="print one JSON object (progress on stderr)")
    p.set_defaults(func=assignments_command)
    args = parser.parse_args(argv)
    previous = terminate_on_sigterm()  # SIGTERM unwinds: temporary files are removed, workers stop
    try:
        check_environment()
        return args.func(args)
    except (ValueError, ImportError) as exc:
        if terminated():
            raise SystemExit(143) from None
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except Exception:
        if terminated():  # a library that turned the SIGTERM into an error of its own: still just a SIGTERM
            raise SystemExit(143) from None
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        if terminated() and _stranded_heartbeats():
            # everything has unwound (temporary files removed, workers stopped), but the signal cut an Optuna
            # trial off while its heartbeat thread was starting: that thread would keep the process alive
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(143)


def _stranded_heartbeats() -> list:
    """Optuna heartbeat threads still running once the command has unwound (never joined: a SIGTERM cut in)."""
    import threading

    return [t for t in threading.enumerate() if t.is_alive() and not t.daemon and "_record_heartbeat" in t.name]
