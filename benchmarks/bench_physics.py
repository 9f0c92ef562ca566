"""Physics settings of the coupled twin: cost per step and the accuracy each setting keeps.

Run: ``python benchmarks/bench_physics.py [--duration S] [--repeat N] [--md]``

The excitation is fixed: the PWM commands (counts, one per 25 ms tick) of the main job
(``RunSpec(plant="coupled", controller="pdc", duration=4 pi)``, today's settings), replayed open
loop on the coupled twin with each setting.  For every setting it prints

* ``us/step``: the physics alone in CPU time (the replay's actuator inputs set per tick, then
  ``mj_step(m, d, nstep)``, as ``benchmarks/bench_loop.py``'s raw alternative), median over
  ``--repeat`` rounds that time every setting once each (round-robin: a change of load on a
  shared machine hits every setting alike), and the ratio to today's settings in the same run
  (``x today``: < 1 is cheaper);
* ``x today per simulated s``: the cost of one simulated second (what a sweep pays; a 1 ms step
  takes half as many steps);
* ``solver iterations``: the constraint solver's iterations at the last step of each tick,
  averaged over the ticks (``mjData.solver_niter``);
* ``RMSE q`` / ``max |dq|``: the true joint angles (rad) at the ticks against today's replay;
* ``max gap``: the largest loop-closure gap (m) at the ticks (valid below 1e-5 m,
  ``twin.config.MAX_STABLE_TIMESTEP``); ``warnings``: MuJoCo warnings raised (a failed run).

Today's settings (``models/parallelogram/common.xml`` and MuJoCo's defaults): Newton solver,
100 iterations, tolerance 1e-8, ``jacobian=auto`` (dense at this size), ``implicitfast``
integrator, 0.5 ms step.  Nothing here changes a setting of the twin.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.errors import SimulationError

TS_S = 0.025  # twin.constants.ARTICLE_TS_ASSUMED_S


@dataclasses.dataclass(frozen=True)
class Setting:
    """One physics setting: a name, the physics step (s) and an edit of ``mjModel.opt``."""

    name: str
    timestep: float = 0.0005
    edit: Callable[[Any], None] = lambda opt: None


def _opt(**kw: Any) -> Callable[[Any], None]:
    def edit(opt: Any) -> None:
        for k, v in kw.items():
            setattr(opt, k, v)

    return edit


S = mujoco.mjtSolver
J = mujoco.mjtJacobian
INTEG = mujoco.mjtIntegrator
SETTINGS: tuple[Setting, ...] = (
    Setting("today (Newton, 100 it, tol 1e-8, auto jac, implicitfast, 0.5 ms)"),
    Setting("solver CG", edit=_opt(solver=S.mjSOL_CG)),
    Setting("solver PGS", edit=_opt(solver=S.mjSOL_PGS)),
    Setting("Newton, 10 iterations", edit=_opt(iterations=10)),
    Setting("Newton, 3 iterations", edit=_opt(iterations=3)),
    Setting("Newton, 1 iteration", edit=_opt(iterations=1)),
    Setting("Newton, tolerance 1e-6", edit=_opt(tolerance=1e-6)),
    Setting("Newton, tolerance 1e-4", edit=_opt(tolerance=1e-4)),
    Setting("jacobian dense", edit=_opt(jacobian=J.mjJAC_DENSE)),
    Setting("jacobian sparse", edit=_opt(jacobian=J.mjJAC_SPARSE)),
    Setting("integrator Euler", edit=_opt(integrator=INTEG.mjINT_EULER)),
    Setting("step 1 ms", timestep=0.001),
    Setting("step 1 ms, Euler", timestep=0.001, edit=_opt(integrator=INTEG.mjINT_EULER)),
    Setting("step 1 ms, 3 iterations", timestep=0.001, edit=_opt(iterations=3)),
)


def main_job_pwm(duration: float) -> NDArray[np.float64]:
    """The PWM commands (counts, shape (ticks, 2)) of the main job at today's settings."""
    spec = RunSpec(plant="coupled", controller="pdc", Ts=TS_S, duration=duration)
    return np.asarray(run_spec(spec).record["pwm"], dtype=float)


@dataclasses.dataclass
class Replay:
    """One open-loop replay through the plant: true joint angles at the ticks, the largest loop
    gap, the actuator inputs it applied per tick, and the model and data it ran on."""

    q: NDArray[np.float64]
    max_gap: float
    iterations: float
    ctrl: NDArray[np.float64]
    nstep: int
    plant: Any
    warning: str = ""


