"""The start-up calibration motion on a twin, its estimate as the controller's belief, its study.

Before therapy the robot moves each joint in turn (the other held where it rests) along a short
path around the pose it starts in (the article's ellipse start): slow ramps both ways
(±:data:`AMPLITUDE_DEG` at :data:`SLOW_DEG_S`), fast ramps both ways (:data:`FAST_DEG_S`) and
steps of half the amplitude both ways — :func:`motion_duration` seconds in all, inside the
ellipse's joint box (so inside the workspace and the safety limits the therapy itself keeps).
The shipped ``pid`` tracks the path, told the NOMINAL twin (it knows nothing yet), its duty
capped at ``pwm_cap`` counts (the test's PWM).  The estimator
(:func:`identification.startup_calibration.estimate_joint`) reads what a real controller reads:
the duty in effect, the encoder angle and the measured current (the twin's armature current
plus a seeded sensor noise of :data:`CURRENT_NOISE_A`), and the datasheet constants.

The belief (:func:`calibrate_twin`) is the nominal twin with the identified dead zone,
resistance, motor constant, Coulomb and viscous friction (one value for both motors, the
inverse-variance mean of the two joints' estimates); what could not be identified keeps its
nominal value and is listed in ``fallback`` (the flag).  The payload and everything else stay
nominal: the calibration does not measure them.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.pid import tuned_pid
from experiments.assemble import assemble
from experiments.outputs import declare
from experiments.reports import markdown_table
from experiments.spec import RunSpec
from experiments.store import writing
from identification.startup_calibration import PARAMETERS, JointEstimate, estimate_joint
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.record import atomic_write_text
from twin.references import ArrayReference, EllipseReference

__all__ = [
    "AMPLITUDE_DEG",
    "CURRENT_NOISE_A",
    "ESTIMATOR_VERSION",
    "CalibrationOutcome",
    "calibrate_specs",
    "calibrate_twin",
    "calibration_study",
    "motion_duration",
]

#: Version of the estimator (:mod:`identification.startup_calibration`) in the keys of stored
#: calibrations (``tune verdict``'s ``calibration.json`` and self-calibrated results): 1 = the
#: static fit (its Coulomb estimate +0.21 N·m biased), 2 = the per-tick model of the sliding joint.
ESTIMATOR_VERSION = 2
#: Half-range of each joint's ramps (deg).
AMPLITUDE_DEG = 10.0
#: Slow and fast ramp speeds (deg/s).
SLOW_DEG_S = 25.0
FAST_DEG_S = 45.0
#: Hold of each step (s).
STEP_HOLD_S = 0.4
#: Standard deviation of the current sensor's noise (A), an assumption (a shunt + 10-bit ADC).
CURRENT_NOISE_A = 0.01
#: Default test PWM cap (counts).
PWM_CAP = 80.0
#: Where each field of the estimate lives in the twin config.
_FIELD = {
    "deadzone": ("driver", "deadzone"),
    "resistance": ("motor", "resistance"),
    "motor_constant": ("motor", "motor_constant"),
    "coulomb": ("friction", "coulomb"),
    "viscous": ("friction", "viscous"),
}
JOINTS = ("q1", "q12")


def _segment() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Knots (s, deg offset) of one joint's path."""
    A = AMPLITUDE_DEG
    pts = [(0.0, 0.0), (0.2, 0.0)]

    def ramp(to: float, v: float) -> None:
        t0, x0 = pts[-1]
        pts.append((t0 + abs(to - x0) / v, to))

    for v in (SLOW_DEG_S, FAST_DEG_S):
        ramp(A, v)
        ramp(-A, v)
        ramp(0.0, v)
    for x in (A / 2, -A / 2, 0.0):
        t0, _ = pts[-1]
        pts.append((t0 + 1e-3, x))
        pts.append((t0 + STEP_HOLD_S, x))
    t, x = np.array(pts).T
    return t, x


def motion_duration() -> float:
    """Duration (s) of the whole calibration motion (both joints)."""
    return float(2 * _segment()[0][-1])


