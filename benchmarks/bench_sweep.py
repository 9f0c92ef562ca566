"""Benchmark: sweep throughput against raw ``mujoco.batch`` stepping of the same cases; worker
start-up; Dask's overhead per case with batched tasks.

Run: ``python benchmarks/bench_sweep.py [--cases 256] [--repeats 3] [--duration 12.566]``
(default duration: ``rehabtwin sweep``'s case, two laps of the ellipse);
``REHABTWIN_BENCH_10K=1`` adds 10 000 cases (one repeat: minutes on 2 cores).

For each number of cases N (a payload sweep of the coupled twin, 0-3 kg, with ``--controller``
along the article's ellipse at Ts = 0.025 s, sensing stages at their defaults), in the same run:

* sweep    what ``rehabtwin sweep`` does: :func:`experiments.execute.execute_chunks` on the
           batch backend (BatchedPlants of at most 256 twins, the one loop, metrics and safety
           per case) and every chunk's rows appended to a :class:`~experiments.store.ResultStore`
           in a temporary folder.  Build and store included (10 000 cases: the specs too, built
           one at a time as the sweep takes them, as ``rehabtwin sweep`` builds its cases; the
           peak resident memory is printed).
* raw      the best alternative: the physics alone with ``mujoco.batch``, built the cheapest way
           (the scene compiled once without textures, per case a model copy with its payload
           written and ``mj_setConst``), in full chunks of 256 (the sweep's first chunks of a
           group is smaller, :data:`experiments.execute.FIRST_CHUNK`; 10 000 cases: in
           the sweep's own chunks, interleaved; a persistent ``Batch``, as the sweep's, the
           cheaper kind here), replaying the sweep's physics: the voltages
           it applied, each tick's new command latched at the substep its computation delay
           ends, twin by twin (``step`` up to each distinct latch substep, ``ctrl`` written,
           ``step`` on: what any ``mujoco.batch`` replay of this physics must do); no
           controller, no read-outs, no metrics, no store.  Build included.  Checked: the replay
           reproduces the sweep's recorded joint angles bit for bit at every tick.  Printed
           beside it, ``tick-start V``: one ``step(nstep)`` per tick with the tick's first
           voltage (the same number of steps, not the same trajectory: what the delayed latch
           costs the stepping).
* processes the same cases on the process backend (``--workers``, pool start included).

Throughput in cases/s and physics steps/s, each variant as a fraction of raw (raw wall / wall);
medians over ``--repeats`` (variants interleaved; 10 000 cases once, the raw replay of each chunk
right after the sweep's chunk, so a change of the machine's load hits both alike); with several
repeats also the paired ratio: the median over repeats of raw / sweep, each pair run back to back
in alternating order (the host's speed drifts between minutes: the pairs see the same host).

``--mc N`` (``rehabtwin sweep --preset robustness --mc N``'s cases: N drawn twins x pid, pdc,
two ellipse laps, every drawn value different per twin, sensing and delay included): the batch
backend against the physics floor, the raw ``mujoco.batch`` replay of the same twins' models (as
``BatchedPlant`` builds them) and of the sweep's physics (its voltages, latched at each twin's
delay substep; checked bit for bit against the recorded angles).  Printed per case: wall and
CPU (all threads, less sensitive to a shared machine) ms, and the extrapolation to the preset's
10 000 draws x 2 controllers on this machine's CPUs from the CPU time (cases x CPU per case /
CPUs: perfect use of every core).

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
from collections.abc import Iterable, Iterator
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from experiments.cli import DEFAULT_DURATION_S
from experiments.execute import BATCH_CHUNK, execute, execute_chunks
from experiments.spec import RunSpec
from experiments.store import ResultStore
from twin.batch import physics_spec
from twin.config import TwinConfig
from twin.kinematics import passive_angles
from twin.loop import steps_per_tick

TS = 0.025  # twin.constants.ARTICLE_TS_ASSUMED_S (the shipped gains hold only there)
DT = TwinConfig().physics.timestep  # the cases' physics step (the default twin)

#: CPU s (this process, all threads) of the last :func:`sweep` and :func:`raw` calls.
SWEEP_CPU = [0.0]
RAW_CPU = [0.0]
#: The joint angles (rad) the last :func:`sweep` recorded per chunk, (ticks, nsim, n_joints),
#: and whether the last :func:`raw` replay reproduced them bit for bit at every tick.
QREC: list[np.ndarray] = []
RAW_SAME = [True]


def latch_substeps(part: list[RunSpec], ticks: int, nstep: int, timestep: float) -> Any:
    """(ticks, nsim) physics substeps at which each twin's new command latches: the sweep's
    own :class:`twin.sensing.ComputeDelay` stage of these specs, drawn from their seeds (None
    when they have no computation delay: each command latches at the tick)."""
    from types import SimpleNamespace

    from experiments.assemble import tick_stages
    from twin.sensing import ComputeDelay

    for stage in tick_stages(part):
        if isinstance(stage, ComputeDelay):
            view = SimpleNamespace(
                plant=SimpleNamespace(timestep=timestep), nstep=nstep, n=ticks, Ts=part[0].Ts
            )
            stage.reset(view)
            return stage.latch_substeps
    return None


def replay(
    b: Any, act: Any, qadr: Any, v: np.ndarray, latch: Any, nstep: int, same: bool
) -> np.ndarray:
    """Step the batch ``b`` through the voltages ``v`` (ticks, nsim, n_motors) the sweep
    recorded at each tick's start; returns the joint angles at each tick's start.

    ``same`` (and ``latch`` given): the same physics as the sweep's, the command computed at
    tick ``k`` latched at its substep ``latch[k]`` (the voltage recorded at ``k + 1``), twin by
    twin, as the sweep's delay stage does (``mujoco.batch`` steps every twin alike, so the tick is
    cut at each distinct latch substep); else one ``step(nstep)`` per tick with the tick-start
    voltage (no delayed latch: the same number of steps, not the same trajectory)."""
    qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
    q = np.empty((len(v), *qpos[:, qadr].shape))
    cols = np.asarray(act)
    for k, vt in enumerate(v):
        q[k] = qpos[:, qadr]
        ctrl[:, cols] = vt
        if not same or latch is None or k + 1 == len(v):
            b.step(nstep=nstep)
            continue
        done = 0
        for j in np.unique(latch[k]):
            if j > done:
                b.step(nstep=int(j) - done)
                done = int(j)
            rows = np.flatnonzero(latch[k] == j)
            ctrl[np.ix_(rows, cols)] = v[k + 1][rows]
        b.step(nstep=nstep - done)
    return q


def specs(n: int, duration: float, controller: str) -> list[RunSpec]:
    """A payload sweep of ``n`` cases (0 .. 3 kg) on the coupled twin."""
    return list(iter_specs(n, duration, controller))


def iter_specs(n: int, duration: float, controller: str) -> Iterator[RunSpec]:
    """The specs of :func:`specs`, built one at a time as the sweep takes them (as ``rehabtwin
    sweep`` builds its cases: none is held beyond the chunks in flight)."""
    for m in np.linspace(0.0, 3.0, n):
        yield RunSpec(
            plant="coupled",
            controller=controller,
            twin={"payload": {"mass": float(m)}},
            Ts=TS,
            duration=duration,
        )


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MB: ``getrusage``'s KiB / 1000, the unit of
    ``/usr/bin/time -f %M`` / 1000 that the docs quote."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1000


def sweep(
    cases: Iterable[RunSpec], *, on_chunk: Any = None, **kw: object
) -> tuple[float, list[list[RunSpec]], list[np.ndarray], list[np.ndarray]]:
    """(wall s, specs per chunk, voltages per chunk (ticks, nsim, nj), q0 per chunk) of a sweep
    into a store (the chunks as the sweep cut them: a small first one, then full ones).

    ``on_chunk(specs, volts, q0, wall, cpu)``, if given, runs after each chunk is stored (the raw
    replay of that chunk, interleaved; ``wall`` and ``cpu``: the sweep's so far, s) and its time
    is not counted in the sweep's wall (nor in :data:`SWEEP_CPU`, the sweep's CPU s, all threads).
    """
    parts: list[list[RunSpec]] = []
    volts, q0 = [], []
    QREC.clear()
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(tmp)
        t0, c0 = time.perf_counter(), time.process_time()
        excluded = excluded_cpu = 0.0
        for results in execute_chunks(cases, **kw):
            bad = [r for r in results if r.status != "ok"]
            if bad:
                raise SystemExit(f"{len(bad)} cases not ok: {bad[0].reason}")
            store.add_many(results, [None] * len(results))
            if results[0].record is not None:
                parts.append([r.spec for r in results])
                volts.append(np.stack([r.record["voltage"] for r in results], axis=1))
                q0.append(np.stack([r.record["q"][0] for r in results]))
                QREC.append(np.stack([r.record["q"] for r in results], axis=1))
                for r in results:
                    r.record = None
                if on_chunk is not None:
                    t1, c1 = time.perf_counter(), time.process_time()
                    so_far = (t1 - t0 - excluded, c1 - c0 - excluded_cpu)
                    on_chunk(parts.pop(), volts.pop(), q0.pop(), *so_far)
                    QREC.pop()
                    excluded += time.perf_counter() - t1
                    excluded_cpu += time.process_time() - c1
        wall = time.perf_counter() - t0 - excluded
        SWEEP_CPU[0] = time.process_time() - c0 - excluded_cpu
    return wall, parts, volts, q0


def raw(
    parts: list[list[RunSpec]],
    volts: list[np.ndarray],
    q0: list[np.ndarray],
    base: mujoco.MjModel | None = None,
    rechunk: bool = False,
    same: bool = True,
    qrec: list[np.ndarray] | None = None,
) -> float:
    """Wall s of the physics of the same cases, built and stepped the cheapest raw way (the
    scene compiled here, or ``base``: compiled once before, as the sweep's template is), in
    the sweep's chunks (``parts``), or with ``rechunk`` in full chunks of ``BATCH_CHUNK`` (the
    best alternative: no small first chunks).  ``same``: the same physics, each command
    latched at the sweep's substep (:func:`replay`); ``qrec`` (the sweep's recorded angles per
    chunk): :data:`RAW_SAME` says whether the replay reproduced them bit for bit."""
    if rechunk:
        flat = [s for part in parts for s in part]
        v_all, q_all = np.concatenate(volts, axis=1), np.concatenate(q0)
        cuts = range(0, len(flat), BATCH_CHUNK)
        parts = [flat[i : i + BATCH_CHUNK] for i in cuts]
        volts = [v_all[:, i : i + BATCH_CHUNK] for i in cuts]
        q0 = [q_all[i : i + BATCH_CHUNK] for i in cuts]
        if qrec is not None:
            qr_all = np.concatenate(qrec, axis=1)
            qrec = [qr_all[:, i : i + BATCH_CHUNK] for i in cuts]
    latches = [
        latch_substeps(part, len(v), steps_per_tick(TS, DT), DT)
        for part, v in zip(parts, volts, strict=True)
    ]
    replayed = []
    t0, c0 = time.perf_counter(), time.process_time()
    if base is None:
        base = physics_spec("coupled", TwinConfig()).compile()
    nstep = steps_per_tick(TS, base.opt.timestep)
    handle = base.body("handle").id
    m0 = float(base.body_mass[handle])
    scratch = mujoco.MjData(base)
    key = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_KEY, "home")
    qadr = [base.jnt_qposadr[base.joint(n).id] for n in ("q1", "q12")]
    pins = [base.jnt_qposadr[base.joint(n).id] for n in ("coupler_pin", "closing_pin")]
    act = [base.actuator(i).id for i in range(base.nu)]
    for part, v, q, latch in zip(parts, volts, q0, latches, strict=True):
        models = []
        for s in part:
            m = copy.copy(base)
            m.body_mass[handle] = m0 + s.twin["payload"]["mass"]
            mujoco.mj_setConst(m, scratch)
            models.append(m)
        b = mjbatch.Batch(base, nsim=len(part), nthread=0, persistent=True)
        b.set_models(models)
        b.reset(keyframe=key)
        qpos = b.bind("qpos")
        qpos[:, qadr] = q
        qpos[:, pins] = passive_angles(q[:, 0], q[:, 1])  # the chain closed, as the twin starts
        b.forward()
        replayed.append(replay(b, act, qadr, v, latch, nstep, same))
    RAW_CPU[0] = time.process_time() - c0
    wall = time.perf_counter() - t0
    if qrec is not None:
        RAW_SAME[0] = all(np.array_equal(a, r) for a, r in zip(replayed, qrec, strict=True))
    return wall


def mc_cases(n: int) -> list[RunSpec]:
    """The specs of ``rehabtwin sweep --preset robustness --mc n`` (in the sweep's order)."""
    from experiments.cli import build_parser
    from experiments.cmd_sweep import definition_from_args

    args = build_parser("sweep").parse_args(
        ["sweep", "--preset", "robustness", "--mc", str(n), "--out", "unused"]
    )
    definition, _ = definition_from_args(args)
    return [spec for _, spec in definition.cases()]


def mc_floor(n: int) -> dict[str, float]:
    """Wall and CPU s of the batch backend and of the raw replay of ``n`` robustness draws."""
    from experiments.assemble import build_plant

    for _ in execute_chunks(mc_cases(2), backend="batch", records=False):
        pass  # warm: the template compiled once and its transfer verified, as in a long sweep
    t0, c0 = time.perf_counter(), time.process_time()
    cases = mc_cases(n)
    t_specs, c_specs = time.perf_counter() - t0, time.process_time() - c0
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(tmp)
        t0, c0 = time.perf_counter(), time.process_time()
        for results in execute_chunks(cases, backend="batch"):
            store.add_many(results, [None] * len(results))
            runs.append(
                (
                    [r.spec for r in results],
                    np.stack([r.record["voltage"] for r in results], axis=1),
                    np.stack([r.record["q"] for r in results], axis=1),
                )
            )
            for r in results:
                r.record = None
        t_sweep, c_sweep = time.perf_counter() - t0, time.process_time() - c0
    t_raw = c_raw = 0.0
    same = True
    for part, v, qr in runs:
        dt = part[0].twin_config().physics.timestep
        latch = latch_substeps(part, len(v), steps_per_tick(TS, dt), dt)
        t0, c0 = time.perf_counter(), time.process_time()
        plant = build_plant(part)  # the twins' models, built as the sweep builds them
        base, models = plant.template_model, plant.models
        nstep = steps_per_tick(TS, plant.timestep)
        b = mjbatch.Batch(base, nsim=len(part), nthread=0, persistent=True)
        b.set_models(models)
        b.reset(keyframe=mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_KEY, "home"))
        qpos = b.bind("qpos")
        q = qr[0]
        qpos[:, plant.index.qadr] = q
        pins = passive_angles(q[:, 0], q[:, 1])
        qpos[:, base.joint("coupler_pin").qposadr[0]] = pins[:, 0]
        qpos[:, base.joint("closing_pin").qposadr[0]] = pins[:, 1]
        b.forward()
        q_raw = replay(b, plant.index.actuators, plant.index.qadr, v, latch, nstep, True)
        t_raw += time.perf_counter() - t0
        c_raw += time.process_time() - c0
        same &= bool(np.array_equal(q_raw, qr))
    RAW_SAME[0] = same
    steps = sum(len(part) * len(v) * steps_per_tick(TS, 0.0005) for part, v, _ in runs)
    return {
        "cases": len(cases),
        "specs_wall": t_specs,
        "specs_cpu": c_specs,
        "sweep_wall": t_sweep,
        "sweep_cpu": c_sweep,
        "raw_wall": t_raw,
        "raw_cpu": c_raw,
        "steps": steps,
    }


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
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        ).stdout.split()
        ready.append(float(out[0]) - t0)
        first.append(float(out[1]) - t0)
    return statistics.median(ready), statistics.median(first)


