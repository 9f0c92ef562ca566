"""Benchmark: 60 s coupled closed-loop run vs raw ``mj_step`` for the same number of steps.

Run: ``.venv/bin/python benchmarks/bench_loop.py [--repeats 5]``.  Prints the median wall time of
each variant and the ratio loop / raw (aim <= 1.3x).  All are measured in this process, on the
same compiled model, interleaved, so machine noise affects them alike.  ``run_closed_loop`` drives
the :class:`twin.loop.ClosedLoop` stepper; the stepper driven by hand (``step()`` per tick, which
also returns the tick's values, as the live viewer does) is timed too.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from controllers.pid import JointPID
from twin.loop import ClosedLoop, run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference

DURATION = 60.0
TS = 0.05


def bench_loop(plant: MujocoPlant) -> tuple[float, np.ndarray, np.ndarray]:
    t0 = time.perf_counter()
    rec = run_closed_loop(plant, JointPID(Ts=TS), EllipseReference(), duration=DURATION, Ts=TS)
    return time.perf_counter() - t0, rec["voltage"], rec["q"][0]


def bench_stepper(plant: MujocoPlant) -> float:
    loop = ClosedLoop(plant, JointPID(Ts=TS), EllipseReference(), Ts=TS, duration=DURATION)
    t0 = time.perf_counter()
    loop.reset()
    while not loop.done:
        loop.step()
    loop.record()
    return time.perf_counter() - t0


def _start(plant: MujocoPlant, q0: np.ndarray) -> None:
    plant.reset(q0)


def bench_raw_single(plant: MujocoPlant, volts: np.ndarray, q0: np.ndarray, per_tick: int) -> float:
    """The same physics: replay the loop's voltages, one ``mj_step`` call per physics step."""
    m, d = plant.model, plant.data
    _start(plant, q0)
    t0 = time.perf_counter()
    for v in volts:
        d.ctrl[:] = v
        for _ in range(per_tick):
            mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def bench_raw_batched(
    plant: MujocoPlant, volts: np.ndarray, q0: np.ndarray, per_tick: int
) -> float:
    """The same physics with ``mj_step(m, d, per_tick)`` per tick and nothing else."""
    m, d = plant.model, plant.data
    _start(plant, q0)
    t0 = time.perf_counter()
    for v in volts:
        d.ctrl[:] = v
        mujoco.mj_step(m, d, per_tick)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    plant = MujocoPlant.from_scene("coupled")
    per_tick = round(TS / plant.timestep)
    nsteps = round(DURATION / TS) * per_tick
    loop, stepper, single, batched = [], [], [], []
    for _ in range(args.repeats):
        elapsed, volts, q0 = bench_loop(plant)
        loop.append(elapsed)
        stepper.append(bench_stepper(plant))
        single.append(bench_raw_single(plant, volts, q0, per_tick))
        batched.append(bench_raw_batched(plant, volts, q0, per_tick))
    ml, mst, ms, mb = (statistics.median(x) for x in (loop, stepper, single, batched))
    print(
        f"coupled twin, {DURATION:.0f} s at Ts = {TS} s, {nsteps} physics steps, "
        f"{args.repeats} repeats (medians)"
    )
    print(f"  run_closed_loop (PID, ellipse) : {ml:8.3f} s  ({nsteps / ml / 1e3:7.1f} k steps/s)")
    print(f"  ClosedLoop.step() by hand      : {mst:8.3f} s  ratio stepper/raw = {mst / mb:5.2f}x")
    print(f"  raw mj_step, Python loop       : {ms:8.3f} s  ratio loop/raw = {ml / ms:5.2f}x")
    print(
        f"  raw mj_step(m, d, {per_tick}) per tick : {mb:8.3f} s  ratio loop/raw = {ml / mb:5.2f}x"
    )
    print(f"  real-time factor of the loop   : {DURATION / ml:6.1f}x")


if __name__ == "__main__":
    main()