def _path(Ts: float) -> tuple[NDArray, NDArray, list[tuple[float, float]]]:
    ts, xs = _segment()
    T = ts[-1]
    q0 = EllipseReference().joint(np.array([0.0]))[0]
    t = np.arange(0.0, 2 * T + Ts, Ts / 4)
    q = np.tile(q0, (t.size, 1))
    windows = []
    for j in range(2):
        m = (t >= j * T) & (t < (j + 1) * T)
        q[m, j] = q0[j] + np.radians(np.interp(t[m] - j * T, ts, xs))
        windows.append((j * T, (j + 1) * T))
    return t, q, windows


class _Capped:
    """The shipped ``pid`` (told the nominal twin) with its duty capped at ``cap`` counts."""

    def __init__(self, inner: Any, cap: float) -> None:
        self.inner, self.cap = inner, float(cap)

    def reset(self) -> None:
        self.inner.reset()

    def compute(self, t: float, measurement: Any, reference: Any) -> NDArray[np.float64]:
        u = np.asarray(self.inner.compute(t, measurement, reference), dtype=float)
        return np.clip(u, -self.cap, self.cap)


@dataclass
class CalibrationOutcome:
    """A calibration: the record, each joint's estimate, the belief and the fallback flags."""

    record: Any
    joints: dict[str, JointEstimate]
    estimate: dict[str, float]
    se: dict[str, float]
    fallback: dict[str, str]
    belief: TwinConfig
    duration_s: float
    wall_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    def metrics(self, truth: TwinConfig | None = None) -> dict[str, Any]:
        """JSON-ready summary; with ``truth``, the estimation error of every parameter."""
        out: dict[str, Any] = {
            "duration_s": self.duration_s,
            "wall_s": self.wall_s,
            "estimate": self.estimate,
            "se": {k: (v if math.isfinite(v) else None) for k, v in self.se.items()},
            "fallback": self.fallback,
            # what the compensations read (controllers.compensation): dead zone and Coulomb
            "compensation_calibrated": not ({"deadzone", "coulomb"} & set(self.fallback)),
            "joints": {j: e.to_dict() for j, e in self.joints.items()},
        } | self.meta
        if truth is not None:
            td = truth.to_dict()
            out["truth"] = {p: float(td[s][k]) for p, (s, k) in _FIELD.items()}
            out["error"] = {p: self.estimate[p] - out["truth"][p] for p in PARAMETERS}
        return out


def calibrate_twin(
    truth: TwinConfig,
    *,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    seed: int = 0,
    pwm_cap: float = PWM_CAP,
    nominal: TwinConfig | None = None,
) -> CalibrationOutcome:
    """Run the calibration motion on the twin ``truth`` and estimate its parameters.

    Parameters
    ----------
    truth : TwinConfig
        The robot (the controller never reads it: only the record's duty, encoder and current).
    Ts : float
        Control period (s).
    seed : int
        Seed of the twin's sensing and of the current sensor's noise.
    pwm_cap : float
        The test's PWM (counts): the duty never exceeds it.
    nominal : TwinConfig, optional
        The belief before calibration (default the nominal twin, ``TwinConfig()``).
    """
    if not (0 < pwm_cap <= float(truth.driver.pwm_max)):
        raise ConfigError(f"pwm_cap must be in (0, {truth.driver.pwm_max}] counts, got {pwm_cap}")
    t0 = time.perf_counter()
    base = TwinConfig() if nominal is None else nominal
    t, q, windows = _path(Ts)
    T = float(t[-1])
    spec = RunSpec(
        plant="coupled", twin=truth.to_dict(), controller="pid", Ts=Ts, duration=T, seed=seed
    )

    def builder(*, plant: Any, reference: Any, told: Any) -> Any:
        return _Capped(tuned_pid(Ts=Ts, reference=reference, twin_config=base), pwm_cap)

    rec = assemble(
        spec, controller=builder, reference=ArrayReference(t=t, q=q, joint_names=JOINTS)
    ).run()
    rng = np.random.default_rng([seed, 7])
    cur = np.asarray(rec["current"], dtype=float)
    cur = cur + CURRENT_NOISE_A * rng.standard_normal(cur.shape)
    drv, mot = base.driver, base.motor  # datasheet constants: the nominal build
    joints: dict[str, JointEstimate] = {}
    for j, (a, b) in enumerate(windows):
        m = (rec.t >= a) & (rec.t < b)
        joints[JOINTS[j]] = estimate_joint(
            rec.t[m],
            rec["pwm"][m, j],
            rec["q_meas"][m, j],
            cur[m, j],
            supply_voltage=float(drv.supply_voltage),
            pwm_max=float(drv.pwm_max),
            gear_ratio=float(mot.gear_ratio),
            compute_delay=float(base.timing.delay),
        )
    bd = base.to_dict()
    estimate, se, fallback = {}, {}, {}
    for p, (sec, key) in _FIELD.items():
        got = [(e.value[p], e.se[p]) for e in joints.values() if p in e.value]
        if not got:
            estimate[p] = float(bd[sec][key])
            se[p] = math.nan
            fallback[p] = "; ".join(
                f"{j}: {e.missing.get(p, 'not identified')}" for j, e in joints.items()
            )
            continue
        w = np.array([1.0 / max(s, 1e-12) ** 2 for _, s in got])
        v = np.array([x for x, _ in got])
        estimate[p] = float(np.sum(w * v) / np.sum(w))
        se[p] = float(1.0 / math.sqrt(np.sum(w)))
        bd[sec][key] = estimate[p]
    # the belief's breakaway torque is not measured: at least its Coulomb level (a valid twin)
    bd["friction"]["static"] = max(float(bd["friction"]["static"]), estimate["coulomb"])
    return CalibrationOutcome(
        record=rec,
        joints=joints,
        estimate=estimate,
        se=se,
        fallback=fallback,
        belief=TwinConfig.from_dict(bd),
        duration_s=T,
        wall_s=time.perf_counter() - t0,
        meta={"pwm_cap": pwm_cap, "current_noise_a": CURRENT_NOISE_A, "Ts": Ts},
    )


