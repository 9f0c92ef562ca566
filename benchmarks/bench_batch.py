"""Benchmark: a payload sweep on batched twins (``mujoco.batch``) vs one twin after another.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--nsim 8] [--repeats 3]``.  Both variants run
the same loop, controller and physics (bit-identical results, see tests/test_batch.py); prints the
medians and the speed-up sequential / batched.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from controllers.pid import JointPID
from twin.batch import BatchedPlant
from twin.config import PayloadConfig, TwinConfig
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference

DURATION = 12.0
TS = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--nsim", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    configs = [TwinConfig(payload=PayloadConfig(mass=0.25 * i)) for i in range(args.nsim)]
    ref = EllipseReference()
    batched_plant = BatchedPlant("coupled", configs)
    plants = [MujocoPlant.from_scene("coupled", c) for c in configs]
    tb, tsq = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run_closed_loop(batched_plant, JointPID(Ts=TS), ref, duration=DURATION, Ts=TS)
        tb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for p in plants:
            run_closed_loop(p, JointPID(Ts=TS), ref, duration=DURATION, Ts=TS)
        tsq.append(time.perf_counter() - t0)
    b, s = statistics.median(tb), statistics.median(tsq)
    print(
        f"{args.nsim} coupled twins x {DURATION:.0f} s at Ts = {TS} s, {os.cpu_count()} CPUs, "
        f"{args.repeats} repeats (medians)"
    )
    print(f"  sequential (one MujocoPlant after another): {s:7.3f} s")
    print(f"  batched (mujoco.batch, one loop)          : {b:7.3f} s")
    print(f"  speed-up sequential / batched             : {s / b:5.2f}x")


if __name__ == "__main__":
    main()
