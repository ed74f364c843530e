"""Speed of the NMPC and the closed loop (Section V-I's real-time factor).

For every controller of the book: the solver build time, the median and p99
time per solve, a breakdown of one real-time iteration from CasADi's own
timers, and the closed-loop real-time factor over the full 1500 s sinusoid
(every cost counted: estimator, solver, plant integration, logging).
Run with ``python benchmarks/nmpc_speed.py`` (one core is enough; do not run
it beside other heavy work).
"""

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from quadtank import closed_loop, dataset, identification, nmpc, references  # noqa: E402


def breakdown(mpc: nmpc.NMPC, h, u, ref, n=300):
    """Mean CasADi wall time per solve of each part of an RTI step [us]."""
    keys = ("t_wall_nlp_jac_fg", "t_wall_nlp_hess_l", "t_wall_QP")
    acc = dict.fromkeys(keys, 0.0)
    for _ in range(n):
        mpc.solve(h, u, ref)
        st = mpc._packed.stats()
        for k in keys:
            acc[k] += st.get(k, 0.0)
    return {k.replace("t_wall_", ""): 1e6 * v / n for k, v in acc.items()}


def main():
    data = dataset.generate()
    h_est = identification.estimate(data, "ekf")
    setup = identification.control_setup(data, h_est=h_est)
    fitted = identification.control_models(data, setup, h_est=h_est)
    h = np.array(data.h_true[50000])
    u = np.array([3.0, 3.0])
    ref = np.full((25, 2), 12.0)
    print(f"{'controller':17s} {'build s':>8s} {'median ms':>10s} {'p99 ms':>8s} {'RTF':>7s}  RTI breakdown [us]")
    for name in closed_loop.CONTROLLERS:
        t = time.perf_counter()
        ctrl = closed_loop.make_controller(name, fitted)
        build = time.perf_counter() - t
        res = closed_loop.run(ctrl, references.sinusoid, closed_loop.LoopConfig(), seed=0, progress=False)
        perf = closed_loop.performance(res)
        parts = breakdown(ctrl.mpc, h, u, ref) if name != "dpid" else {}
        cells = ", ".join(f"{k} {v:.0f}" for k, v in parts.items())
        print(f"{name:17s} {build:8.2f} {perf['solve_time_median_ms']:10.3f} {perf['solve_time_p99_ms']:8.3f} "
              f"{perf['rtf']:7.0f}  {cells}")


if __name__ == "__main__":
    main()
