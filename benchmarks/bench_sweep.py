"""Benchmark: sweep throughput of the executor's backends against raw ``mujoco.batch`` stepping.

Run: ``python benchmarks/bench_sweep.py [--cases 8 256] [--repeats 3] [--duration 1.0]``.

For each number of cases N (default 8 and 256: a payload sweep of the coupled twin with the strong
PID ``pid`` along the article's ellipse, N different payloads), in the same run:

* raw      the best alternative: ``mujoco.batch.Batch`` of the same compiled coupled model with N
           robots, stepped ``steps_per_tick`` physics steps per control tick with a control
           write per tick (no controller, no read-outs, no metrics): the cost of the physics
           alone.  Build included (MJCF parse + config + compile + Batch).
* batch    ``execute(specs, backend="batch")``: one BatchedPlant for the N twins, the strong PID,
           the one loop, split records, metrics and the safety monitor per case.  Build included.
* processes ``execute(specs, backend="processes")``: a spawned process pool (one per CPU); each
           worker runs chunks of the batch group as batched plants on one C thread.  Pool start
           (spawn, imports) included.

Throughput is given in cases/s and in physics steps/s (N x ticks x steps per tick / wall), and
each backend as a fraction of raw (cases/s ratio).  Medians over ``--repeats``, the variants
interleaved (the process backend and N = 256 are run fewer times to stay inside ~2 minutes; the
line says how many).

Dask: overhead per case of a ``distributed.LocalCluster`` (1 worker, 1 thread, 127.0.0.1) over
running the same cases inline, ``(dask wall - inline wall) / cases``; the cluster start is
reported separately.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from experiments.execute import execute
from experiments.spec import RunSpec
from models import scene_path
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import steps_per_tick

TS = ARTICLE_TS_ASSUMED_S  # the article's control period (0.02 s)


def specs(n: int, duration: float) -> list[RunSpec]:
    """A payload sweep of ``n`` cases (0 .. 3 kg) on the coupled twin with ``pid``."""
    masses = np.linspace(0.0, 3.0, n)
    return [
        RunSpec(
            plant="coupled",
            controller="pid",
            twin={"payload": {"mass": float(m)}},
            Ts=TS,
            duration=duration,
        )
        for m in masses
    ]


def raw(n: int, duration: float, nthread: int) -> int:
    """Build and step ``n`` robots of the coupled model; returns the physics steps taken."""
    spec = mujoco.MjSpec.from_file(str(scene_path("coupled")))
    TwinConfig().apply(spec)
    model = spec.compile()
    nstep = steps_per_tick(TS, model.opt.timestep)
    b = mjbatch.Batch(model, nsim=n, nthread=nthread)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    b.reset(keyframe=key)
    ctrl = b.bind("ctrl")
    ticks = round(duration / TS)
    volts = np.zeros((n, model.nu))
    for k in range(ticks):
        volts[:] = 0.5 * np.sin(0.1 * k)
        ctrl[:] = volts
        b.step(nstep=nstep)
    return n * ticks * nstep


def timed(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def run_backend(cases: list[RunSpec], backend: str, **kw: object) -> None:
    """Run every case; fail loudly if any is not ok."""
    results = list(execute(cases, backend=backend, **kw))
    bad = [r for r in results if r.status != "ok"]
    if len(results) != len(cases) or bad:
        raise SystemExit(f"{backend}: {len(bad)} cases not ok: {bad[0].reason if bad else ''}")


def dask_overhead(n: int, duration: float) -> tuple[float, float, float, float]:
    """(cluster start s, inline wall s, dask wall s, overhead per case s)."""
    from distributed import Client, LocalCluster

    cases = specs(n, duration)
    t0 = time.perf_counter()
    cluster = LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    )
    client = Client(cluster)
    start = time.perf_counter() - t0
    try:
        run_backend(cases[:1], "dask", scheduler=client)  # workers import the package once
        dask_wall = timed(lambda: run_backend(cases, "dask", scheduler=client), 3)
    finally:
        client.close()
        cluster.close()
    inline_wall = timed(lambda: run_backend(cases, "inline"), 3)
    return start, inline_wall, dask_wall, (dask_wall - inline_wall) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, nargs="+", default=[8, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=1.0, help="s per case")
    parser.add_argument("--nthread", type=int, default=0, help="0: one per CPU")
    parser.add_argument("--dask-cases", type=int, default=16)
    args = parser.parse_args()
    cpus = os.cpu_count() or 1
    nthread = args.nthread or cpus
    ticks = round(args.duration / TS)
    print(
        f"sweep throughput: coupled twin, pid (strong PID), ellipse, {args.duration:g} s per case "
        f"({ticks} ticks at Ts = {TS} s), {cpus} CPUs, builds included, medians"
    )
    run_backend(specs(2, 0.1), "batch")  # warm caches (TS model, imports)
    for n in args.cases:
        cases = specs(n, args.duration)
        reps = args.repeats if n <= 32 else max(1, args.repeats - 1)
        steps = n * ticks * steps_per_tick(TS, TwinConfig().physics.timestep)
        walls: dict[str, list[float]] = {"raw": [], "batch": [], "processes": []}
        for rep in range(reps):  # interleaved, so a change of machine load hits all alike
            walls["raw"].append(timed(lambda n=n: raw(n, args.duration, nthread), 1))
            walls["batch"].append(
                timed(lambda c=cases: run_backend(c, "batch", nthread=nthread), 1)
            )
            if rep < max(1, reps - 1):
                walls["processes"].append(timed(lambda c=cases: run_backend(c, "processes"), 1))
        t_raw = statistics.median(walls["raw"])
        print(f"  {n} cases ({reps} repeats; processes {len(walls['processes'])}):")
        for name, key in (
            ("raw mujoco.batch", "raw"),
            ("batch backend", "batch"),
            ("process backend", "processes"),
        ):
            wall = statistics.median(walls[key])
            print(
                f"    {name:17s} {wall:8.3f} s  {n / wall:9.1f} cases/s  "
                f"{steps / wall / 1e6:7.3f} M steps/s  {t_raw / wall:6.1%} of raw"
            )
    if args.dask_cases:
        start, inline_wall, dask_wall, per_case = dask_overhead(args.dask_cases, 0.5)
        print(
            f"  Dask LocalCluster (1 worker x 1 thread, 127.0.0.1), {args.dask_cases} cases of "
            f"0.5 s: cluster start {start:.2f} s; inline {inline_wall:.3f} s, dask "
            f"{dask_wall:.3f} s: overhead {per_case * 1e3:.1f} ms per case"
        )


if __name__ == "__main__":
    main()
