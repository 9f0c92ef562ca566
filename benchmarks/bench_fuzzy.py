"""Benchmark: the LMI design, the start-up calibration and the main job's loop with ``pdc-lmi``.

Run: ``python benchmarks/bench_fuzzy.py [--repeats 5]``.

* the LMI solve (:func:`controllers.lmi_pdc.design_lmi`, cvxpy + Clarabel) of one joint on the
  shipped robot TS model: over the 8 rule loops (what the tuning solves per candidate and
  joint) and over the premise box's 245 firing vectors; and the bisection of the largest decay
  rate (:func:`controllers.lmi_pdc.max_decay`), medians;
* the start-up calibration (:func:`experiments.self_calibration.calibrate_twin`): the motion's
  simulated duration and the wall time of motion + estimation;
* the main job (coupled twin, 1.5 kg, the ellipse, sensing stages) with ``pdc-lmi`` and with
  ``pid`` against the best alternative: raw ``mj_step`` replaying the voltages each loop applied
  (``d.ctrl`` set, ``mj_step(m, d, steps per tick)``, nothing else), interleaved in this
  process, medians over ``--repeats``; the issue's aim for the new design is loop / raw ≤ 1.5.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from controllers.lmi_pdc import design_lmi, max_decay, robot_ts_model
from experiments.running import build_parts, build_stages
from experiments.self_calibration import calibrate_twin
from experiments.spec import RunSpec
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import run_closed_loop


def _loop(spec: RunSpec) -> tuple[float, np.ndarray, np.ndarray, object]:
    plant, controller, reference = build_parts(spec)
    stages = build_stages(spec)
    t0 = time.perf_counter()
    rec = run_closed_loop(
        plant, controller, reference, duration=spec.duration, Ts=spec.Ts, stages=stages
    )
    return time.perf_counter() - t0, rec["voltage"], rec["q"][0], plant


def _raw(plant: object, volts: np.ndarray, q0: np.ndarray, per_tick: int) -> float:
    p: object = plant
    m, d = p.model, p.data  # type: ignore[attr-defined]
    p.reset(q0)  # type: ignore[attr-defined]
    act = p.index.actuators  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    for v in volts:
        d.ctrl[act] = v
        mujoco.mj_step(m, d, per_tick)
    return time.perf_counter() - t0


def main() -> None:
    """Print the medians and the loop / raw ratios."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    Ts = ARTICLE_TS_ASSUMED_S
    m = robot_ts_model("q1")
    rules = []
    for k in range(args.repeats):
        t0 = time.perf_counter()
        design_lmi(m, decay=0.2 + 0.01 * k, z_ratio=10.0, region="rules")  # new values: no cache
        rules.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    design_lmi(m, decay=0.2, z_ratio=10.0, region="box")
    box = time.perf_counter() - t0
    t0 = time.perf_counter()
    amax = max_decay(m, region="rules", z_ratio=7.0)
    bis = time.perf_counter() - t0
    print(f"LMI design, q1, 8 rule loops: median {statistics.median(rules) * 1e3:.0f} ms")
    print(f"LMI design, q1, premise box (245 loops): {box:.2f} s")
    print(f"largest decay rate (bisection, rule loops): {bis:.2f} s (alpha_max = {amax:.3f})")
    cal = []
    for k in range(args.repeats):
        out = calibrate_twin(TwinConfig(), Ts=Ts, seed=k)
        cal.append(out.wall_s)
    print(
        f"start-up calibration: motion {out.duration_s:.2f} s simulated, motion + estimate "
        f"median {statistics.median(cal):.2f} s wall"
    )
    twin = TwinConfig().to_dict()
    twin["payload"]["mass"] = 1.5
    for name in ("pdc-lmi", "pid"):
        spec = RunSpec(plant="coupled", twin=twin, controller=name, Ts=Ts)
        loops, raws = [], []
        for _ in range(args.repeats):
            wall, volts, q0, plant = _loop(spec)
            per_tick = round(Ts / plant.timestep)  # type: ignore[attr-defined]
            loops.append(wall)
            raws.append(_raw(plant, volts, q0, per_tick))
        lo, ra = statistics.median(loops), statistics.median(raws)
        print(
            f"main job {name:8s}: run_closed_loop {lo:.3f} s, raw mj_step {ra:.3f} s, "
            f"ratio {lo / ra:.2f}x"
        )


if __name__ == "__main__":
    main()
