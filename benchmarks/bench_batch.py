"""Benchmark: batched twins (``BatchedPlant`` + the one loop) against raw ``mujoco.batch``.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--nsim 8] [--repeats 3] [--build 256]``.

In one process, for ``nsim`` coupled twins of different payloads along the article's ellipse with
the shipped joint PID (``pid``, :func:`controllers.pid.tuned_pid`; 12 s at the assumed Ts =
0.025 s, ``twin.constants.ARTICLE_TS_ASSUMED_S``):

* ``raw``: the best alternative, ``mujoco.batch`` stepping the same models with the voltages the
  loop computed (replayed, ``ctrl`` set and ``step(nstep)`` per tick, nothing else); its build is
  one ``MjModel.from_xml_path`` of the scene and the ``Batch``;
* ``batched``: ``BatchedPlant`` driven by ``run_closed_loop`` (controller, driver, read-outs,
  record), its build (compile once per structure, per-twin values on model copies) included and
  excluded;
* ``sequential``: one single run (a batch of one) after another (for reference).

Medians over ``repeats``; ratios batched / raw (1.0 = no overhead), in wall time and in this
process's CPU time (all threads; fairer on a shared machine).  With ``--build N`` it also
measures, each in a fresh subprocess (so memory is not shared), building N twins by one compile
per twin (parse + compile one model per twin, then the ``Batch``) and by
``BatchedPlant`` (one compile per structure, model copies): wall time and resident memory added.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from controllers.pid import tuned_pid
from models import scene_path
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.loop import run_closed_loop
from twin.references import EllipseReference

DURATION = 12.0
#: CPU s (this process, all its threads) of each raw stepping and each BatchedPlant loop.
RAW_CPU: list[float] = []
LOOP_CPU: list[float] = []

_BUILD = r"""
import sys, time
from mujoco import batch as mjbatch
from twin.config import TwinConfig
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
n, how = int(sys.argv[1]), sys.argv[2]
configs = [TwinConfig().with_overrides({"payload.mass": 0.01 * i}) for i in range(n)]
r0 = rss(); t0 = time.perf_counter()
if how == "compile":
    from models import scene_path
    from twin.plant import compiled_model
    models = [compiled_model(scene_path("coupled"), c)[0] for c in configs]
    b = mjbatch.Batch(models[0], nsim=n, nthread=1)
    b.set_models(models)
else:
    from twin.batch import BatchedPlant
    b = BatchedPlant("coupled", configs, nthread=1)
print(f"{time.perf_counter() - t0:.3f} {rss() - r0:.1f}")
"""


def bench_build(n: int) -> None:
    """One compile per twin vs ``BatchedPlant``'s build of ``n`` twins, each in a fresh process."""
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    print(f"building {n} coupled twins (fresh process each; wall s, resident MB added):")
    for how, label in (
        ("compile", "parse + compile per twin"),
        ("copies", "BatchedPlant (copies)"),
    ):
        out = subprocess.run(
            [sys.executable, "-c", _BUILD, str(n), how],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        ).stdout.split()
        print(f"  {label:26s}: {float(out[0]):7.2f} s  {float(out[1]):7.0f} MB")


