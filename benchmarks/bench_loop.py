"""Benchmark: the main job's closed loop against raw ``mj_step`` of the same physics steps.

Run: ``python benchmarks/bench_loop.py [--repeats 5] [--duration 60]``.

The main job is ``RunSpec(plant="coupled", controller="pdc", Ts=TS)``: the coupled twin, the
shipped tracking PDC (TS-map inverse feed-forward, integral PDC feedback, compensations), the
article's ellipse, built by :func:`experiments.running.build_parts` with the twin's sensing stages
(:func:`~experiments.running.build_stages`: encoder noise, integer duty, computation delay at
their defaults) and driven by :func:`twin.loop.run_closed_loop` (measure, stages, controller,
driver, read-outs, record, validity check, 50 physics steps per tick at Ts = 0.025 s). The best
alternative is the physics alone: the same compiled model replaying the loop's physics, the
voltages it applied with each tick's new command latched at the substep its computation delay
ended (``d.ctrl`` set, ``mj_step`` to the latch, ``d.ctrl`` set, ``mj_step`` on: 50 physics steps
per tick) and nothing else; checked: the replay reproduces the loop's recorded joint angles bit
for bit at every tick. The same comparison is made for the main job without the sensing stages
(what they cost) and for the joint PID (``pid``) for reference. All variants run in this
process, interleaved, so machine load hits them alike; times are this process's CPU time
(``time.process_time``: fairer than wall time on a shared machine); the ratio printed is the
median over ``--repeats`` of each repeat's loop / raw (a loop and its replay run back to back,
so a change of the machine's speed between repeats cancels), with its quartiles; the load
average is printed beside them. The ratio loop / raw is the cost of everything that is not
physics (aim <= 1.3x for the main job and pid, issue 23); the
controller's own cost per tick is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import mujoco
import numpy as np

from experiments.running import build_parts, build_stages
from experiments.spec import RunSpec
from twin.batch import BatchedPlant
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.loop import run_closed_loop
from twin.sensing import ComputeDelay


def numpy_tick(controller: object) -> object:
    """``controller`` (a :class:`controllers.pid.PID`) ticked by the numpy formulas it ran before
    the compiled tick (frozen in ``tests/pid_reference.py``, bit-identical): the code before,
    timed in the same run."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pid_reference import ReferencePID

    controller.__class__ = ReferencePID
    return controller


def parts(spec: RunSpec, before: bool = False) -> tuple:
    """(plant, controller, reference) of ``spec``; ``before``: the PID's numpy tick."""
    plant, controller, reference = build_parts(spec)
    return plant, numpy_tick(controller) if before else controller, reference


def latches(stages: list) -> np.ndarray | None:
    """The substeps at which each tick's command latched (the run's delay stage; (ticks,)),
    or None without a computation delay (each command latches at its tick)."""
    for st in stages:
        if isinstance(st, ComputeDelay):
            return st.latch_substeps[:, 0]
    return None


def bench_run(
    spec: RunSpec, stages: bool = True, before: bool = False
) -> tuple[float, np.ndarray, np.ndarray, object]:
    """(CPU s of run_closed_loop, its record, the latch substeps (or None), plant)."""
    plant, controller, reference = parts(spec, before)
    stages = build_stages(spec) if stages else []
    t0 = time.process_time()
    rec = run_closed_loop(
        plant, controller, reference, duration=spec.duration, Ts=spec.Ts, stages=stages
    )
    return time.process_time() - t0, rec, latches(stages), plant


def bench_controller(
    spec: RunSpec, q: np.ndarray, q_ref: np.ndarray, before: bool = False
) -> float:
    """CPU s of the controller alone over the recorded measurements."""
    _, controller, _ = parts(spec, before)
    controller.reset()
    t0 = time.process_time()
    for k in range(len(q)):
        controller.compute(k * spec.Ts, q[k], q_ref[k])
    return time.process_time() - t0


