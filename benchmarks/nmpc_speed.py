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

import optuna  # noqa: E402

from quadtank import controllers, dataset, identification, nmpc, pipeline, references, results, simulator  # noqa: E402

optuna.logging.set_verbosity(optuna.logging.WARNING)


class _Recording(controllers.NMPCController):
    """An NMPC controller that adds up CasADi's own timers after every solve."""

    KEYS = ("t_wall_nlp_jac_fg", "t_wall_nlp_hess_l", "t_wall_QP")

    def __init__(self, mpc):
        super().__init__(mpc)
        self.acc = dict.fromkeys(self.KEYS, 0.0)
        self.n = 0

    def control(self, h, u_prev, r_window):
        d = super().control(h, u_prev, r_window)
        st = self.mpc._packed.stats()
        for k in self.KEYS:
            self.acc[k] += st.get(k, 0.0)
        self.n += 1
        return d


def breakdown(mpc: nmpc.NMPC, duration=300.0):
    """Mean CasADi wall time per closed-loop sample of each part of an RTI step [us] (sinusoid)."""
    ctrl = _Recording(mpc)
    simulator.run(ctrl, references.sinusoid, simulator.LoopConfig(duration=duration), seed=1, progress=False)
    return {k.replace("t_wall_", ""): 1e6 * v / ctrl.n for k, v in ctrl.acc.items()}


def main():
    data = dataset.generate()
    h_est = identification.estimate(data, "ekf")
    setup = pipeline.control_setup(data, h_est=h_est)
    fitted = pipeline.control_models(data, setup, h_est=h_est)
    print(f"{'controller':17s} {'build s':>8s} {'median ms':>10s} {'p99 ms':>8s} {'RTF':>7s}  RTI breakdown [us]")
    for name in controllers.CONTROLLER_NAMES:
        t = time.perf_counter()
        ctrl = controllers.make_controller(name, fitted)
        build = time.perf_counter() - t
        res = simulator.run(ctrl, references.sinusoid, simulator.LoopConfig(), seed=0, progress=False)
        perf = results.performance(res)
        parts = breakdown(ctrl.mpc) if controllers.REGISTRY[name].needs_model else {}
        cells = ", ".join(f"{k} {v:.0f}" for k, v in parts.items())
        print(f"{name:17s} {build:8.2f} {perf['solve_time_median_ms']:10.3f} {perf['solve_time_p99_ms']:8.3f} "
              f"{perf['rtf']:7.0f}  {cells}")


if __name__ == "__main__":
    main()