def raw_batch(
    models: list[mujoco.MjModel],
    volts: np.ndarray,
    q_start: np.ndarray,
    per_tick: int,
    nthread: int,
) -> tuple[float, float]:
    """(build s, stepping s) of raw ``mujoco.batch`` replaying ``volts`` (ticks, nsim, nu)."""
    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_path(str(scene_path("coupled")))
    b = mjbatch.Batch(model, nsim=len(models), nthread=nthread)
    b.set_models(models)
    build = time.perf_counter() - t0
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    b.reset(keyframe=key, stage=mujoco.mjtStage.mjSTAGE_NONE)
    qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
    qpos[:] = q_start
    b.forward()
    t0, c0 = time.perf_counter(), time.process_time()
    for v in volts:
        ctrl[:] = v
        b.step(nstep=per_tick)
    RAW_CPU.append(time.process_time() - c0)
    return build, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nsim", type=int, default=8, help="twins per batch (default 8)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats, medians (default 3)")
    parser.add_argument("--nthread", type=int, default=0, help="threads, 0: one per CPU")
    parser.add_argument("--build", type=int, default=0, help="also time building N twins")
    parser.add_argument("--no-sequential", action="store_true", help="skip the sequential runs")
    args = parser.parse_args()
    configs = [TwinConfig().with_overrides({"payload.mass": 0.25 * i}) for i in range(args.nsim)]
    ref = EllipseReference()
    tb_build, tb_loop, traw_build, traw_step, tsq = [], [], [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        plant = BatchedPlant("coupled", configs, nthread=args.nthread)
        tb_build.append(time.perf_counter() - t0)
        per_tick = round(TS / plant.timestep)
        pid = tuned_pid(Ts=TS, reference=ref)
        t0, c0 = time.perf_counter(), time.process_time()
        rec = run_closed_loop(plant, pid, ref, duration=DURATION, Ts=TS)
        tb_loop.append(time.perf_counter() - t0)
        LOOP_CPU.append(time.process_time() - c0)
        plant.reset(rec["q"][0])
        q_start = plant._qpos.copy()
        volts = np.zeros((len(rec), args.nsim, plant.models[0].nu))
        volts[:, :, plant.index.actuators] = rec["voltage"]
        b, s = raw_batch(plant.models, volts, q_start, per_tick, args.nthread)
        traw_build.append(b)
        traw_step.append(s)
        if not args.no_sequential:
            plants = [BatchedPlant.from_scene("coupled", c) for c in configs]
            pids = [tuned_pid(Ts=TS, reference=ref) for _ in configs]
            t0 = time.perf_counter()
            for p, pid in zip(plants, pids, strict=True):  # single runs: batches of one
                run_closed_loop(p, pid, ref, duration=DURATION, Ts=TS, single=True)
            tsq.append(time.perf_counter() - t0)
    med = statistics.median
    bb, bl, rb, rs = med(tb_build), med(tb_loop), med(traw_build), med(traw_step)
    steps = args.nsim * round(DURATION / TS) * per_tick
    print(
        f"{args.nsim} coupled twins x {DURATION:.0f} s at Ts = {TS} s ({steps} physics steps), "
        f"{os.cpu_count()} CPUs, nthread {args.nthread}, {args.repeats} repeats (medians); load "
        "average (1, 5, 15 min) " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    print(
        f"  raw mujoco.batch  build {rb:7.3f} s  stepping {rs:7.3f} s "
        f"({steps / rs / 1e3:8.1f} k steps/s)"
    )
    print(
        f"  BatchedPlant loop build {bb:7.3f} s  loop     {bl:7.3f} s "
        f"({steps / bl / 1e3:8.1f} k steps/s)"
    )
    print(f"  ratio batched / raw, stepping only : {bl / rs:5.2f}x  (throughput {rs / bl:5.1%})")
    lc, rc = med(LOOP_CPU), med(RAW_CPU)
    print(
        f"  the same in CPU time (all threads) : {lc / rc:5.2f}x  (loop {lc:7.3f} s, raw "
        f"{rc:7.3f} s; a loaded machine stalls the threads' waits in wall time, not in CPU)"
    )
    print(
        f"  ratio batched / raw, build included: {(bb + bl) / (rb + rs):5.2f}x  "
        f"(throughput {(rb + rs) / (bb + bl):5.1%})"
    )
    if tsq:
        s = med(tsq)
        print(
            f"  sequential single runs (nsim 1)   : {s:7.3f} s  (batched speed-up {s / bl:4.2f}x)"
        )
    if args.build:
        bench_build(args.build)


if __name__ == "__main__":
    main()