_CACHE: dict[str, CalibrationOutcome] = {}


def calibrated(spec: Any) -> CalibrationOutcome:
    """The start-up calibration of a spec's twin (its seed and Ts; computed once per process).

    A :attr:`experiments.spec.RunSpec.calibrate` spec is told its ``belief``
    (:func:`calibrate_specs`) and the run's ``metrics["calibration"]`` holds its
    :meth:`CalibrationOutcome.metrics`.
    """
    key = json.dumps(
        [spec.twin_config().to_dict(), int(spec.seed), float(spec.Ts)], sort_keys=True, default=str
    )
    out = _CACHE.get(key)
    if out is None:
        if len(_CACHE) > 256:
            _CACHE.clear()
        out = _CACHE[key] = calibrate_twin(spec.twin_config(), Ts=spec.Ts, seed=int(spec.seed))
    return out


def calibrate_specs(specs: RunSpec | Iterable[RunSpec]) -> None:
    """Tell each ``calibrate`` spec of ``specs`` (one spec or several) not yet told its
    start-up calibration's belief (:func:`calibrated`, run once per twin, seed and Ts in a
    process; :meth:`experiments.spec.RunSpec.tell_calibration`); other specs are left as they
    are.  Every runner calls it before it assembles a spec's loop (the spec, a value, runs
    nothing; the calibration runs a closed loop of its own through the assembly)."""
    for spec in (specs,) if isinstance(specs, RunSpec) else specs:
        if not spec.calibration_told:
            spec.tell_calibration(calibrated(spec).belief)


# ---------------------------------------------------------------------------- the study
#: The robustness preset's draws (experiments/sweeps/robustness.toml), uniform.
DRAWS: dict[str, tuple[str, str, float, float]] = {
    "payload": ("payload", "mass", 0.0, 3.0),
    "coulomb": ("friction", "coulomb", 0.42, 0.78),
    "viscous": ("friction", "viscous", 0.035, 0.065),
    "deadzone": ("driver", "deadzone", 0.0, 12.0),
    "motor_constant": ("motor", "motor_constant", 0.05662, 0.06258),
    "resistance": ("motor", "resistance", 2.0041, 2.4494),
    "noise": ("encoder", "noise_counts", 0.0, 1.0),
    "delay": ("timing", "delay", 0.0005, 0.002),
    "jitter": ("timing", "jitter", 0.0, 0.001),
}


def draw_twin(rng: np.random.Generator) -> TwinConfig:
    """One twin of the robustness preset's ranges."""
    d = TwinConfig().to_dict()
    for sec, key, lo, hi in DRAWS.values():
        d[sec][key] = float(rng.uniform(lo, hi))
    return TwinConfig.from_dict(d)