def replay(setting: Setting, pwm: NDArray[np.float64]) -> Replay:
    """Replay ``pwm`` (one row per tick) open loop on the coupled twin with ``setting``."""
    cfg = TwinConfig.from_dict({"physics": {"timestep": setting.timestep}})
    plant = BatchedPlant.from_scene("coupled", cfg)
    setting.edit(plant.model.opt)
    plant.reset()
    n = round(TS_S / setting.timestep)
    q = np.full((len(pwm), plant.n_joints), np.nan)
    ctrl = np.zeros((len(pwm), plant.model.nu))
    gap, warning = 0.0, ""
    niter = []
    try:
        for k, u in enumerate(pwm):
            plant.apply(u)
            ctrl[k] = plant.data.ctrl
            plant.advance(n)
            q[k] = plant.joint_state()[0][0]
            gap = max(gap, float(plant.loop_gap()[0]))
            niter.append(int(np.max(plant.data.solver_niter)))
    except SimulationError as exc:
        warning = str(exc).splitlines()[0][:60]
    iterations = float(np.mean(niter)) if niter else math.nan
    return Replay(q, gap, iterations, ctrl, n, plant, warning)


def physics_seconds(r: Replay) -> float:
    """CPU time (s, this process: ``mj_step`` runs in its one thread, so a shared machine's other
    jobs do not count) of the physics alone: the replay's actuator inputs set per tick and
    ``mj_step(m, d, nstep)``, on a fresh copy of its model (nothing else in the loop)."""
    m = copy.copy(r.plant.model)
    d = mujoco.MjData(m)
    r.plant.reset()  # the replay's initial state (home pose)
    d.qpos[:] = r.plant.data.qpos
    d.qvel[:] = r.plant.data.qvel
    d.act[:] = r.plant.data.act
    mujoco.mj_forward(m, d)
    t0 = time.process_time()
    for c in r.ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d, r.nstep)
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=4 * math.pi, help="replay length (s)")
    ap.add_argument("--repeat", type=int, default=7, help="timed replays per setting (median)")
    ap.add_argument("--md", action="store_true", help="print a Markdown table")
    args = ap.parse_args()
    pwm = main_job_pwm(args.duration)
    replays = [replay(s, pwm) for s in SETTINGS]
    again = replay(SETTINGS[0], pwm)
    if not np.array_equal(again.q, replays[0].q):
        raise SystemExit("today's settings: two replays differ (not deterministic)")
    # timed round-robin: every setting once per round, so a change of load hits them alike
    walls: list[list[float]] = [[] for _ in SETTINGS]
    for _ in range(args.repeat):
        for i, r in enumerate(replays):
            walls[i].append(physics_seconds(r) / (r.nstep * len(r.ctrl)))
    ref = replays[0]
    us0 = statistics.median(walls[0]) * 1e6
    rows = []
    for s, r, w in zip(SETTINGS, replays, walls, strict=True):
        us = statistics.median(w) * 1e6
        dq = r.q - ref.q
        rows.append(
            {
                "name": s.name,
                "us": us,
                "ratio": us / us0,
                "sim": (us / s.timestep) / (us0 / SETTINGS[0].timestep),
                "rmse": float(np.sqrt(np.nanmean(dq**2))),
                "maxdq": float(np.nanmax(np.abs(dq))),
                "identical": bool(np.array_equal(r.q, ref.q)),
                "gap": r.max_gap,
                "niter": r.iterations,
                "warning": r.warning,
            }
        )
    print(
        f"physics alone (CPU time), median of {args.repeat} round-robin replays of {len(pwm)} "
        f"ticks ({args.duration:.3f} s at Ts = {TS_S} s); accuracy against today's settings; load "
        "average (1, 5, 15 min) " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    if args.md:
        print(
            "| setting | µs/step | × today | × today per simulated s | solver iterations "
            "| RMSE q (rad) | max abs dq (rad) | max loop gap (m) | bit-identical | warning |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|:---:|---|")
    for r in rows:
        if args.md:
            print(
                f"| {r['name']} | {r['us']:.1f} | {r['ratio']:.2f} | {r['sim']:.2f} | "
                f"{r['niter']:.2f} | {r['rmse']:.2e} | {r['maxdq']:.2e} | {r['gap']:.2e} | "
                f"{'yes' if r['identical'] else 'no'} | {r['warning'] or '-'} |"
            )
        else:
            print(
                f"{r['name']:<66} {r['us']:7.2f} us/step  x{r['ratio']:.2f}  "
                f"sim-s x{r['sim']:.2f}  it {r['niter']:.2f}  rmse {r['rmse']:.2e}  "
                f"max {r['maxdq']:.2e}  gap {r['gap']:.2e}  "
                f"{'identical' if r['identical'] else ''} {r['warning']}"
            )


if __name__ == "__main__":
    main()