def bench_raw(plant, rec, latch: np.ndarray | None, per_tick: int) -> tuple[float, bool]:
    """The same physics: the loop's voltages replayed (``rec["voltage"]``, at each tick's
    start), each tick's new command latched at the substep its computation delay ended
    (``latch``; the voltage recorded at the next tick): ``mj_step`` up to the latch, ``ctrl``
    written, ``mj_step`` on (without a delay one ``mj_step(m, d, per_tick)`` per tick).  Returns
    (CPU s, whether the replay reproduced the recorded joint angles bit for bit at every
    tick: the same trajectory)."""
    m, d = plant.model, plant.data
    volts, q_rec = rec["voltage"], rec["q"]
    plant.reset(q_rec[0])
    act, qadr = plant.index.actuators, plant.index.qadr
    q = np.empty_like(q_rec)
    last = len(volts) - 1
    t0 = time.process_time()
    for k, v in enumerate(volts):
        q[k] = d.qpos[qadr]
        d.ctrl[act] = v
        if latch is None or k == last:
            mujoco.mj_step(m, d, per_tick)
            continue
        j = int(latch[k])
        if j:
            mujoco.mj_step(m, d, j)
        d.ctrl[act] = volts[k + 1]
        mujoco.mj_step(m, d, per_tick - j)
    return time.process_time() - t0, bool(np.array_equal(q, q_rec))


#: The last commit with the former single-run plant, ``twin.plant.MujocoPlant`` (deleted by
#: 7946875, when a single run became a batch of one): the single run "before", same run.
BEFORE = "7946875^"

#: The single run on the former plant, run by a fresh interpreter in that commit's tree: one warm
#: run, one timed; prints its CPU s and saves the joint angles (argv: spec JSON, .npy path).
BEFORE_RUN = """
import sys, time
import numpy as np
from experiments.assemble import build_controller, tick_stages
from experiments.spec import RunSpec
from twin.loop import ClosedLoop
from twin.plant import MujocoPlant

spec = RunSpec.from_json(sys.argv[1])


def run():
    plant = MujocoPlant.from_scene("coupled", spec.shared_config())
    ref = spec.build_reference()
    loop = ClosedLoop(plant, build_controller(spec, plant=plant, reference=ref), ref,
                      Ts=spec.Ts, duration=spec.duration, stages=tick_stages((spec,)),
                      limits=spec.safety_limits())
    t0 = time.process_time()
    rec = loop.run()
    return time.process_time() - t0, rec


run()
t, rec = run()
np.save(sys.argv[2], rec["q"])
print(t)
"""


