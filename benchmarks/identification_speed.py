"""Speed of identification: Koopman fits and PINN training (issue: identification).

Run with ``python benchmarks/identification_speed.py [--full]``. Prints:

- the bilinear and linear Koopman fit times on the whole 5000 s record
  (all 99,997 transitions at the 0.2 s period);
- the PINN's full-batch Adam and L-BFGS cost per iteration on 100,000
  samples, the size the paper's code trains on (its own figure on a 2-core
  machine like this one: about 0.19 s per Adam epoch, 25 minutes for
  4000 + 4000 iterations), in float32 and with the Adam epochs under
  bfloat16 autocast (L-BFGS is float32 in both);
- the oracle's free run over the hold-out window (12,500 steps of 0.2 s):
  the CasADi run of ``PlantModel.free_run`` against its step-by-step numpy
  loop, which it equals to the last bit;
- with ``--full``, the complete Adam + L-BFGS schedule of Table II as the
  book trains it (0.2 s period, paper protocol, whole record), with the
  accuracy it reaches against the paper's Table III PINN row;
- with ``--collocation``, Table II's PINN and the collocation PINN
  (``pinn.COLLOCATION``) trained on the same hold-out window of EKF
  estimates: training time, its ratio, and the worst free-run VAF.
"""

import argparse
import time
from dataclasses import replace

import numpy as np
import torch
from plant_speed import best_of  # this folder's timing helper (the scripts run from it)

from quadtank import estimation, koopman, models
from quadtank.data import dataset
from quadtank.models import evaluation, pinn
from quadtank.studies import book_models
from quadtank.sysid import experiment, identification

PAPER_EPOCH_S = 0.19  # the paper's code, full-batch Adam epoch on 100k samples, 2 cores [s]
PAPER_TOTAL_S = 25 * 60  # the paper's code, 4000 Adam + 4000 L-BFGS on 100k samples [s]


def per_iteration(h, v, dt, precision: str, epochs: int = 30, iters: int = 20):
    """Adam and L-BFGS cost per iteration on the 0.05 s grid (stride 1): 100,000 transitions."""
    config = pinn.PINNConfig(adam_epochs=epochs, lbfgs_iterations=iters, precision=precision)
    model = pinn.train(h, v, dt, 1, config, progress=False)
    adam = model.history.adam_seconds / epochs
    lbfgs = model.history.lbfgs_seconds / max(1, len(model.history.lbfgs["total"]))
    return adam, lbfgs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also time the full 4000 + 4000 schedule")
    parser.add_argument("--collocation", action="store_true",
                        help="also train Table II's and the collocation PINN on the same hold-out window")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    data = dataset.generate()
    h = estimation.random_walk_filter(data.h)

    cfg = experiment.KoopmanConfig()
    d = cfg.dictionary(h)
    for name, fit in (("bilinear", koopman.fit_bilinear), ("linear", koopman.fit_linear)):
        times = []
        for _ in range(3):
            t = time.perf_counter()
            fit(h, data.v[:-1], d, cfg.alpha, dt=data.dt, stride=4)
            times.append(time.perf_counter() - t)
        print(f"{name} Koopman fit, whole record (n_obs={d.size}): {min(times):.2f} s")

    for precision in pinn.PRECISIONS:
        adam, lbfgs = per_iteration(h, data.v[:-1], data.dt, precision)
        print(f"PINN on {h.shape[0] - 1:,} samples, {precision}: {1e3 * adam:.1f} ms per Adam epoch "
              f"({PAPER_EPOCH_S / adam:.1f}x faster than the paper's code), {1e3 * lbfgs:.1f} ms per L-BFGS evaluation")
        est = 4000 * adam + 4000 * 1.1 * lbfgs
        print(f"  projected 4000 Adam + 4000 L-BFGS on 100k samples: {est / 60:.1f} min "
              f"(paper's code: about {PAPER_TOTAL_S / 60:.0f} min, {PAPER_TOTAL_S / est:.1f}x)")

    oracle = models.PlantModel(dt=0.2)
    grid = evaluation.on_grid(data, h, 4)
    i0 = grid.index(data.t[-1] / 2)
    h0, u = grid.h_est[i0], grid.u[i0:]
    fast_s, fast = best_of(lambda: oracle.free_run(h0, u))
    slow_s, slow = best_of(lambda: models.Model.free_run(oracle, h0, u), repeat=1)
    print(f"oracle free run, {u.shape[0]:,} steps of 0.2 s: {fast_s:.3f} s in CasADi, {slow_s:.1f} s step by step in numpy "
          f"({slow_s / fast_s:.0f}x); equal to the last bit: {bool(np.array_equal(fast, slow))}")

    if args.collocation:
        h_ekf = identification.estimate(data, "ekf")
        runs = {}
        for label, setup in (("Table II", experiment.Setup(protocol="holdout", filter="ekf")),
                             ("collocation", experiment.Setup.defaults(filter="ekf"))):
            ident = identification.fit_models(data, setup, h_est=h_ekf, use_cache=False, progress=False)
            net = ident.models["pinn"]
            runs[label] = net.history.adam_seconds + net.history.lbfgs_seconds
            vaf = evaluation.worst_vaf(identification.evaluate(ident, data), "pinn")
            print(f"{label} PINN, hold-out window, EKF estimates: {runs[label]:.1f} s (Adam {net.history.adam_seconds:.1f} s, "
                  f"L-BFGS {net.history.lbfgs_seconds:.1f} s, {net.history.lbfgs_iterations} iterations), worst VAF {vaf:.2f} %")
        print(f"collocation / Table II training time: {runs['collocation'] / runs['Table II']:.2f}")

    if args.full:
        setup = experiment.Setup(protocol="paper", filter="random_walk")
        ident = identification.fit_models(data, setup, h_est=h, use_cache=False, progress=False)
        net = ident.models["pinn"]
        total = net.history.adam_seconds + net.history.lbfgs_seconds
        n = (h.shape[0] - 1) // setup.stride
        print(f"book's PINN, full schedule on the whole record ({n:,} transitions of 0.2 s): {total:.1f} s "
              f"(Adam {net.history.adam_seconds:.1f} s, L-BFGS {net.history.lbfgs_seconds:.1f} s, "
              f"{net.history.lbfgs_iterations} iterations); {PAPER_TOTAL_S / total:.1f}x faster than the paper's code")
        accuracy(ident, data)
        low = replace(setup, pinn=replace(setup.pinn, precision="bfloat16"))
        ident = identification.fit_models(data, low, h_est=h, use_cache=False, progress=False)
        net = ident.models["pinn"]
        print(f"the same in bfloat16: {net.history.adam_seconds + net.history.lbfgs_seconds:.1f} s "
              f"(Adam {net.history.adam_seconds:.1f} s, L-BFGS {net.history.lbfgs_seconds:.1f} s, "
              f"{net.history.lbfgs_iterations} iterations)")
        accuracy(ident, data)


def accuracy(ident, data):
    """The PINN's Table III figure (one step on its training data) beside the paper's."""
    res = identification.evaluate(ident, data)["headline"]["pinn"]
    ours = [res[tank]["rmse"] for tank in ("h1", "h2", "h3", "h4")]
    paper = book_models.PAPER_TABLE_III["pinn"]["rmse"]
    print("  one-step RMSE on its training data [cm]: ours " + ", ".join(f"{x:.4f}" for x in ours)
          + "; paper " + ", ".join(f"{x:.4f}" for x in paper)
          + ("; at or below the paper on every tank" if all(np.less_equal(ours, paper)) else "; NOT below the paper"))


if __name__ == "__main__":
    main()
