"""Benchmark: sweep throughput against raw ``mujoco.batch`` stepping of the same cases; worker
start-up; Dask's overhead per case with batched tasks.

Run: ``python benchmarks/bench_sweep.py [--cases 256] [--repeats 3] [--duration 2.0]``;
``REHABTWIN_BENCH_10K=1`` adds 10 000 cases (one repeat: minutes on 2 cores).

For each number of cases N (a payload sweep of the coupled twin, 0-3 kg, with ``--controller``
along the article's ellipse at Ts = 0.02 s, sensing stages at their defaults), in the same run:

* sweep    what ``rehabtwin sweep`` does: :func:`experiments.execute.execute_chunks` on the
           batch backend (BatchedPlants of at most 256 twins, the one loop, metrics and safety
           per case) and every chunk's rows appended to a :class:`~experiments.store.ResultStore`
           in a temporary folder.  Specs, build and store included.
* raw      the best alternative: the physics alone with ``mujoco.batch``, built the cheapest way
           (the scene compiled once without textures, per case a model copy with its payload
           written and ``mj_setConst``), in chunks of the same size, replaying the voltages the
           sweep applied (one write of ``ctrl`` and ``step(nstep)`` per tick): no controller, no
           read-outs, no metrics, no store.  Build included.
* processes the same cases on the process backend (``--workers``, pool start included).

Throughput in cases/s and physics steps/s, each variant as a fraction of raw (raw wall / wall);
medians over ``--repeats`` (variants interleaved; 10 000 cases once).

Worker start-up: a fresh interpreter (``python -c``) until it can run a task (``import
experiments.execute``), and until its first case is done (a pdc case: the compiled kernels load
from numba's cache), medians of 5; beside it a fresh ``import mujoco`` (the floor).

Dask: a ``distributed.LocalCluster`` (1 worker, 1 thread, 127.0.0.1) runs the cases as batched
tasks; its overhead per case is ``(dask wall - batch backend wall on 1 thread) / cases``.
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import subprocess
import sys
import tempfile
import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from experiments.execute import BATCH_CHUNK, _split, execute, execute_chunks
from experiments.spec import RunSpec
from experiments.store import ResultStore
from twin.batch import _physics_spec
from twin.config import TwinConfig
from twin.kinematics import passive_angles
from twin.loop import steps_per_tick

TS = 0.02


def specs(n: int, duration: float, controller: str) -> list[RunSpec]:
    """A payload sweep of ``n`` cases (0 .. 3 kg) on the coupled twin."""
    return [
        RunSpec(
            plant="coupled",
            controller=controller,
            twin={"payload": {"mass": float(m)}},
            Ts=TS,
            duration=duration,
        )
        for m in np.linspace(0.0, 3.0, n)
    ]


def sweep(cases: list[RunSpec], **kw: object) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
    """(wall s, voltages per chunk (ticks, nsim, nj), q0 per chunk) of a sweep into a store."""
    volts, q0 = [], []
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(tmp)
        t0 = time.perf_counter()
        for results in execute_chunks(cases, **kw):
            bad = [r for r in results if r.status != "ok"]
            if bad:
                raise SystemExit(f"{len(bad)} cases not ok: {bad[0].reason}")
            store.add_many(results, [None] * len(results))
            if results[0].record is not None:
                volts.append(np.stack([r.record["voltage"] for r in results], axis=1))
                q0.append(np.stack([r.record["q"][0] for r in results]))
                for r in results:
                    r.record = None
        wall = time.perf_counter() - t0
    return wall, volts, q0


def raw(cases: list[RunSpec], volts: list[np.ndarray], q0: list[np.ndarray]) -> float:
    """Wall s of the physics of the same cases, built and stepped the cheapest raw way."""
    t0 = time.perf_counter()
    base = _physics_spec("coupled", TwinConfig()).compile()
    nstep = steps_per_tick(TS, base.opt.timestep)
    handle = base.body("handle").id
    m0 = float(base.body_mass[handle])
    scratch = mujoco.MjData(base)
    key = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_KEY, "home")
    qadr = [base.jnt_qposadr[base.joint(n).id] for n in ("q1", "q12")]
    pins = [base.jnt_qposadr[base.joint(n).id] for n in ("coupler_pin", "closing_pin")]
    act = [base.actuator(i).id for i in range(base.nu)]
    for part, v, q in zip(_split(cases, BATCH_CHUNK), volts, q0, strict=True):
        models = []
        for s in part:
            m = copy.copy(base)
            m.body_mass[handle] = m0 + s.twin["payload"]["mass"]
            mujoco.mj_setConst(m, scratch)
            models.append(m)
        b = mjbatch.Batch(base, nsim=len(part), nthread=0)
        b.set_models(models)
        b.reset(keyframe=key)
        qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
        qpos[:, qadr] = q
        qpos[:, pins] = passive_angles(q[:, 0], q[:, 1])  # the chain closed, as the twin starts
        b.forward()
        for vt in v:
            ctrl[:, act] = vt
            b.step(nstep=nstep)
    return time.perf_counter() - t0


def import_mujoco(repeats: int = 5) -> float:
    """s of a fresh interpreter running ``import mujoco`` (the floor of any worker)."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import mujoco"], check=True)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def worker_startup(repeats: int = 5) -> tuple[float, float]:
    """(s until a fresh interpreter can run a task, s until its first pdc case is done)."""
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    code = (
        "import time\n"
        "import experiments.execute as ex\n"
        "from experiments.spec import RunSpec\n"
        "ready = time.time()\n"
        "ex.run_task((False, [RunSpec(controller='pdc', duration=0.1)]))\n"
        "print(ready, time.time())\n"
    )
    ready, first = [], []
    for _ in range(repeats):
        t0 = time.time()  # wall clock: comparable with the child's
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env=env).stdout.split()  # fmt: skip
        ready.append(float(out[0]) - t0)
        first.append(float(out[1]) - t0)
    return statistics.median(ready), statistics.median(first)