def before_tree(rev: str, into: str) -> str | None:
    """``rev``'s files extracted into the folder ``into`` (``git archive``), with today's
    shipped gains files copied in (the gains are data: the same controller runs on the former
    plant path); None, with a message, where git or the commit is not at hand."""
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    try:
        tar = subprocess.run(
            ["git", "-C", str(root), "archive", rev], check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", into], input=tar, check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"  (the single run before, {rev}, skipped: {exc})")
        return None
    for f in (root / "controllers" / "data").glob("tuned_*.json"):
        shutil.copy2(f, Path(into) / "controllers" / "data" / f.name)
    return into


def bench_before(tree: str, spec: RunSpec) -> tuple[float, np.ndarray]:
    """(CPU s, joint angles) of ``spec``'s single run on the former plant, in ``tree``."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "q.npy")
        env = dict(os.environ, PYTHONPATH=tree)
        done = subprocess.run(
            [sys.executable, "-c", BEFORE_RUN, spec.to_json(), out],
            check=True,
            capture_output=True,
            text=True,
            env=env,
            cwd=tree,
        )
        return float(done.stdout.split()[-1]), np.load(out)


def bench_single(spec: RunSpec) -> tuple[float, float, bool, np.ndarray]:
    """A single run, built by the one assembly (a batch of one :class:`twin.batch.BatchedPlant`),
    and its physics alone: (CPU s of the loop, CPU s of raw ``mj_step`` replaying its voltages,
    whether a second build of the same spec gives a bit-identical record, its joint angles)."""
    from experiments.assemble import assemble

    loop = assemble(spec)
    t0 = time.process_time()
    rec = loop.run()
    t_loop = time.process_time() - t0
    again = assemble(spec).run()
    same = all(np.array_equal(rec[c], again[c], equal_nan=True) for c in rec.channels)
    per_tick = round(spec.Ts / loop.plant.timestep)
    raw, replayed = bench_raw(loop.plant, rec, latches(list(loop.stages)), per_tick)
    return t_loop, raw, same and replayed, rec["q"]


def bench_readouts(n: int = 2000) -> tuple[float, float]:
    """(us per call of BatchedPlant.readouts() of one twin, us of the numpy formulas
    read_channels), both with their mj_forward, on the same plant and state."""
    from twin.driver import is_saturated
    from twin.plant import read_channels

    p = BatchedPlant.from_scene("coupled")
    p.reset([0.7, 0.5])
    p.apply([120.0, -80.0])
    p.advance(40)
    d = p.data

    def numpy_read() -> None:
        mujoco.mj_forward(p.model, d)
        read_channels(
            p.index,
            p._motor,
            pwm=p._pwm,
            saturated=is_saturated(p._pwm, p.config.driver),
            qpos=d.qpos,
            qvel=d.qvel,
            act=d.act,
            ctrl=d.ctrl,
            qacc=d.qacc,
            qfrc_actuator=d.qfrc_actuator,
            qfrc_passive=d.qfrc_passive,
            site_xpos=d.site_xpos,
        )

    out = []
    for fn in (p.readouts, numpy_read):
        fn()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n * 1e6)
    return out[0], out[1]


def bench_build(n: int = 20) -> tuple[float, float, float]:
    """(ms per build of a plant of one twin of a config built before, ms of a new config's
    values written into the template's model, ms of an uncached build: parse, apply, compile
    with textures, SHA-256 of the configured spec's XML)."""
    import hashlib

    from models import scene_path
    from twin.config import TwinConfig

    path = scene_path("coupled")
    t0 = time.perf_counter()
    for i in range(n):
        cfg = TwinConfig().with_overrides({"payload.mass": 2e-3 * i})
        spec = mujoco.MjSpec.from_file(str(path))
        cfg.apply(spec)
        spec.compile()
        hashlib.sha256(spec.to_xml().encode()).hexdigest()[:16]
    uncached = (time.perf_counter() - t0) / n * 1e3
    BatchedPlant.from_scene("coupled")
    t0 = time.perf_counter()
    for _ in range(n):
        BatchedPlant.from_scene("coupled")
    hit = (time.perf_counter() - t0) / n * 1e3
    t0 = time.perf_counter()
    for i in range(n):
        BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": 1e-3 * i}))
    return hit, (time.perf_counter() - t0) / n * 1e3, uncached


#: The loop variants: the main job, without its sensing stages, the joint PID, and the joint PID
#: ticked by its numpy formulas of before the compiled tick (the code before, same run).
JOBS: tuple[str, ...] = ("pdc", "pdc, no stages", "pid", "pid, numpy tick (before)")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=60.0, help="s per run (default 60)")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=JOBS,
        help="these loop variants only, and not the single run, read-outs and build parts",
    )
    parser.add_argument(
        "--before",
        default=BEFORE,
        help=f"commit of the former single-run plant to time beside (default {BEFORE}; '' none)",
    )
    return parser.parse_args()


def time_loops(jobs: dict[str, RunSpec]) -> tuple[dict[str, dict[str, float | list[float]]], bool]:
    """One repeat of every loop variant, each run then replayed: appends to the variants'
    CPU s (loop, raw, ratio, controller); returns whether every replay was bit-identical."""
    replayed = True
    out: dict[str, dict[str, float | list[float]]] = {}
    for name, spec in jobs.items():
        before = "before" in name
        wall, rec, latch, plant = bench_run(spec, "no stages" not in name, before)
        per_tick = round(spec.Ts / plant.timestep)
        raw, same = bench_raw(plant, rec, latch, per_tick)
        replayed &= same
        rec = run_closed_loop(
            *build_parts(spec), duration=spec.duration, Ts=spec.Ts, stages=build_stages(spec)
        )
        ctrl = bench_controller(spec, rec["q_meas"], rec["q_ref"], before)
        out[name] = {"loop": wall, "raw": raw, "ratio": wall / raw, "ctrl": ctrl}
        out[name]["steps"] = len(rec["voltage"]) * per_tick
    return out, replayed


def time_single(tree: str | None, spec: RunSpec, single: dict[str, list[float]]) -> bool:
    """One repeat of the single run (and of the one before, in ``tree``): appends to
    ``single``; returns whether a rebuild and the run before gave bit-identical records."""
    t_batch1, t_raw, same, q = bench_single(spec)
    single["batch1"].append(t_batch1)
    single["raw"].append(t_raw)
    if tree is not None:
        t_before, q_before = bench_before(tree, spec)
        single["before"].append(t_before)
        single["ratio"].append(t_batch1 / t_before)
        same &= bool(np.array_equal(q, q_before))
    return same


