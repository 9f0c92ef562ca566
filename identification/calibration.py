"""Calibration of the bench twin against a recorded actuator response, with ``mujoco.sysid``.

The twin's bench scene (one geared DC motor driving its link) has motor, friction and driver
parameters that the article does not give (``twin.constants`` marks them as assumptions).  This
module fits a chosen subset so that the twin, driven by the recorded PWM sequence, reproduces the
recorded angle.

What ``mujoco.sysid`` does here
-------------------------------
* :class:`mujoco.sysid.Parameter` / ``ParameterDict`` hold the fitted values, bounds and nominals.
* ``ModelSequences`` pairs the bench ``MjSpec`` with the measured control and angle series.
* ``build_residual_fn`` + ``optimize`` (scipy trust-region least squares backend) run the fit;
  every candidate is compiled by applying a :class:`twin.config.TwinConfig` to a fresh spec, so the
  motor and LuGre friction land in MuJoCo's ``dcmotor`` exactly as in the twin.
* ``calculate_intervals`` gives the 95 % confidence half-widths from the Jacobian at the optimum.

What it cannot express, and how it is handled
---------------------------------------------
* **The PWM driver** (dead zone, saturation) sits outside MuJoCo: the plant maps counts to volts
  before ``ctrl``.  A ``custom_rollout`` applies the candidate dead zone to the recorded PWM and
  hands volts to ``sysid_rollout``; the dead zone is a ``sysid.Parameter`` like the others.
* **Zero-order hold at Ts and tick sampling**: the control is expanded to the physics rate as a
  staircase (sysid would interpolate linearly) and a ``modify_residual`` compares the encoder
  angle only at the control ticks, in degrees.
* **The sampling period Ts** of a record whose time base is unknown (the article's TS model) changes
  the number of physics steps per sample, an integer: a finite-difference Jacobian cannot see it.
  It is found by an outer bounded scalar search (``scipy.optimize.minimize_scalar`` over multiples
  of the physics step), each candidate with a full inner ``mujoco.sysid`` fit.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from identification.arx import fit_percent, rmse
from identification.data_io import DataError, IOData
from models import scene_path
from twin.batch import BatchedPlant
from twin.config import DriverConfig, TwinConfig
from twin.control_utils import PlaybackController
from twin.driver import pwm_to_voltage
from twin.errors import RehabTwinError
from twin.loop import ClosedLoop, steps_per_tick
from twin.record import atomic_write_text
from twin.references import ArrayReference
from twin.units import rad_to_deg

try:  # optional extra: mujoco[sysid]
    from mujoco import sysid
except ImportError:  # pragma: no cover
    sysid = None  # type: ignore[assignment]  # the optional extra: checked before each use

__all__ = [
    "CHI2_1_95",
    "DEFAULT_FIT",
    "FITTABLE",
    "PHYSICAL_BOUNDS",
    "CalibrationError",
    "CalibrationResult",
    "calibrate",
    "config_with",
    "k_step_fit",
    "load_calibrated_config",
    "profile_interval",
    "profile_likelihood",
    "simulate_bench",
    "tick_windows",
]

#: χ²₁ 95 % quantile: the likelihood-ratio threshold of a 95 % profile interval.
CHI2_1_95: float = 3.841


class CalibrationError(RehabTwinError, ValueError):
    """Bad calibration request (unknown parameter, unusable data, sysid missing)."""


#: Fittable parameters: ``section.field`` of :class:`TwinConfig` -> (lower, upper) bounds, SI.
FITTABLE: dict[str, tuple[float, float]] = {
    "motor.motor_constant": (0.02, 0.2),  # N·m/A at the motor shaft
    "motor.resistance": (0.5, 10.0),  # ohm
    "motor.rotor_inertia": (1e-6, 5e-4),  # kg·m²
    "friction.coulomb": (0.0, 5.0),  # N·m at the output
    "friction.viscous": (0.0, 2.0),  # N·m·s/rad at the output
    "driver.deadzone": (0.0, 80.0),  # PWM counts
}
#: Physical bounds of the article's actuator class (a 24 V, ~250 W brushed gearmotor, 30:1, rated
#: 120 rpm / 20 N·m / 10.4 A; ``twin.constants``) for what the TS model cannot pin:
#:
#: ``friction.coulomb`` 0.1 … 2.0 N·m at the output (0.5 … 10 % of the 20 N·m stall torque) and
#: ``friction.viscous`` 0.005 … 0.15 N·m·s/rad (0.06 … 1.9 N·m at the 12.6 rad/s no-load speed):
#: the no-load friction torque of a gearmotor is its no-load current times its torque constant;
#: catalogue 24 V brushed gearmotors of this class list no-load currents of 2 … 15 % of the
#: stall current, and 1-stage / 2-stage / 3-stage spur or planetary gearheads maximum
#: efficiencies of about 90 / 81 / 72 % (maxon program catalogue, "planetary gearhead" pages,
#: figures recalled, not re-checked here;
#: the friction loss of a 30:1, 2-stage head is ~ 10-20 % of the transmitted torque under load,
#: less at no load).
#: ``driver.deadzone`` 1 … 10 PWM counts (0.4 … 4 % duty of 8-bit PWM): the minimum duty an
#: H-bridge passes, set by its switching delays and dead time (a few µs against a 50-1000 µs
#: PWM period at 1-20 kHz; BTS7960 / L298-class driver datasheets) and the static friction the
#: motor itself must break; 0 is not physical, above 10 the article's 1275-sample staircase
#: (steps from ±5 counts) would show a stall the TS model does not have.
PHYSICAL_BOUNDS: dict[str, tuple[float, float]] = {
    "friction.coulomb": (0.1, 2.0),
    "friction.viscous": (0.005, 0.15),
    "driver.deadzone": (1.0, 10.0),
}
#: What ``rehabtwin identify calibrate`` fits by default: the assumptions that position data at
#: Ts can see (steady speeds per PWM level, stiction, the dead zone).  The resistance trades off
#: against the motor constant and the viscous term in steady state, so it stays at its rating.
DEFAULT_FIT: tuple[str, ...] = (
    "motor.motor_constant",
    "friction.coulomb",
    "friction.viscous",
    "driver.deadzone",
)


def _require_sysid() -> Any:
    if sysid is None or not hasattr(sysid, "optimize"):
        raise CalibrationError(
            "mujoco.sysid is not available; install the extra: pip install 'mujoco[sysid]==4.0.1'"
        )
    return sysid


def config_with(base: TwinConfig, values: dict[str, float]) -> TwinConfig:
    """Copy of ``base`` with ``values`` (``section.field`` -> value) set.

    When the Coulomb torque changes, the static (breakaway) torque keeps its ratio to it, so the
    LuGre model stays valid (``static >= coulomb``).
    """
    cfg = copy.deepcopy(base)
    for name, v in values.items():
        if name not in FITTABLE:
            raise CalibrationError(f"unknown parameter {name!r}; fittable: {sorted(FITTABLE)}")
        section, fld = name.split(".")
        if name == "friction.coulomb":
            c0 = base.friction.coulomb
            ratio = base.friction.static / c0 if c0 > 0 else 1.0
            cfg.friction.static = float(v) * ratio
        setattr(getattr(cfg, section), fld, float(v))
    cfg.validate()
    return cfg


def _get(cfg: TwinConfig, name: str) -> float:
    section, fld = name.split(".")
    return float(getattr(getattr(cfg, section), fld))


def simulate_bench(
    pwm: NDArray[np.float64],
    Ts: float,
    *,
    config: TwinConfig | None = None,
    q0: float = 0.0,
    name: str = "bench",
    scene: str = "bench",
) -> IOData:
    """Drive the bench twin open loop with ``pwm`` (counts, one per tick) and record the encoder.

    Returns an :class:`IOData` with ``y[k]`` the encoder angle (rad) measured at tick ``k``,
    before ``pwm[k]`` is applied (so ``y[k+1]`` responds to ``u[k]``).  ``scene`` names a
    single-actuator scene of :data:`models.SCENES`.
    """
    pwm = np.asarray(pwm, dtype=float).reshape(-1)
    plant = BatchedPlant.from_scene(scene, config)
    n = pwm.size
    t = np.arange(n, dtype=np.float64) * Ts
    ref = ArrayReference(t=t, q=np.full((n, 1), q0), joint_names=plant.joint_names)
    loop = ClosedLoop(
        plant, PlaybackController(pwm), ref, duration=n * Ts, Ts=Ts, q0=np.array([q0]), single=True
    )
    rec = loop.run()
    return IOData(rec.t, rec["pwm"][:, 0], rec["q_meas"][:, 0], name=name)


def k_step_fit(
    data: IOData,
    Ts: float,
    *,
    k: int = 20,
    config: TwinConfig | None = None,
    scene: str = "bench",
) -> tuple[float, float]:
    """k-step-ahead fit of the bench twin against a record (MATLAB ``compare(data, model, k)``).

    The record is cut into consecutive windows of ``k`` ticks.  Each window starts the twin at the
    recorded angle, with the last interval's mean speed (at rest at the record's start), drives
    it with the recorded PWM and predicts the next ``k`` angles.

    Parameters
    ----------
    data : IOData
        PWM (counts) and angle (rad); ``y[k]`` measured before ``u[k]``.
    Ts : float
        Sampling period (s), a whole multiple of the physics step.
    k : int
        Horizon (ticks), >= 1.
    config : TwinConfig, optional
        The twin (default ``TwinConfig()``).
    scene : str
        Single-actuator scene.

    Returns
    -------
    fit_percent : float
        NRMSE fit (%) of the predicted angles over all windows.
    rmse_deg : float
        Their RMSE (deg).
    """

    if int(k) != k or k < 1:
        raise CalibrationError(f"k must be a positive number of ticks, got {k}")
    plant = BatchedPlant.from_scene(scene, config)
    nstep = steps_per_tick(Ts, plant.timestep)
    dadr = int(plant.index.dadr[0])
    y, u = data.y, data.u
    pred, meas = [], []
    for s0 in range(0, len(data) - 1, int(k)):
        s1 = min(s0 + int(k), len(data) - 1)
        plant.reset(np.array([y[s0]]))
        plant.data.qvel[dadr] = 0.0 if s0 == 0 else (y[s0] - y[s0 - 1]) / Ts
        mujoco.mj_forward(plant.model, plant.data)
        plant.invalidate_forward()
        for i in range(s0, s1):
            plant.apply(np.array([u[i]]))
            plant.advance(nstep)
            pred.append(float(plant.measure()[0, 0]))
            meas.append(float(y[i + 1]))
    yp, ym = rad_to_deg(np.array(pred)), rad_to_deg(np.array(meas))
    return fit_percent(ym, yp), rmse(ym, yp)


@dataclass
class CalibrationResult:
    """Fitted parameters and how well the calibrated twin reproduces the record.

    Attributes
    ----------
    config : TwinConfig
        The base config with the fitted values.
    values, nominal, ci95 : dict
        Fitted value, starting value and 95 % confidence half-width per parameter (SI / counts).
    Ts : float
        Sampling period used (fitted when the search was requested).
    fit_percent : float
        NRMSE fit (%) of the calibrated twin's free-run angle against the record.
    rmse_deg : float
        RMSE of the same (deg).
    fit_percent_nominal, rmse_deg_nominal : float
        The same for the uncalibrated twin.
    fit_percent_windows, rmse_deg_windows : float
        Fit and RMSE over the fitting windows (each started from the record, ``chunk`` ticks
        long, motion after the first tick); equal to the free-run values for one window.
    """

    config: TwinConfig
    values: dict[str, float]
    nominal: dict[str, float]
    ci95: dict[str, float]
    Ts: float
    fit_percent: float
    rmse_deg: float
    fit_percent_nominal: float
    rmse_deg_nominal: float
    y_fit_deg: NDArray[np.float64]
    fit_percent_windows: float = float("nan")
    rmse_deg_windows: float = float("nan")
    chunk: int = 0
    ts_search: list[tuple[float, float]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (without the simulated series)."""
        return {
            "values": self.values,
            "nominal": self.nominal,
            "ci95": self.ci95,
            "Ts": self.Ts,
            "fit_percent": self.fit_percent,
            "rmse_deg": self.rmse_deg,
            "fit_percent_nominal": self.fit_percent_nominal,
            "rmse_deg_nominal": self.rmse_deg_nominal,
            "fit_percent_windows": self.fit_percent_windows,
            "rmse_deg_windows": self.rmse_deg_windows,
            "chunk": self.chunk,
            "ts_search": [list(p) for p in self.ts_search],
            "config": self.config.to_dict(),
            "meta": self.meta,
        }

    def save_config(self, path: str | os.PathLike[str]) -> Path:
        """Write the calibrated :class:`TwinConfig` as JSON (``TwinConfig.to_dict`` layout)."""
        path = Path(path)
        atomic_write_text(path, json.dumps(self.config.to_dict(), indent=2) + "\n")
        return path


