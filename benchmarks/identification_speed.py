"""Speed of identification: Koopman fits and PINN training (issue: identification).

Run with ``python benchmarks/identification_speed.py [--full]``. Prints:

- the bilinear and linear Koopman fit times on the whole 5000 s record
  (all 99,997 transitions at the 0.2 s period);
- the PINN's full-batch Adam and L-BFGS cost per iteration on 100,000
  samples, the size the paper's code trains on (its own figure on a 2-core
  machine like this one: about 0.19 s per Adam epoch, 25 minutes for
  4000 + 4000 iterations);
- with ``--full``, the complete Adam + L-BFGS schedule of Table II on the
  hold-out training window, as the book trains it.
"""

import argparse
import time

import numpy as np
import torch

from quadtank import dataset, estimation, identification, koopman, pinn

PAPER_EPOCH_S = 0.19  # the paper's code, full-batch Adam epoch on 100k samples, 2 cores [s]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also time the full 4000 + 4000 schedule")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    data = dataset.generate()
    h = estimation.random_walk_filter(data.h)

    cfg = identification.KoopmanConfig()
    d = cfg.dictionary(h)
    for name, fit in (("bilinear", koopman.fit_bilinear), ("linear", koopman.fit_linear)):
        times = []
        for _ in range(3):
            t = time.perf_counter()
            fit(h, data.v[:-1], d, cfg.alpha, dt=data.dt, stride=4)
            times.append(time.perf_counter() - t)
        print(f"{name} Koopman fit, whole record (n_obs={d.size}): {min(times):.2f} s")

    # PINN cost per iteration on 100k samples: the paper's data size. Train on the
    # 0.05 s grid (stride 1) so that the whole record gives 100,000 transitions.
    epochs, iters = 30, 20
    config = pinn.PINNConfig(adam_epochs=epochs, lbfgs_iterations=iters)
    model = pinn.train(h, data.v[:-1], data.dt, 1, config, progress=False)
    adam = model.history.adam_seconds / epochs
    evals = len(model.history.lbfgs["total"])
    lbfgs = model.history.lbfgs_seconds / max(1, evals)
    print(f"PINN on {h.shape[0] - 1:,} samples: {1e3 * adam:.1f} ms per Adam epoch "
          f"({PAPER_EPOCH_S / adam:.1f}x faster than the paper's code), {1e3 * lbfgs:.1f} ms per L-BFGS evaluation")
    est = 4000 * adam + 4000 * 1.1 * lbfgs
    print(f"  projected 4000 Adam + 4000 L-BFGS on 100k samples: {est / 60:.1f} min "
          f"(paper's code: about {2 * 4000 * PAPER_EPOCH_S / 60:.0f} min)")

    if args.full:
        setup = identification.Setup(protocol="holdout", filter="random_walk")
        stop = int(np.argmin(np.abs(data.t - data.split))) + 1
        t = time.perf_counter()
        full = pinn.train(h[:stop], data.v[: stop - 1], data.dt, setup.stride, setup.pinn, progress=False)
        total = time.perf_counter() - t
        n = (stop - 1) // setup.stride
        print(f"full schedule on the hold-out window ({n:,} transitions of 0.2 s): {total:.1f} s "
              f"(Adam {full.history.adam_seconds:.1f} s, L-BFGS {full.history.lbfgs_seconds:.1f} s, "
              f"{full.history.lbfgs_iterations} iterations)")


if __name__ == "__main__":
    main()
