"""The article's sampling period Ts, estimated from the evidence the project has.

The article never states Ts.  Its TS model (:meth:`identification.ts_model.TSModel.article`) is a
discrete-time model, so two of its numbers carry a time scale once a physical quantity is put
beside them:

A. **Rated speed** (independent of every twin assumption).  Blended over its rules along its own
   response to an identification staircase, the model is an integrator with one mechanical pole:
   a least-squares fit of the per-sample velocity ``v(k) = theta(k) - theta(k-1)``,
   ``v(k+1) = p v(k) + b u(k) + c``, gives ``p`` ~ 0.61 and ``b`` ~ 0.021 deg/sample/count.  Its
   steady speed at full PWM is ``b * 255 / (1 - p)`` deg/sample; equating it with the rated
   120 rpm = 720 deg/s (a gearmotor's no-load rating is measured through its gearbox, and at
   steady speed the link's inertia does not load the motor) gives ``Ts = b 255 / ((1 - p) 720)``.
B. **Electromechanical time constant** (depends on the twin's assumed rotor inertia).  The twin's
   bench, simulated at a candidate Ts and fitted the same way, has a pole ``p_twin(Ts)`` that falls
   with Ts (``~ exp(-Ts / tau)``, ``tau = J / (K^2 / R + b)``) and a per-sample gain
   ``b_twin(Ts)`` that grows with it; the Ts where each equals the TS model's is an estimate.

Two more pieces of evidence are not recomputed here (they are slow or need ``controllers``):

C. the calibration of the bench twin to the TS model with Ts free
   (``rehabtwin identify calibrate --from-article``, ``docs/identification.md``), and
D. the article's printed RMSE tables (5 and 7) evaluated at candidate periods
   (``rehabtwin identify ts --tables``; :mod:`experiments.sampling_runs`).

``docs/sampling_period.md`` collects the four and the settled value
(:data:`twin.constants.ARTICLE_TS_ASSUMED_S`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from identification.calibration import simulate_bench
from identification.excitation import staircase
from identification.ts_model import TSModel
from models import SCENES
from twin import constants as C
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.units import PWM_MAX

__all__ = [
    "TsEstimate",
    "assumed_period",
    "bench_velocity_arx",
    "combine_bounds",
    "estimate_ts",
    "free_run_evidence",
    "rated_speed_evidence",
    "time_constant_evidence",
    "velocity_arx",
]

#: Rated no-load output speed (deg/s) [A] §3.1: 120 rpm.
RATED_SPEED_DEG_S: float = C.NO_LOAD_SPEED_RPM * 6.0
#: Relative tolerance of a gearmotor's rated no-load speed (data sheets: +-10 %), which widens
#: the rated-speed estimate into its interval.
RATED_SPEED_TOLERANCE: float = 0.10


def velocity_arx(theta: ArrayLike, u: ArrayLike) -> tuple[float, float, float]:
    """Least-squares per-sample velocity model ``v(k+1) = p v(k) + b u(k) + c``.

    Parameters
    ----------
    theta : array_like, shape (N + 1,)
        Angles ``theta(0) … theta(N)`` (deg), ``theta(k+1)`` responding to ``u(k)``.
    u : array_like, shape (N,)
        Inputs (PWM counts).

    Returns
    -------
    p : float
        Mechanical pole (per sample).
    b : float
        Input gain (deg per sample per count).
    c : float
        Drift (deg per sample).
    """
    y = np.asarray(theta, dtype=float).reshape(-1)
    uu = np.asarray(u, dtype=float).reshape(-1)
    if y.size != uu.size + 1 or uu.size < 10:
        raise ValueError(f"need theta of N + 1 and u of N >= 10 samples, got {y.size}, {uu.size}")
    v = np.diff(y)  # v[k] = theta(k+1) - theta(k), responds to u(k)
    Phi = np.column_stack([v[:-1], uu[1:], np.ones(v.size - 1)])
    coef, *_ = np.linalg.lstsq(Phi, v[1:], rcond=None)
    return float(coef[0]), float(coef[1]), float(coef[2])


def rated_speed_evidence(
    model: TSModel | None = None,
    *,
    excitation_ts: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05),
    seeds: tuple[int, ...] = (0, 1, 2),
    n: int = 1275,
    speed_deg_s: float = RATED_SPEED_DEG_S,
) -> dict[str, Any]:
    """Evidence A: Ts from the blended model's full-PWM speed and the rated 120 rpm.

    The "operating range" is the model's own response to the identification staircase
    (:func:`identification.excitation.staircase`, 1 275 samples as in the article); the staircase
    is sized for a period (``excitation_ts``) and a seed, so every combination is one variant.

    Returns
    -------
    dict
        ``variants`` (one row per excitation: Ts used to size it, seed, p, b, c, Ts estimate),
        ``Ts`` (median, s), ``spread`` (min, max over the variants, s), ``p`` and ``b`` (medians).
    """
    model = TSModel.article() if model is None else model
    rows = []
    for ts_x in excitation_ts:
        for seed in seeds:
            u = staircase(n, ts_x, seed=seed)
            y = model.simulate(u, 0.0)
            if not np.isfinite(y).all():
                raise ValueError(f"the model diverged on the staircase (Ts {ts_x}, seed {seed})")
            p, b, c = velocity_arx(y, u)
            rows.append(
                {
                    "excitation_ts": ts_x,
                    "seed": seed,
                    "p": p,
                    "b": b,
                    "c": c,
                    "Ts": b * PWM_MAX / ((1.0 - p) * speed_deg_s),
                }
            )
    ts = np.array([r["Ts"] for r in rows])
    return {
        "variants": rows,
        "Ts": float(np.median(ts)),
        "spread": (float(ts.min()), float(ts.max())),
        "p": float(np.median([r["p"] for r in rows])),
        "b": float(np.median([r["b"] for r in rows])),
    }


def free_run_evidence(
    model: TSModel | None = None,
    *,
    excitation_ts: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05),
    seeds: tuple[int, ...] = (0, 1, 2),
    n: int = 1275,
    n_run: int = 400,
    speed_deg_s: float = RATED_SPEED_DEG_S,
    tolerance: float = RATED_SPEED_TOLERANCE,
) -> dict[str, Any]:
    """Lower bounds on Ts from the model's own full-PWM runs and the rated no-load speed.

    From rest, the model driven at ``u = +255`` and ``u = −255`` moves at most ``v_max`` deg per
    sample while its angle stays inside the universe it was driven over by the identification
    staircases (the range of its responses to the variants of :func:`rated_speed_evidence`).  A
    joint at full PWM runs no faster than its no-load speed, so ``Ts ≥ v_max / speed``: at the
    rated 120 rpm (``bound_nominal``) and at the fastest motor the rating's tolerance allows,
    ``speed (1 + tolerance)`` (``bound``, the weaker one, which the interval uses).

    Returns
    -------
    dict
        ``universe`` (deg, min and max), and per direction ``"+255"`` / ``"-255"``: ``v_max``
        (deg/sample), ``bound`` and ``bound_nominal`` (s).
    """
    model = TSModel.article() if model is None else model
    lo, hi = math.inf, -math.inf
    for ts_x in excitation_ts:
        for seed in seeds:
            y = model.simulate(staircase(n, ts_x, seed=seed), 0.0)
            lo, hi = min(lo, float(np.min(y))), max(hi, float(np.max(y)))
    out: dict[str, Any] = {"universe": (lo, hi)}
    for u0 in (PWM_MAX, -PWM_MAX):
        y = model.simulate(np.full(n_run, float(u0)), 0.0)
        inside = (y[:-1] >= lo) & (y[:-1] <= hi) & (y[1:] >= lo) & (y[1:] <= hi)
        v = np.abs(np.diff(y))[inside & np.isfinite(np.diff(y))]
        if v.size == 0:
            raise ValueError(f"the model's run at u = {u0:+g} leaves its universe at once")
        vmax = float(v.max())
        out[f"{u0:+.0f}"] = {
            "v_max": vmax,
            "bound": vmax / (speed_deg_s * (1.0 + tolerance)),
            "bound_nominal": vmax / speed_deg_s,
        }
    return out


def combine_bounds(
    evidence: dict[str, tuple[str, float, float]],
) -> tuple[tuple[float, float], dict[str, str]]:
    """The interval a table of Ts evidence allows (s), and which entry sets each end.

    Each entry is ``(kind, low, high)``: ``"lower"`` a lower bound whose weakest value (rating
    tolerance included) is ``low``; ``"upper"`` an upper bound whose weakest value is ``high``;
    ``"estimate"`` a value range that depends on an assumption.  Bounds combine as bounds do:
    the interval's lower end is the LARGEST lower bound, its upper end the SMALLEST upper bound;
    with no upper bound, the largest estimate closes it (an estimate, not a bound: stated in
    the second return value).

    Raises
    ------
    ValueError
        No lower bound; an unknown kind; bounds that exclude each other (lower end above the
        upper end).
    """
    kinds = {"lower", "upper", "estimate"}
    bad = [k for k, v in evidence.items() if v[0] not in kinds]
    if bad:
        raise ValueError(f"unknown evidence kind in {bad}; valid: {sorted(kinds)}")
    lowers = {k: v[1] for k, v in evidence.items() if v[0] == "lower"}
    uppers = {k: v[2] for k, v in evidence.items() if v[0] == "upper"}
    if not lowers:
        raise ValueError("no lower bound on Ts in the evidence")
    lo_key = max(lowers, key=lambda k: lowers[k])
    why = {"lower": f"largest lower bound: {lo_key}"}
    if uppers:
        hi_key = min(uppers, key=lambda k: uppers[k])
        hi = uppers[hi_key]
        why["upper"] = f"smallest upper bound: {hi_key}"
    else:
        est = {k: v[2] for k, v in evidence.items() if v[0] == "estimate"}
        if not est:
            raise ValueError("neither an upper bound nor an estimate closes the interval")
        hi_key = max(est, key=lambda k: est[k])
        hi = est[hi_key]
        why["upper"] = f"no upper bound; the largest estimate: {hi_key}"
    lo = lowers[lo_key]
    if lo > hi:
        raise ValueError(f"the evidence excludes every Ts: lower end {lo} s > upper end {hi} s")
    return (lo, hi), why


def assumed_period(
    evidence: dict[str, tuple[str, float, float]], multiple_of: tuple[float, ...]
) -> float:
    """The assumed Ts (s) by the stated rule: the smallest whole multiple of every period in
    ``multiple_of`` (their least common multiple, on a 1 µs grid) that satisfies every lower
    bound of ``evidence`` at the NOMINAL rating (each ``"lower"`` entry's ``high`` value), the
    rating's tolerance not leaned on.

    Parameters
    ----------
    evidence : dict
        ``name -> (kind, low, high)`` as in :func:`combine_bounds`.
    multiple_of : tuple of float
        Periods (s) the result must be a whole multiple of: the physics step and the supervisor's
        own period (``twin.supervisor.schedule``).

    Raises
    ------
    ValueError
        No lower bound, or a period that is not positive or not on the 1 µs grid.
    """
    nominal = [v[2] for v in evidence.values() if v[0] == "lower"]
    if not nominal:
        raise ValueError("no lower bound on Ts in the evidence")
    us = [round(p * 1e6) for p in multiple_of]
    if not us or any(
        u <= 0 or abs(u - p * 1e6) > 1e-6 for u, p in zip(us, multiple_of, strict=True)
    ):
        raise ValueError(f"multiple_of: positive periods on a 1 us grid (s), got {multiple_of}")
    step = math.lcm(*us)
    return math.ceil(max(nominal) * 1e6 / step - 1e-9) * step / 1e6


def bench_velocity_arx(
    Ts: float,
    *,
    config: TwinConfig | None = None,
    n: int = 600,
    seed: int = 0,
    scene: str = "bench",
) -> tuple[float, float, float]:
    """The bench twin at period ``Ts`` on a staircase, fitted by :func:`velocity_arx` (deg)."""
    u = staircase(n, Ts, seed=seed)
    data = simulate_bench(u, Ts, config=config, scene=scene)
    th = np.append(data.y_deg, np.nan)[: n + 1]
    # y[k] is measured before u[k]: theta(0..n-1) respond to u(0..n-2)
    return velocity_arx(th[:n], u[: n - 1])


def _crossing(x: NDArray[np.float64], f: NDArray[np.float64], target: float) -> float:
    """First ``x`` where ``f`` crosses ``target`` (linear interpolation); NaN if it never does."""
    d = f - target
    for i in range(len(x) - 1):
        if d[i] == 0.0:
            return float(x[i])
        if d[i] * d[i + 1] < 0.0:
            return float(x[i] + (x[i + 1] - x[i]) * d[i] / (d[i] - d[i + 1]))
    return float("nan")


def time_constant_evidence(
    p_ts: float,
    b_ts: float,
    *,
    config: TwinConfig | None = None,
    grid: tuple[float, ...] = (0.010, 0.015, 0.020, 0.025, 0.030, 0.040, 0.050),
    scene: str = "bench",
) -> dict[str, Any]:
    """Evidence B: the Ts at which the bench twin's pole and gain equal the TS model's.

    Parameters
    ----------
    p_ts, b_ts : float
        The TS model's blended pole and gain (deg/sample/count), from
        :func:`rated_speed_evidence`.
    config : TwinConfig, optional
        The twin (default ``TwinConfig()``: the assumed rotor inertia, the rated motor).
    grid : tuple of float
        Candidate periods (s), each a whole multiple of the physics step.
    scene : str
        Bench scene to simulate.

    Returns
    -------
    dict
        ``grid`` rows (Ts, p_twin, b_twin), ``Ts_pole`` and ``Ts_gain`` (s, NaN when the grid
        does not bracket the TS model's value), ``tau`` (closed-form electromechanical time
        constant J / (K^2 / R + b_visc) of the scene, s) and ``Ts_pole_closed_form`` =
        ``-tau ln p_ts``.
    """

    cfg = TwinConfig() if config is None else config
    rows = []
    for ts in grid:
        p, b, _ = bench_velocity_arx(ts, config=cfg, scene=scene)
        rows.append({"Ts": ts, "p_twin": p, "b_twin": b})
    x = np.array(grid, dtype=float)
    plant = BatchedPlant.from_scene(scene, cfg)
    J = float(plant.index.joint_inertia[0, 0])  # the bench: crank + carried links + rotor
    K, R = cfg.motor.output_constant, cfg.motor.resistance
    visc = cfg.friction.viscous if cfg.friction.enabled else 0.0
    tau = J / (K * K / R + visc)
    return {
        "grid": rows,
        "Ts_pole": _crossing(x, np.array([r["p_twin"] for r in rows]), p_ts),
        "Ts_gain": _crossing(x, np.array([r["b_twin"] for r in rows]), b_ts),
        "inertia": J,
        "tau": tau,
        "Ts_pole_closed_form": -tau * math.log(p_ts),
    }


@dataclass
class TsEstimate:
    """The settled sampling period and its evidence.

    Attributes
    ----------
    Ts : float
        The assumed period (s) by :func:`assumed_period`: the smallest whole multiple of the
        physics step and of the supervisor's period at or above every lower bound at the
        nominal rating (A and the free runs, as computed here).
    interval : (float, float)
        Interval (s): the rated-speed variants widened by the rated-speed tolerance.
    evidence : list of dict
        One row per piece of evidence: ``name``, ``Ts`` (s), ``interval`` (s or None), ``note``.
    detail : dict
        The raw outputs of :func:`rated_speed_evidence` and :func:`time_constant_evidence`.
    """

    Ts: float
    interval: tuple[float, float]
    evidence: list[dict[str, Any]] = field(default_factory=list)
    detail: dict[str, Any] = field(default_factory=dict)

    def markdown(self) -> str:
        """The evidence as a Markdown table."""
        lines = ["| evidence | Ts (s) | interval (s) | note |", "|---|---|---|---|"]
        for e in self.evidence:
            iv = e.get("interval")
            ivs = f"{iv[0]:.4f} – {iv[1]:.4f}" if iv else "—"
            ts = "—" if not math.isfinite(e["Ts"]) else f"{e['Ts']:.4f}"
            lines.append(f"| {e['name']} | {ts} | {ivs} | {e['note']} |")
        lines.append(
            f"| **assumed** (the rule) | **{self.Ts:.4f}** | — | the smallest whole multiple of "
            f"the {C.PHYSICS_TIMESTEP} s physics step and the supervisor's period at or above "
            "every lower bound at the nominal rating (identification.sampling.assumed_period) |"
        )
        (lo, hi), why = combine_bounds(C.ARTICLE_TS_EVIDENCE_S)
        lines.append(
            f"| **interval** (bounds combined) | — | {lo:.4f} – {hi:.4f} | {why['lower']}; "
            f"{why['upper']} (twin.constants.ARTICLE_TS_EVIDENCE_S) |"
        )
        return "\n".join(lines)


def _snap(ts: float, dt: float) -> float:
    return round(ts / dt) * dt


def estimate_ts(
    model: TSModel | None = None,
    *,
    config: TwinConfig | None = None,
    with_twin: bool = True,
    grid: tuple[float, ...] = (0.010, 0.015, 0.020, 0.025, 0.030, 0.040, 0.050),
) -> TsEstimate:
    """Estimate the article's Ts (evidence A, and B unless ``with_twin`` is False).

    The assumed value follows the stated rule (:func:`assumed_period`) from the lower bounds
    computed here (A and the two free runs, at the nominal rating), on the physics step and the
    supervisor's default period: both use only the article's model and its motor rating.  B
    depends on the twin's assumed inertia (the reflected rotor is
    58 % of it) and is reported beside it for both benches (``bench_q1``, ``bench_q12``: the
    joint inertias d11, d22 of the coupled robot).

    Returns
    -------
    TsEstimate
    """
    dt = C.PHYSICS_TIMESTEP
    a = rated_speed_evidence(model)
    lo, hi = a["spread"]
    interval = (
        _snap(lo * (1.0 - RATED_SPEED_TOLERANCE), dt),
        _snap(hi * (1.0 + RATED_SPEED_TOLERANCE), dt),
    )
    ev = [
        {
            "name": "A: blended TS model at full PWM = rated 120 rpm",
            "Ts": a["Ts"],
            "interval": a["spread"],
            "note": f"p = {a['p']:.3f}, b = {a['b']:.4f} deg/sample/count; "
            f"{len(a['variants'])} staircases",
        }
    ]
    detail: dict[str, Any] = {"rated_speed": a}
    fr = free_run_evidence(model)
    detail["free_run"] = fr
    for key in ("+255", "-255"):
        ev.append(
            {
                "name": f"free run at {key}: {fr[key]['v_max']:.2f} deg/sample (lower bound)",
                "Ts": fr[key]["bound_nominal"],
                "interval": (fr[key]["bound"], fr[key]["bound_nominal"]),
                "note": f"Ts >= v / no-load speed: {fr[key]['bound']:.4f} s at 120 rpm "
                f"+{RATED_SPEED_TOLERANCE:.0%}, {fr[key]['bound_nominal']:.4f} s at 120 rpm",
            }
        )
    if with_twin:
        for scene in [s for s in ("bench_q1", "bench_q12") if s in SCENES]:
            b = time_constant_evidence(a["p"], a["b"], config=config, grid=grid, scene=scene)
            detail[f"time_constant_{scene}"] = b
            ev.append(
                {
                    "name": f"B: twin pole = TS pole ({scene}, J = {b['inertia']:.4f} kg·m²)",
                    "Ts": b["Ts_pole"],
                    "interval": None,
                    "note": f"closed form -tau ln p = {b['Ts_pole_closed_form']:.4f} s "
                    f"(tau = {b['tau'] * 1e3:.1f} ms)",
                }
            )
            ev.append(
                {
                    "name": f"B: twin gain = TS gain ({scene})",
                    "Ts": b["Ts_gain"],
                    "interval": None,
                    "note": "per-sample deg/count of the velocity fit",
                }
            )
    from twin.supervisor import SupervisorConfig

    lowers: dict[str, tuple[str, float, float]] = {
        e["name"]: ("lower", float(e["interval"][0]), float(e["interval"][1]))
        for e in ev
        if e["interval"] is not None
    }
    Ts = assumed_period(lowers, (dt, SupervisorConfig().period))
    return TsEstimate(Ts=Ts, interval=interval, evidence=ev, detail=detail)