def dask_overhead(n: int, duration: float, controller: str) -> tuple[float, float, float]:
    """(cluster start s, batch wall s on 1 thread, dask wall s) for ``n`` cases."""
    from distributed import Client, LocalCluster

    cases = specs(n, duration, controller)
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                           dashboard_address=None)  # fmt: skip
    client = Client(cluster)
    start = time.perf_counter() - t0
    try:
        list(execute(cases[:2], backend="dask", scheduler=client))  # worker imports once
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            list(execute(cases, backend="dask", scheduler=client, records=False))
            walls.append(time.perf_counter() - t0)
    finally:
        client.close()
        cluster.close()
    batch = []
    for _ in range(3):
        t0 = time.perf_counter()
        list(execute(cases, backend="batch", nthread=1, records=False))
        batch.append(time.perf_counter() - t0)
    return start, statistics.median(batch), statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, nargs="+", default=[256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=2.0, help="s per case (default 2)")
    parser.add_argument("--controller", default="pid", help="registry name (default pid)")
    parser.add_argument("--workers", type=int, default=None, help="process backend workers")
    parser.add_argument("--dask-cases", type=int, default=64)
    args = parser.parse_args()
    cases_list = list(args.cases)
    if os.environ.get("REHABTWIN_BENCH_10K") and 10000 not in cases_list:
        cases_list.append(10000)
    cpus = os.cpu_count() or 1
    ticks = round(args.duration / TS)
    nstep = steps_per_tick(TS, TwinConfig().physics.timestep)
    print(
        f"sweep throughput: coupled twin, {args.controller}, ellipse, {args.duration:g} s per case "
        f"({ticks} ticks at Ts = {TS} s), chunks of <= {BATCH_CHUNK}, {cpus} CPUs, builds and "
        "store included, medians"
    )
    sweep(specs(2, 0.1, args.controller), backend="batch")  # warm caches (kernels, TS model)
    for n in cases_list:
        cases = specs(n, args.duration, args.controller)
        reps = 1 if n > 1000 else args.repeats
        steps = n * ticks * nstep
        walls: dict[str, list[float]] = {"raw": [], "sweep": [], "processes": []}
        for rep in range(reps):  # interleaved, so a change of machine load hits all alike
            wall, volts, q0 = sweep(cases, backend="batch")
            walls["sweep"].append(wall)
            walls["raw"].append(raw(cases, volts, q0))
            if n <= 1000 and rep < max(1, reps - 1):
                walls["processes"].append(
                    sweep(cases, backend="processes", workers=args.workers, records=False)[0]
                )
        t_raw = statistics.median(walls["raw"])
        print(f"  {n} cases ({reps} repeats; processes {len(walls['processes'])}):")
        for name, key in (("raw mujoco.batch", "raw"), ("sweep, batch", "sweep"),
                          ("sweep, processes", "processes")):  # fmt: skip
            if not walls[key]:
                continue
            wall = statistics.median(walls[key])
            print(
                f"    {name:17s} {wall:8.3f} s  {n / wall:9.1f} cases/s  "
                f"{steps / wall / 1e6:7.3f} M steps/s  {t_raw / wall:6.1%} of raw"
            )
    ready, first = worker_startup()
    floor = import_mujoco()
    print(
        f"  worker start-up (fresh interpreter, medians of 5): ready to run a task {ready:.2f} s "
        f"(python -c 'import mujoco': {floor:.2f} s); first pdc case done {first:.2f} s"
    )
    if args.dask_cases:
        start, batch_wall, dask_wall = dask_overhead(args.dask_cases, 0.5, args.controller)
        n = args.dask_cases
        print(
            f"  Dask LocalCluster (1 worker x 1 thread, 127.0.0.1), {n} cases of 0.5 s as batched "
            f"tasks: cluster start {start:.2f} s; batch backend (1 thread) {batch_wall:.3f} s, "
            f"dask {dask_wall:.3f} s: overhead {(dask_wall - batch_wall) / n * 1e3:.1f} ms per case"
        )


if __name__ == "__main__":
    main()