def load_calibrated_config(path: str | os.PathLike[str]) -> TwinConfig:
    """Load a config written by :meth:`CalibrationResult.save_config`.

    Use it as ``BatchedPlant.from_scene("bench", load_calibrated_config(path))``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no calibrated config at {str(path)!r}")
    return TwinConfig.from_dict(json.loads(path.read_text(encoding="utf-8")))


def tick_windows(n: int, chunk: int | None) -> list[tuple[int, int]]:
    """Equal-length tick windows ``[s0, s1)`` covering ``0 .. n-1`` (the last one overlaps)."""
    if chunk is None or chunk <= 0 or chunk >= n:
        return [(0, n)]
    if chunk < 3:
        raise CalibrationError(f"chunk must be >= 3 ticks, got {chunk}")
    starts = list(range(0, n - chunk + 1, chunk))
    if starts[-1] + chunk < n:
        starts.append(n - chunk)
    return [(s0, s0 + chunk) for s0 in starts]


class _BenchProblem:
    """One inner mujoco.sysid fit at a fixed Ts."""

    def __init__(
        self,
        data: IOData,
        base: TwinConfig,
        fit: tuple[str, ...],
        Ts: float,
        chunk: int | None = None,
        bounds: dict[str, tuple[float, float]] | None = None,
    ) -> None:
        sid = _require_sysid()
        self.sid, self.data, self.base, self.fit, self.Ts = sid, data, base, fit, Ts
        self.path = str(scene_path("bench"))
        dt = base.physics.timestep
        self.nstep = round(Ts / dt)
        if self.nstep < 1 or abs(self.nstep * dt - Ts) > 1e-9 * Ts:
            raise CalibrationError(
                f"Ts = {Ts} s is not a whole multiple of the physics step {dt} s"
            )
        self.dt = dt
        spec = self._spec(base)
        model = spec.compile()
        self.windows = tick_windows(len(data), chunk)
        self.burn_in = 1 if len(self.windows) > 1 else 0
        controls, meas, inits, names = [], [], [], []
        y = data.y
        for s0, s1 in self.windows:
            m = s1 - s0
            times = np.arange(m * self.nstep) * dt
            ctrl = np.repeat(data.u[s0:s1], self.nstep)[:, None]
            controls.append(sid.TimeSeries.from_control_names(times, ctrl, model))
            meas.append(
                sid.TimeSeries.from_names(
                    np.arange(m) * Ts, y[s0:s1, None], model, names=["q1_pos"]
                )
            )
            # at rest at the start of the record; else the last interval's mean speed
            qd0 = 0.0 if s0 == 0 else (y[s0] - y[s0 - 1]) / Ts
            inits.append(
                sid.create_initial_state(model, qpos=np.array([y[s0]]), qvel=np.array([qd0]))
            )
            names.append(f"ticks_{s0}_{s1}")
        self.sequences = sid.ModelSequences(
            "bench", spec, names, inits, controls, meas, allow_missing_sensors=True
        )
        self.qpos_col = int(model.jnt_qposadr[model.joint("q1").id])
        self.params = sid.ParameterDict()
        for name in fit:
            lo, hi = (bounds or FITTABLE)[name] if name in (bounds or {}) else FITTABLE[name]
            nom = min(max(_get(base, name), lo), hi)
            self.params.add(sid.Parameter(name, nom, lo, hi))
        self.params.move_off_bounds()

    def _spec(self, cfg: TwinConfig) -> mujoco.MjSpec:
        spec = mujoco.MjSpec.from_file(self.path)
        cfg.apply(spec)
        return spec

    def config_of(self, params: Any) -> TwinConfig:
        return config_with(self.base, {n: float(params[n].value[0]) for n in self.fit})

    def build_model(self, params: Any, spec: mujoco.MjSpec) -> mujoco.MjModel:
        return self._spec(self.config_of(params)).compile()

    def custom_rollout(self, models, datas, control_signal, initial_states, param_dicts, **maps):
        controls = []
        n_chunks = len(self.windows)
        for i, ctrl in enumerate(control_signal):
            cfg = self.config_of(param_dicts[min(i // n_chunks, len(param_dicts) - 1)])
            volts = pwm_to_voltage(ctrl.data, cfg.driver)
            controls.append(self.sid.TimeSeries(ctrl.times, volts, ctrl.signal_mapping))
        return self.sid.sysid_rollout(
            models=models,
            datas=datas,
            control_signal=controls,
            initial_states=initial_states,
            rollout_signal_mapping=maps["rollout_signal_mapping"],
            rollout_state_mapping=maps["rollout_state_mapping"],
            ctrl_mapping=maps["ctrl_mapping"],
        )

    def modify_residual(self, params, pred, meas, model, return_pred_all, state=None):
        # State row j is the state after step j + 1 (mjSTATE_FULLPHYSICS: time, qpos, ...), so
        # tick k >= 1 is row k*nstep - 1.  The sensor rows lag one physics step (sensors are
        # evaluated before the integration of each step), hence the state, not the sensor.
        n = meas.data.shape[0]
        rows = np.arange(1, n) * self.nstep - 1
        q_pred = np.asarray(state)[rows, 1 + self.qpos_col]
        q_meas = meas.data[1:, 0]
        if self.burn_in:
            # multiple shooting: the window's initial speed is only estimated (and the bristle
            # and current states start at zero), which mostly shows in the first tick; compare
            # the motion after it, both series re-referenced to their value at tick 1
            q_pred = q_pred[1:] - q_pred[0]
            q_meas = q_meas[1:] - q_meas[0]
        res = rad_to_deg(q_pred - q_meas)
        t = meas.times[1 + self.burn_in :]
        pred_ts = self.sid.TimeSeries(t, q_pred[:, None], meas.signal_mapping)
        meas_ts = self.sid.TimeSeries(t, q_meas[:, None], meas.signal_mapping)
        return res, pred_ts, meas_ts

    def _residual_fn(self) -> Any:
        return self.sid.build_residual_fn(
            models_sequences=[self.sequences],
            build_model=self.build_model,
            custom_rollout=self.custom_rollout,
            modify_residual=self.modify_residual,
            resample_true=False,
            n_threads=1,
        )

    def sse_at(self, values: dict[str, float]) -> tuple[float, int]:
        """Sum of squared window residuals (deg²) and their count with the fitted parameters
        at ``values`` (no optimisation)."""
        params = self.params.copy()
        params.update_from_vector(np.array([values[n] for n in self.fit], dtype=float))
        res, _, _ = self._residual_fn()(params.as_vector(), params)
        r = np.concatenate(res)
        return float(np.dot(r, r)), int(r.size)

    def run(self, max_iters: int) -> tuple[Any, Any, float]:
        residual_fn = self.sid.build_residual_fn(
            models_sequences=[self.sequences],
            build_model=self.build_model,
            custom_rollout=self.custom_rollout,
            modify_residual=self.modify_residual,
            resample_true=False,
            n_threads=1,
        )
        # optimize() cannot pass a verbosity to its scipy backend (the name is taken by its own
        # flag), and the backend prints every iteration: keep stdout clean.
        with contextlib.redirect_stdout(io.StringIO()):
            opt_params, result = self.sid.optimize(
                self.params,
                residual_fn,
                optimizer="scipy",
                verbose=False,
                max_iters=max_iters,
                x_scale="jac",
                xtol=1e-10,
                ftol=1e-10,
                gtol=1e-10,
            )
        res, _, _ = residual_fn(opt_params.as_vector(), opt_params)
        cost = float(np.sum(np.concatenate(res) ** 2))
        self.residual_star = res
        return opt_params, result, cost


def profile_interval(
    cost: Any,
    value: float,
    n: int,
    *,
    scale: float,
    bounds: tuple[float, float] = (-math.inf, math.inf),
    level: float = CHI2_1_95,
    max_doublings: int = 30,
) -> tuple[float, float]:
    """A profile-likelihood interval of one parameter from its profile cost.

    The residuals are read as i.i.d. Gaussian with variance ``cost(value) / n``, so the
    likelihood ratio of a value ``v`` is ``LR(v) = n ln(cost(v) / cost(value))``; the interval
    is the connected set around ``value`` with ``LR ≤ level`` (χ²₁: 3.841 for 95 %).  Each end
    is bracketed by doubling steps of ``scale`` outward and found by Brent's method; an end that
    does not cross ``level`` before its bound IS the bound.

    Parameters
    ----------
    cost : callable
        ``v -> `` the profile's sum of squared residuals (the other parameters re-fitted, or
        held: the caller's choice).
    value : float
        The optimum (the profile's minimum).
    n : int
        Number of residuals.
    scale : float
        First step outward (> 0; the Wald half-width is a good one).
    bounds : (float, float)
        Where the parameter may go.
    level : float
        Likelihood-ratio threshold.

    Returns
    -------
    (float, float)
        The interval's ends.
    """
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"profile_interval: scale must be positive and finite, got {scale}")
    c0 = float(cost(value))

    def lr(v: float) -> float:
        return n * math.log(float(cost(v)) / c0) - level

    ends = []
    for sign, bound in ((-1.0, bounds[0]), (1.0, bounds[1])):
        inner, step, end = value, scale, math.nan  # nan: no crossing within the doublings
        for _ in range(max_doublings):
            outer = value + sign * step
            at_bound = (outer - bound) * sign >= 0
            if at_bound:
                outer = bound
            if lr(outer) > 0:
                end = scipy.optimize.brentq(
                    lr, min(inner, outer), max(inner, outer), xtol=1e-12 * max(1.0, abs(value))
                )
                break
            if at_bound:
                end = bound
                break
            inner, step = outer, 2.0 * step
        ends.append(float(end))
    return ends[0], ends[1]


def profile_likelihood(
    data: IOData,
    name: str,
    value: float,
    *,
    base_config: TwinConfig,
    fit: tuple[str, ...] = (),
    Ts: float,
    chunk: int | None,
    bounds: dict[str, tuple[float, float]] | None = None,
    scale: float,
    max_iters: int = 10,
) -> dict[str, Any]:
    """The 95 % profile-likelihood interval of parameter ``name`` of a bench calibration.

    At each value of ``name`` the other parameters in ``fit`` are re-fitted (the profile); with
    none, the cost is the window residuals at that value (a one-parameter fit's profile is its
    cost).  The cost is :func:`calibrate`'s: the multiple-shooting residuals (deg) over
    ``chunk``-tick windows of ``data`` at ``Ts``.

    Returns
    -------
    dict
        ``interval`` ((lo, hi)), ``value``, ``n`` (residuals), ``sse_min`` (deg²), ``others``.
    """
    others = tuple(f for f in fit if f != name)
    b = {**FITTABLE, **(bounds or {})}
    lo, hi = b[name]
    scaled = IOData(np.arange(len(data), dtype=np.float64) * Ts, data.u, data.y, data.name)
    count = [0]

    def cost(v: float) -> float:
        cfg = config_with(base_config, {name: v})
        if others:
            prob = _BenchProblem(scaled, cfg, others, Ts, chunk, {k: b[k] for k in others})
            _, _, c = prob.run(max_iters)
            count[0] = sum(np.asarray(r).size for r in prob.residual_star)
            return c
        prob = _BenchProblem(scaled, cfg, (name,), Ts, chunk, {name: (lo, hi)})
        c, count[0] = prob.sse_at({name: v})
        return c

    sse_min = cost(value)
    interval = profile_interval(cost, value, count[0], scale=scale, bounds=(lo, hi))
    return {
        "interval": interval,
        "value": value,
        "n": count[0],
        "sse_min": sse_min,
        "others": list(others),
    }


def calibrate(
    data: IOData,
    *,
    base_config: TwinConfig | None = None,
    fit: tuple[str, ...] = DEFAULT_FIT,
    Ts: float | None = None,
    ts_bounds: tuple[float, float] | None = None,
    max_iters: int = 30,
    chunk: int | None = None,
    log: Any = None,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> CalibrationResult:
    """Fit bench-twin parameters so that the twin reproduces ``data``.

    Parameters
    ----------
    data : IOData
        Recorded PWM (counts) and encoder angle (rad) on a regular time base; ``y[k]`` is
        measured before ``u[k]`` is applied.
    base_config : TwinConfig, optional
        Starting point and the values of everything not fitted (default ``TwinConfig()``).
    fit : tuple of str
        Parameters to fit, keys of :data:`FITTABLE`.
    Ts : float, optional
        Sampling period; default the record's.  Ignored when ``ts_bounds`` is given.
    ts_bounds : (float, float), optional
        Search Ts in this range (s) instead: for records whose time base is unknown.
    max_iters : int
        Function-evaluation budget of each inner least-squares fit.
    chunk : int, optional
        Multiple shooting: compare the twin with the record over windows of ``chunk`` ticks,
        each started from the recorded angle (and the last interval's mean speed), instead of
        one free run over the whole record.  An integrating actuator accumulates every small
        model error in a long free run (a drift at zero PWM the twin cannot have, say); windows
        keep the fit about the local response.  ``None`` or 0: one window.
    log : callable, optional
        Called with a progress line after each inner fit of the Ts search.
    bounds : dict, optional
        Bounds (SI / counts) that replace :data:`FITTABLE`'s for the named parameters, e.g.
        :data:`PHYSICAL_BOUNDS`; each must lie inside :data:`FITTABLE`'s.

    Returns
    -------
    CalibrationResult
    """
    _require_sysid()
    base = TwinConfig() if base_config is None else copy.deepcopy(base_config)
    _check_fit_request(fit, bounds)
    data.require(20, "calibration")
    if np.ptp(data.u) == 0:
        raise DataError("the PWM record is constant: it cannot excite the twin")
    dt = base.physics.timestep
    search: list[tuple[float, float]] = []

    def fit_at(ts: float):
        scaled = IOData(np.arange(len(data), dtype=np.float64) * ts, data.u, data.y, data.name)
        prob = _BenchProblem(scaled, base, tuple(fit), ts, chunk, bounds)
        return prob, *prob.run(max_iters)

    if ts_bounds is not None:
        (prob, opt_params, result, _), ts_used = _search_ts(fit_at, ts_bounds, dt, search, log)
    else:
        ts_used = data.Ts if Ts is None else float(Ts)
        prob, opt_params, result, _ = fit_at(ts_used)

    sid = prob.sid
    _, intervals = sid.calculate_intervals(prob.residual_star, np.asarray(result.jac))
    names = list(prob.fit)
    values = {n: float(opt_params[n].value[0]) for n in names}
    nominal = {n: _get(base, n) for n in names}
    ci = {n: float(intervals[i]) for i, n in enumerate(names)}
    cfg = config_with(base, values)

    def free_run(c: TwinConfig) -> NDArray[np.float64]:
        sim = simulate_bench(data.u, ts_used, config=c, q0=float(data.y[0]))
        return sim.y_deg

    wm, wp = _window_fit(prob, data)
    y_fit = free_run(cfg)
    y_nom = free_run(base)
    y_meas = data.y_deg
    return CalibrationResult(
        config=cfg,
        values=values,
        nominal=nominal,
        ci95=ci,
        Ts=ts_used,
        fit_percent=fit_percent(y_meas[1:], y_fit[1:]),
        rmse_deg=rmse(y_meas[1:], y_fit[1:]),
        fit_percent_nominal=fit_percent(y_meas[1:], y_nom[1:]),
        rmse_deg_nominal=rmse(y_meas[1:], y_nom[1:]),
        y_fit_deg=y_fit,
        fit_percent_windows=fit_percent(wm, wp),
        rmse_deg_windows=rmse(wm, wp),
        chunk=len(data) if chunk is None or chunk <= 0 else int(min(chunk, len(data))),
        ts_search=sorted(search),
        meta={
            "method": "mujoco.sysid.optimize (scipy least_squares, x_scale='jac'), "
            "custom_rollout (PWM driver), modify_residual (tick sampling, deg)",
            "ts_search": "scipy.optimize.minimize_scalar over multiples of the physics step"
            if ts_bounds is not None
            else None,
            "fit": names,
            "n_samples": len(data),
            "record": data.name,
            "driver_model": DriverConfig.__doc__.splitlines()[0] if DriverConfig.__doc__ else "",
        },
    )


def _check_fit_request(fit: tuple[str, ...], bounds: dict[str, tuple[float, float]] | None) -> None:
    """The parameters to fit are :data:`FITTABLE`'s (at least one) and each bound lies inside
    its :data:`FITTABLE` range with lo < hi."""
    unknown = [f for f in fit if f not in FITTABLE]
    if unknown or not fit:
        raise CalibrationError(f"unknown or no parameters {unknown}; fittable: {sorted(FITTABLE)}")
    for k, (lo, hi) in (bounds or {}).items():
        if k not in FITTABLE or not (FITTABLE[k][0] <= lo < hi <= FITTABLE[k][1]):
            raise CalibrationError(
                f"bounds for {k!r} must lie inside {FITTABLE.get(k)} with lo < hi, got {(lo, hi)}"
            )


def _search_ts(
    fit_at: Any,
    ts_bounds: tuple[float, float],
    dt: float,
    search: list[tuple[float, float]],
    log: Any,
) -> tuple[tuple[Any, ...], float]:
    """Search the sampling period over the multiples of the physics step ``dt`` (s) inside
    ``ts_bounds`` (s): a bounded scalar search on the fit's cost, then an integer local search.

    Each period tried is appended to ``search`` as ``(Ts s, cost deg^2)``.  Returns the best
    fit (``fit_at``'s tuple) and its period, s.
    """
    lo, hi = sorted(float(v) for v in ts_bounds)
    m_lo, m_hi = max(1, math.ceil(lo / dt - 1e-9)), math.floor(hi / dt + 1e-9)
    if m_lo > m_hi:
        raise CalibrationError(f"no multiple of the physics step {dt} s lies in {ts_bounds}")
    cache: dict[int, tuple] = {}

    def cost_of(m_float: float) -> float:
        m = round(m_float)
        if m not in cache:
            cache[m] = fit_at(m * dt)
            search.append((m * dt, cache[m][3]))
            if log is not None:
                log(f"  Ts = {m * dt:.4g} s: cost {cache[m][3]:.6g} deg^2")
        return cache[m][3]

    scipy.optimize.minimize_scalar(
        cost_of, bounds=(m_lo, m_hi), method="bounded", options={"xatol": 0.5, "maxiter": 12}
    )
    # the bounded search works on a rounded objective: finish with an integer local search
    m_best = min(cache, key=lambda m: cache[m][3])
    while True:
        for m in (m_best - 1, m_best + 1):
            if m_lo <= m <= m_hi:
                cost_of(m)
        m_new = min(cache, key=lambda m: cache[m][3])
        if m_new == m_best:
            break
        m_best = m_new
    return cache[m_best], m_best * dt


def _window_fit(prob: Any, data: IOData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fit over the windows at the optimum: the measured angles and the prediction
    (record + residual), deg, of every window, concatenated."""
    win_pred, win_meas = [], []
    b = prob.burn_in
    for (s0, s1), r in zip(prob.windows, prob.residual_star, strict=True):
        meas_w = data.y_deg[s0 + 1 + b : s1] - (data.y_deg[s0 + 1] if b else 0.0)
        win_meas.append(meas_w)
        win_pred.append(meas_w + np.asarray(r).ravel())
    return np.concatenate(win_meas), np.concatenate(win_pred)
