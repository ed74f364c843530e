"""Speed of the plant simulator and the Kalman filters on the Section V-B record.

Prints wall-clock figures; run with ``python benchmarks/plant_speed.py``.
"""

import time

import numpy as np

from quadtank import estimation, plant
from quadtank.data import dataset


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main():
    cfg = dataset.ExcitationConfig()
    data = dataset.generate(cfg)
    n = data.t.size - 1
    sim_s, _ = best_of(lambda: plant.simulate(cfg.h0, data.v[:-1], cfg.dt))
    print(f"simulate: {n} ZOH steps of {cfg.dt} s in {sim_s:.3f} s "
          f"({1e6 * sim_s / n:.2f} us/step, real-time factor {cfg.duration / sim_s:,.0f})")
    F = plant.step_function(dt=0.2)
    h, v = np.array(plant.P_MINUS.h), np.array(plant.P_MINUS.v)
    k = 20000
    t = time.perf_counter()
    for _ in range(k):
        h = np.array(F(h, v)).ravel()
    step_s = (time.perf_counter() - t) / k
    print(f"step_function(dt=0.2) called from Python: {1e6 * step_s:.1f} us/step")
    rw_s, _ = best_of(lambda: estimation.random_walk_filter(data.h), repeat=1)
    print(f"random_walk_filter over {n + 1} samples: {rw_s:.2f} s ({1e6 * rw_s / (n + 1):.1f} us/sample)")
    ekf_s, _ = best_of(lambda: estimation.ekf_filter(data.h, data.v_cmd, data.dt), repeat=1)
    print(f"ekf_filter over {n + 1} samples: {ekf_s:.2f} s ({1e6 * ekf_s / (n + 1):.1f} us/sample)")


if __name__ == "__main__":
    main()