def dask_overhead(n: int, duration: float, controller: str) -> tuple[float, float, float]:
    """(cluster start s, batch wall s on 1 thread, dask wall s) for ``n`` cases."""
    from distributed import Client, LocalCluster

    cases = specs(n, duration, controller)
    t0 = time.perf_counter()
    cluster = LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    )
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


def print_mc(n: int) -> None:
    """Print the ``--mc`` part (see the module docstring)."""
    r = mc_floor(n)
    cpus = os.cpu_count() or 1
    cases, full = r["cases"], 2 * 10000
    print(
        f"robustness draws (sweep --preset robustness --mc {n}): {cases} cases of two laps, "
        f"{r['steps'] // cases} physics steps each, {cpus} CPUs"
    )
    for name, key in (("raw replay (floor)", "raw"), ("sweep, batch", "sweep")):
        wall, cpu = r[f"{key}_wall"], r[f"{key}_cpu"]
        print(
            f"    {name:19s} {wall / cases * 1e3:7.1f} ms wall  {cpu / cases * 1e3:7.1f} ms CPU "
            f"per case  {cpu / r['steps'] * 1e6:5.2f} us CPU per step  "
            f"{r['raw_wall'] / wall:6.1%} of raw wall, {r['raw_cpu'] / cpu:6.1%} of raw CPU"
        )
    print(f"    specs of the cases  {r['specs_cpu'] / cases * 1e3:7.2f} ms CPU per case")
    print(f"    the replay reproduced the sweep's joint angles bit for bit: {RAW_SAME[0]}")
    per = (r["sweep_cpu"] + r["specs_cpu"]) / cases
    floor = full * r["raw_cpu"] / cases / cpus / 60
    print(
        f"    extrapolated --mc 10000 ({full} cases) on {cpus} CPUs from CPU time: sweep "
        f"{full * per / cpus / 60:.1f} min, physics floor {floor:.1f} min"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, nargs="+", default=[256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        help="s per case (default: rehabtwin sweep's, two laps of the ellipse, 12.566 s; "
        "--duration 2 for short cases, where the per-case costs weigh 6x more)",
    )
    parser.add_argument("--controller", default="pid", help="registry name (default pid)")
    parser.add_argument("--workers", type=int, default=None, help="process backend workers")
    parser.add_argument("--dask-cases", type=int, default=64)
    parser.add_argument(
        "--mc",
        type=int,
        default=0,
        help="robustness draws to time against the physics floor (0: none)",
    )
    parser.add_argument("--only-mc", action="store_true", help="run only the --mc part")
    args = parser.parse_args()
    if args.mc:
        print_mc(args.mc)
        if args.only_mc:
            return
    cases_list = list(args.cases)
    if os.environ.get("REHABTWIN_BENCH_10K") and 10000 not in cases_list:
        cases_list.append(10000)
    cpus = os.cpu_count() or 1
    ticks = round(args.duration / TS)
    nstep = steps_per_tick(TS, TwinConfig().physics.timestep)
    print(
        f"sweep throughput: coupled twin, {args.controller}, ellipse, {args.duration:g} s per case "
        f"({ticks} ticks at Ts = {TS} s), chunks of <= {BATCH_CHUNK}, {cpus} CPUs, builds and "
        f"store included, medians; load {load()}"
    )
    sweep(specs(2, 0.1, args.controller), backend="batch")  # warm caches (kernels, TS model)
    for n in cases_list:
        reps = 1 if n > 1000 else args.repeats
        walls = _time_streamed(n, args) if n > 1000 else _time_cases(n, reps, args)
        _print_walls(n, reps, walls, steps=n * ticks * nstep)
    print(f"  load after: {load()}")
    _print_overheads(args)


def _time_streamed(n: int, args: argparse.Namespace) -> dict[str, list[float]]:
    """One repeat of ``n`` cases built as the sweep takes them, interleaved chunk by chunk
    with each chunk's raw replay; prints the peak resident memory.  Returns the walls, s."""
    walls: dict[str, list[float]] = {"raw": [], "sweep": [], "processes": []}
    t0, c0 = time.perf_counter(), time.process_time()
    base = physics_spec("coupled", TwinConfig()).compile()
    raw_walls = [time.perf_counter() - t0]  # raw's one compile
    raw_cpu = [time.process_time() - c0]
    done = [0]

    same = [True]

    def replay_chunk(part, v, q, wall, cpu, base=base):
        raw_walls.append(raw([part], [v], [q], base=base, qrec=[QREC[-1]]))
        raw_cpu.append(RAW_CPU[0])
        same[0] &= RAW_SAME[0]
        done[0] += len(part)
        print(  # running totals: a run cut short still says where it stood
            f"    {done[0]:6d} of {n} cases: sweep {wall:8.1f} s wall {cpu:8.1f} s CPU, raw "
            f"{sum(raw_walls):8.1f} s wall {sum(raw_cpu):8.1f} s CPU: {sum(raw_walls) / wall:6.1%} "
            f"of raw wall, {sum(raw_cpu) / cpu:6.1%} of raw CPU; load {load()}",
            flush=True,
        )

    stream = iter_specs(n, args.duration, args.controller)  # built as taken
    rss0 = peak_rss_mb()
    walls["sweep"].append(sweep(stream, backend="batch", on_chunk=replay_chunk, total=n)[0])
    walls["raw"].append(sum(raw_walls))
    walls["same"] = [float(same[0])]
    print(
        f"  {n} cases: peak resident {peak_rss_mb():.0f} MB (before them "
        f"{rss0:.0f} MB; specs built as the sweep takes them); CPU s (all threads): sweep "
        f"{SWEEP_CPU[0]:.1f}, raw {sum(raw_cpu):.1f} ({sum(raw_cpu) / SWEEP_CPU[0]:.1%} of raw CPU)"
    )
    return walls


def load() -> str:
    """The load average (1, 5, 15 min)."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _time_cases(n: int, reps: int, args: argparse.Namespace) -> dict[str, list[float]]:
    """``reps`` repeats of ``n`` cases, interleaved so that a change of machine load hits all
    alike: the batch sweep and its raw ``mujoco.batch`` replay back to back (their order
    alternated), the tick-start replay, the processes sweep (one repeat fewer).  Returns the
    walls, s."""
    cases = specs(n, args.duration, args.controller)
    walls: dict[str, list[float]] = {
        "raw": [],
        "tick_start": [],
        "sweep": [],
        "processes": [],
        "raw_cpu": [],
        "tick_start_cpu": [],
        "sweep_cpu": [],
        "same": [],
    }
    # the sweep's voltages to replay: every repeat's are the same (deterministic, checked by the
    # replay reproducing each repeat's recorded angles bit for bit)
    _, parts, volts, q0 = sweep(cases, backend="batch")
    qrec = list(QREC)
    for rep in range(reps):
        # sweep and raw back to back, the order alternated: a drift of the host's speed within
        # a repeat favours neither (the paired ratio, :func:`_print_walls`)
        for what in ("sweep", "raw") if rep % 2 == 0 else ("raw", "sweep"):
            if what == "sweep":
                wall, parts, volts, q0 = sweep(cases, backend="batch")
                walls["sweep"].append(wall)
                walls["sweep_cpu"].append(SWEEP_CPU[0])
                same = len(QREC) == len(qrec) and all(
                    np.array_equal(a, b) for a, b in zip(QREC, qrec, strict=True)
                )
                walls["same"].append(float(same))
            else:
                walls["raw"].append(raw(parts, volts, q0, rechunk=True, qrec=qrec))
                walls["raw_cpu"].append(RAW_CPU[0])
                walls["same"].append(float(RAW_SAME[0]))
        walls["tick_start"].append(raw(parts, volts, q0, rechunk=True, same=False))
        walls["tick_start_cpu"].append(RAW_CPU[0])
        if rep < max(1, reps - 1):
            walls["processes"].append(
                sweep(cases, backend="processes", workers=args.workers, records=False)[0]
            )
    return walls


def _print_walls(n: int, reps: int, walls: dict[str, list[float]], *, steps: int) -> None:
    """The medians per way, in cases/s, physics steps/s and the ratio to raw."""
    t_raw = statistics.median(walls["raw"])
    print(f"  {n} cases ({reps} repeats; processes {len(walls['processes'])}):")
    ways = (
        ("raw mujoco.batch", "raw"),
        ("raw, tick-start V", "tick_start"),
        ("sweep, batch", "sweep"),
        ("sweep, processes", "processes"),
    )
    for name, key in ways:
        if not walls.get(key):
            continue
        wall = statistics.median(walls[key])
        cpu = ""
        if walls.get(key + "_cpu"):
            c, c_raw = statistics.median(walls[key + "_cpu"]), statistics.median(walls["raw_cpu"])
            cpu = f"  CPU {c:8.3f} s ({c_raw / c:6.1%} of raw CPU)"
        print(
            f"    {name:17s} {wall:8.3f} s  {n / wall:9.1f} cases/s  "
            f"{steps / wall / 1e6:7.3f} M steps/s  {t_raw / wall:6.1%} of raw{cpu}"
        )
    if len(walls["raw"]) == len(walls["sweep"]) > 1:
        w = sorted(r / x for r, x in zip(walls["raw"], walls["sweep"], strict=True))
        cpu_pairs = [r / x for r, x in zip(walls["raw_cpu"], walls["sweep_cpu"], strict=True)]
        lo, _, hi = statistics.quantiles(w, n=4) if len(w) > 2 else (w[0], w[0], w[-1])
        print(
            f"    paired (sweep and raw back to back, order alternated; {len(w)} pairs): sweep "
            f"{statistics.median(w):.1%} of raw wall (quartiles {lo:.1%}-{hi:.1%}), "
            f"{statistics.median(cpu_pairs):.1%} of raw CPU"
        )
    if walls.get("same"):
        print(
            "    raw replays the sweep's physics (each command latched at its delay substep): "
            f"the recorded joint angles reproduced bit for bit at every tick: "
            f"{all(walls['same'])}; 'tick-start V': one step(nstep) per tick with the tick's "
            "first voltage (the same steps, not the same trajectory: no delayed latch)"
        )


def _print_overheads(args: argparse.Namespace) -> None:
    """A worker's start-up (fresh interpreter) and the Dask backend's overhead per case."""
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
