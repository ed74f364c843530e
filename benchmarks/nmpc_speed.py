"""Speed of the NMPC and the closed loop (Section V-I's real-time factor).

For every NMPC of the book and every implementation of the real-time
iteration (:data:`quadtank.studies.rti_speed.SPEED_VARIANTS`): the median, p99 and
worst time of the timed call, the rest of the loop per sample, and the
closed-loop real-time factor over the full 1500 s sinusoid (every cost
counted: estimator, solver, plant integration, logging). The DPID's RTF is
given beside them. With ``--batch`` it also times the 100-run batch
(2 scenarios x 5 controllers x 10 seeds x 1500 s) on two workers.

Run with ``python benchmarks/nmpc_speed.py [--batch] [--offset-free] [--names ...]`` on an
otherwise idle machine. The compiled variant needs a C compiler; its first
build of a model is cached and not timed.
"""

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from quadtank import controllers, report
from quadtank.data import dataset, references
from quadtank.loop import (
    results,
    simulator,  # noqa: E402
)
from quadtank.studies import batch, book_models, rti_speed
from quadtank.studies.runspec import RunSpec
from quadtank.sysid import identification

optuna.logging.set_verbosity(optuna.logging.WARNING)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--names", nargs="+", default=list(controllers.MODEL_NAMES), help="NMPCs to time")
    parser.add_argument("--batch", action="store_true", help="also time the 100-run batch on two workers")
    parser.add_argument("--offset-free", action="store_true",
                        help="time the offset-free NMPC (with the EKF of integrating disturbances) instead of the paper's")
    args = parser.parse_args()
    data = dataset.generate()
    h_est = identification.estimate(data, "ekf")
    setup = book_models.control_setup(data, h_est=h_est)
    fitted = book_models.control_models(data, setup, h_est=h_est)
    speed = rti_speed.rti_speed(fitted, names=args.names, offset_free=args.offset_free)
    table = report.nmpc.rti_speed_table(speed)
    print(table.to_string(index=False))
    for name in args.names:
        base = speed[name, "sqpmethod"]
        worst = max(float(np.abs(v["u"] - base["u"]).max()) for (n, _), v in speed.items() if n == name)
        print(f"{name}: largest input difference to sqpmethod {worst:.1e} V")
    res = simulator.run(controllers.make_controller("dpid"), references.sinusoid, simulator.LoopConfig(), seed=0,
                        progress=False)
    print(f"dpid: RTF {results.performance(res)['rtf']:.0f}")
    if args.batch:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            for scenario in ("steps", "sine"):
                batch.run_batch(RunSpec(scenario), fitted, batch.BATCH_CONTROLLERS, range(10), directory=tmp, n_jobs=2,
                                progress=False)
            print(f"100-run batch on 2 workers: {(time.perf_counter() - start) / 60:.2f} min")


if __name__ == "__main__":
    main()
