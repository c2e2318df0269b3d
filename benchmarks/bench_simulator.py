"""Benchmark: the 200 s reusable-rocket mission (Experiment 3), both axes
moving, disturbances on, plant integrated with RK4 at 10 kHz (100 us, so
|lambda| dt < 0.3 for the 2840 rad/s current-loop pole), logged at 2 kHz.

Prints the wall time and the real-time ratio (target: >= 100x, i.e. under
2 s, on one core).  The kernel is compiled before timing (a one-off per
machine, cached).  Usage::

    python3 benchmarks/bench_simulator.py [--repeat 3] [--check]

``--check`` exits 1 if the best run misses the target.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sim_harness as sh
from sim_harness.sim import kernel
from sim_harness.sim.config import load_config
from sim_harness.sim.plant import build_plant

TARGET_RATIO = 100.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--check", action="store_true", help="exit 1 below the target ratio")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    kernel.load()
    build = time.perf_counter() - t0
    sh.simulate(experiment="mission", duration=1.0, axes=("pitch", "yaw"), progress=False)  # warm caches

    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        log = sh.simulate(experiment="mission", duration=args.duration, axes=("pitch", "yaw"), seed=1,
                          progress=False)
        walls.append(time.perf_counter() - t0)
    best, med = min(walls), statistics.median(walls)
    sim_s = log.meta["duration_s"]
    dt = build_plant(load_config()).timing.dt
    print(f"mission {sim_s:.0f} s, 2 axes, RK4 dt = {1e6 * dt:.0f} us, "
          f"{len(log)} log rows x {len(log.keys())} columns")
    print(f"kernel load/build: {build:.2f} s (one-off)")
    print(f"wall time: best {best:.3f} s, median {med:.3f} s over {args.repeat} runs")
    print(f"real-time ratio: best {sim_s / best:.0f}x, median {sim_s / med:.0f}x (target >= {TARGET_RATIO:.0f}x)")
    if args.check and sim_s / best < TARGET_RATIO:
        print("FAILED: below target", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
