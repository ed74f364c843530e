"""The book's controllers on the simulated rig over OPC UA: accuracy against the simulator, deadlines, speed-up.

For the DPID, the bilinear Koopman NMPC and the PINN NMPC (paper-scale
models, built or read from the cache first): the steps scenario for 300
rig seconds on ``quadtank rig serve`` (a subprocess on 127.0.0.1, seed 0)
at each speed-up (:class:`quadtank.rig.local.LocalRig`) of ``--speeds`` in turn, beside the simulated run of the
same seed. It prints the RMSE of both, their ratio, the deadline misses and
the latency percentiles; per controller, it stops at the first speed-up
with a missed deadline and names the highest one without.

Run with ``python benchmarks/rig_speed.py [--names ...] [--speeds 20 40 ...]``
on an otherwise idle machine.
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("TQDM_DISABLE", "1")

from quadtank import controllers, nmpc  # noqa: E402
from quadtank.controllers import pid  # noqa: E402
from quadtank.core import scales  # noqa: E402
from quadtank.data import references  # noqa: E402
from quadtank.loop import results, simulator  # noqa: E402
from quadtank.plant import MINIMUM_PHASE  # noqa: E402
from quadtank.rig import client, local, server  # noqa: E402
from quadtank.studies import book_models  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--names", nargs="+", default=["dpid", "bilinear_koopman", "pinn"])
    parser.add_argument("--speeds", nargs="+", type=float, default=[20, 40, 80, 160, 320])
    parser.add_argument("--duration", type=float, default=300.0, help="rig seconds per run (default 300)")
    args = parser.parse_args()
    needed = [n for n in args.names if controllers.REGISTRY[n].needs_model]
    fitted = None
    if needed:
        data = book_models.control_data(MINIMUM_PHASE, scales.PAPER)
        fitted = book_models.control_models(data, scale=scales.PAPER, names=needed, progress=None)
    loop = simulator.LoopConfig(duration=args.duration)
    print(f"{'controller':>17} {'speed':>6} {'rmse rig':>9} {'rmse sim':>9} {'ratio':>6} {'misses':>7} "
          f"{'p50 ms':>7} {'p99 ms':>7} {'max ms':>7}")
    for name in args.names:
        def make(name=name):
            return controllers.make_controller(name, fitted, nmpc.NMPCConfig(), loop.dt,
                                               gains=pid.book_gains(MINIMUM_PHASE))

        sim = results.performance(simulator.run(make(), references.scenario("steps"), loop, seed=0,
                                                scenario="steps", progress=False))
        best = None
        for speed in args.speeds:
            with local.LocalRig(server.RigSettings(speed=speed, seed=0)) as rig:
                start = time.perf_counter()
                done = client.run(make(), references.scenario("steps"), loop, client.RigConfig(rig.url, speed=speed),
                                  seed=0, scenario="steps", progress=False)
                wall = time.perf_counter() - start
            perf, timing = results.performance(done.result), done.summary()
            print(f"{name:>17} {speed:>6g} {perf['rmse']:>9.4f} {sim['rmse']:>9.4f} "
                  f"{perf['rmse'] / sim['rmse']:>6.3f} {timing['deadline_misses']:>7d} "
                  f"{timing['latency_p50_ms']:>7.2f} {timing['latency_p99_ms']:>7.2f} "
                  f"{timing['latency_max_ms']:>7.2f}  ({wall:.0f} s)", flush=True)
            if timing["deadline_misses"]:
                break
            best = speed
        print(f"{name}: highest speed-up without a missed deadline: {best if best is not None else 'none of those tried'}",
              flush=True)


if __name__ == "__main__":
    main()