def print_loops(args: argparse.Namespace, walls: dict, nsteps: int, replayed: bool) -> None:
    """The loop variants' medians and ratio quartiles."""
    ticks = round(args.duration / TS)
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(
        f"coupled twin, {args.duration:g} s at Ts = {TS:g} s ({ticks} ticks, {nsteps} physics "
        f"steps), {args.repeats} repeats (medians)"
    )
    for name, w in walls.items():
        loop, raw, ctrl = (statistics.median(w[k]) for k in ("loop", "raw", "ctrl"))
        q1, q2, q3 = statistics.quantiles(w["ratio"], n=4) if len(w["ratio"]) > 1 else [0.0] * 3
        label = {"pdc": "main job (pdc)", "pid": "joint PID (pid)"}.get(name, name)
        print(
            f"  {label:24s} run_closed_loop {loop:7.3f} s  raw mj_step {raw:7.3f} s  "
            f"ratio loop / raw = {q2:5.2f}x (quartiles {q1:4.2f}-{q3:4.2f}x)  (controller "
            f"{ctrl / ticks * 1e6:6.1f} us per tick, physics {raw / ticks * 1e6:6.1f} us per tick)"
        )
    print(
        "  raw: the loop's voltages replayed, each command latched at its delay substep; the "
        f"recorded joint angles reproduced bit for bit at every tick: {replayed}"
    )
    print("load average (1, 5, 15 min) after: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))


def print_single(args: argparse.Namespace, single: dict[str, list[float]], same: bool) -> None:
    """The single run, the one before, the read-outs and the plant build."""
    t_batch1, t_raw = (statistics.median(single[k]) for k in ("batch1", "raw"))
    print(
        f"  single run (pid, stages; CPU s): the one assembly's batch of one {t_batch1:7.3f} s, "
        f"raw mj_step {t_raw:7.3f} s, ratio {t_batch1 / t_raw:5.2f}x; a rebuild's record "
        f"and the run before bit-identical: {same}"
    )
    if single["before"]:
        r = statistics.median(single["ratio"])
        print(
            f"  single run before ({args.before}: twin.plant.MujocoPlant, today's gains files; a "
            f"fresh interpreter per repeat, CPU s of its loop): "
            f"{statistics.median(single['before']):7.3f} s; batch of one / before = {r:5.2f}x "
            f"(median of the repeats' pairs; joint angles compared bit for bit)"
        )
    rd, rd_np = bench_readouts()
    print(
        f"  read-outs per tick (mj_forward included): compiled {rd:6.1f} us, numpy formulas "
        f"{rd_np:6.1f} us ({rd_np / rd:4.1f}x)"
    )
    hit, miss, uncached = bench_build()
    print(
        f"  plant build: config built before {hit:6.1f} ms, new config {miss:6.1f} ms; uncached "
        f"build (parse, compile, XML hash) {uncached:6.1f} ms"
    )


def main() -> None:
    args = parse_args()
    scratch = tempfile.TemporaryDirectory()
    jobs = {
        name: RunSpec(plant="coupled", controller=name.split(",")[0], Ts=TS, duration=args.duration)
        for name in (args.only or JOBS)
    }
    for name, spec in jobs.items():  # warm: compiled kernels, TS model, caches
        bench_run(spec.replace(duration=0.2), before="before" in name)
    if not args.only:
        bench_single(jobs["pid"].replace(duration=0.2))  # the batch's template and kernels too
    walls: dict[str, dict[str, list[float]]] = {
        k: {"loop": [], "raw": [], "ctrl": [], "ratio": []} for k in jobs
    }
    single: dict[str, list[float]] = {"batch1": [], "raw": [], "before": [], "ratio": []}
    replayed = identical = True
    nsteps = 0
    tree = None
    if not args.only and args.before:
        tree = before_tree(args.before, scratch.name)
        if tree is not None:
            bench_before(tree, jobs["pid"].replace(duration=0.2))  # its kernels compiled once
    for _ in range(args.repeats):
        if not args.only:
            identical &= time_single(tree, jobs["pid"], single)
        times, same = time_loops(jobs)
        replayed &= same
        for name, t in times.items():
            nsteps = int(t.pop("steps"))  # type: ignore[call-overload]
            for key, value in t.items():
                walls[name][key].append(float(value))  # type: ignore[arg-type]
    print_loops(args, walls, nsteps, replayed)
    if not args.only:
        print_single(args, single, identical)


if __name__ == "__main__":
    main()