def calibration_study(
    n: int, *, seed: int = 2026, Ts: float = ARTICLE_TS_ASSUMED_S, log: Any = print
) -> dict[str, Any]:
    """Calibrate ``n`` twins drawn from the robustness preset's ranges; the estimation errors.

    Returns per parameter the mean and standard deviation of the error, the p95 of its absolute
    value, the mean reported standard error, the fraction of draws inside ±2 SE, and the
    fallback count.
    """
    if n < 1:
        raise ConfigError(f"the study needs at least 1 draw, got {n}")
    rng = np.random.default_rng(seed)
    rows = []
    t0 = time.perf_counter()
    for k in range(n):
        truth = draw_twin(rng)
        out = calibrate_twin(truth, Ts=Ts, seed=seed + k)
        rows.append(out.metrics(truth))
    summary: dict[str, Any] = {}
    for p in PARAMETERS:
        err = np.array([r["error"][p] for r in rows if p not in r["fallback"]])
        se = np.array([r["se"][p] for r in rows if p not in r["fallback"]])
        tru = np.array([r["truth"][p] for r in rows])
        summary[p] = {
            "identified": int(err.size),
            "fallback": int(n - err.size),
            "truth_range": [float(tru.min()), float(tru.max())],
            "mean_error": float(err.mean()) if err.size else None,
            "std_error": float(err.std()) if err.size else None,
            "p95_abs_error": float(np.percentile(np.abs(err), 95)) if err.size else None,
            "mean_se": float(se.mean()) if se.size else None,
            "within_2se": float(np.mean(np.abs(err) <= 2 * se)) if se.size else None,
        }
    wall = time.perf_counter() - t0
    log(f"calibration study: {n} draws in {wall:.1f} s")
    return {
        "n": n,
        "seed": seed,
        "Ts": Ts,
        "wall_s": wall,
        "motion_s": motion_duration(),
        "summary": summary,
        "draws": rows,
    }


_UNITS = {
    "deadzone": "counts",
    "resistance": "Ω",
    "motor_constant": "N·m/A",
    "coulomb": "N·m",
    "viscous": "N·m·s/rad",
}


def study_markdown(study: dict[str, Any]) -> str:
    """The study's table."""

    def f(v: float | None) -> str:
        return "—" if v is None else f"{v:.4g}"

    rows = [
        [
            f"{p} ({_UNITS[p]})",
            f"{s['truth_range'][0]:.4g}–{s['truth_range'][1]:.4g}",
            f"{s['identified']} / {study['n']}",
            f(s["mean_error"]),
            f(s["std_error"]),
            f(s["p95_abs_error"]),
            f(s["mean_se"]),
            "—" if s["within_2se"] is None else f"{100 * s['within_2se']:.0f} %",
        ]
        for p, s in study["summary"].items()
    ]
    head = (
        f"Start-up calibration over {study['n']} twins of the robustness preset's ranges (seed "
        f"{study['seed']}; motion {study['motion_s']:.1f} s per twin, Ts = {study['Ts']} s):\n\n"
    )
    return head + markdown_table(
        [
            "parameter",
            "drawn range",
            "identified",
            "mean error",
            "std error",
            "p95 |error|",
            "mean reported SE",
            "|error| ≤ 2 SE",
        ],
        rows,
    )


def write_study(out: Path, study: dict[str, Any]) -> None:
    """``calibration_study.{md,json}`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "calibration_study.md", study_markdown(study))
    atomic_write_text(out / "calibration_study.json", json.dumps(study, indent=2) + "\n")


# ---------------------------------------------------------------------------- command line
def register_cli(sub: Any) -> None:
    """Add ``identify startup`` (the calibration study) to the ``identify`` subparsers."""
    p = sub.add_parser(
        "startup",
        help="the start-up self-calibration: its estimation error over Monte-Carlo twins",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--mc", type=int, default=50, help="twins drawn (default 50)")
    p.add_argument("--seed", type=int, default=2026, help="draw seed (default 2026)")
    p.set_defaults(
        func=_cli,
        outputs=declare(
            "calibration_study.md", "calibration_study.json", command="identify startup"
        ),
    )


def _cli(args: Any) -> int:
    if not (1 <= args.mc <= 100_000):
        raise ConfigError(f"--mc must be in 1..100000, got {args.mc}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    with writing(args.outputs(args)):
        study = calibration_study(args.mc, seed=args.seed)
        write_study(Path(args.out), study)
    print(study_markdown(study))
    return 0
