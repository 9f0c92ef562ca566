"""Safety monitor: limits with documented defaults, checked on a run record over a time window.

:func:`assess` compares a record with :class:`SafetyLimits` and returns a JSON-ready dict with one
entry per violated limit (name, first time, worst value, limit, unit).  All limits but one are
safety flags: the run's numbers stay meaningful, but the robot would have done something it must
not.  The loop-closure gap is a physics-validity bound: a run that exceeds it is INVALID (its
RMSE means nothing); :class:`twin.loop.ClosedLoop` raises
:class:`~twin.errors.PhysicsInvalidError` as soon as it happens, and :func:`assess` reports
``"valid": false`` for a record that contains it.

Default limits and their sources
--------------------------------
workspace_radii
    The handle stays inside the annulus that inverse kinematics accepts,
    :meth:`twin.kinematics.Geometry.reachable_radii` of the default links (l1 = 0.2 m,
    l3 + l5 = 0.3 m) with the IK singularity margin ``cos(q2) >= 0.05``: 0.1007 m .. 0.4998 m
    (computed, not stored: this text and the README are checked against it by
    ``tests/test_readme_commands.py``); outside it the parallelogram is at or near a flattened
    (singular) configuration.
coupler_angle_max
    ``|q12 - q1| <= 1.4 rad``: the range of the coupler pin in ``models/parallelogram/robot.xml``
    (the mechanism is singular at pi/2).
joint_range
    Per actuated joint ``(low, high)`` in rad; none by default (the article states no joint
    limits), set it for a physical robot's end stops.
handle_speed_max
    0.25 m/s: the "reduced speed" of ISO 10218-1:2011 §5.6 for a robot near a person (the
    article's ellipse needs at most 0.11 m/s).  The limit governs the motion the ROBOT drives,
    so :func:`assess` (check ``robot_driven_speed``) and the fault campaign
    (``experiments.fault_campaign``) compare the same quantity with it,
    :func:`robot_driven_handle_speed`: the true handle speed at the instants (the ticks, and
    every physics substep where the record has the fault probe) at which the motors deliver
    more than :data:`ROBOT_POWER_MIN` into the linkage.  A patient's own motion (a tremor, a
    pull of the stopped robot) is judged by the hand force, the workspace and the arm's joint
    loads instead; the TRUE handle speed stays reported, ``observed["handle_speed"]``, as an
    observed value and not a check.  Without a patient nothing but the motors moves the handle:
    its speed peaks while the motors push it (at a peak the acceleration is zero and the
    motors deliver the friction's power, >= 0.5 W), so there the two peaks coincide.  A record
    without the motor torque (no power to judge) is checked on the true speed, named
    ``handle_speed`` (conservative).
current_peak_max
    10.4 A, the rated current of the article's motor (§3.1, :data:`twin.constants.I_STALL`): the
    stall current at 24 V, the largest the supply drives through a standing motor.  Compared with
    the PEAK ``|i|``: a larger current only flows when the motor is driven against its own
    back-EMF (plugging, or a load forcing it backwards).  Continuous (RMS, thermal) loading is
    judged by the winding temperature, which integrates ``i² R`` through the thermal model; the
    article gives no continuous current rating.
winding_temperature_max
    100 °C: the motor's insulation class is not given, so the lowest common class is assumed,
    class A (105 °C, IEC 60085), at the average-winding (resistance method) limit IEC 60034-1
    allows it, 40 °C ambient + 60 K rise = 100 °C.  The twin's thermal model gives that average
    winding temperature.
saturation_fraction_max
    0.05 [S]: more than 5 % of the ticks with a joint at full-scale PWM means the controller's
    linear design no longer describes the loop.  A tick is saturated when ``|u| >= pwm_max`` at
    the driver's input (the ``saturated`` channel, :func:`twin.driver.is_saturated`), whichever
    layer clipped: a controller that clips at 255 itself still shows saturation.
interaction_force_quasi_static_max, interaction_force_transient_max
    140 N and 280 N: the force of the robot on the patient's hand (``interaction_force``, the
    force sensor at the grip), against the maximum permissible forces of ISO/TS 15066:2016
    Annex A, Table A.2, body region "hands and fingers" (quasi-static contact 140 N; transient
    contact twice the quasi-static value).  They are pain-onset / minor-injury thresholds of an
    unintended contact with a healthy adult, the only standardised body-region values; a therapy
    session must stay far below them, so they are upper bounds, not comfort levels.  The
    quasi-static check is on the force averaged over a sliding ``quasi_static_window_s`` (0.5 s
    [S]: a sustained push), the transient check on the instantaneous peak.
arm_range_margin
    0.0873 rad (5 degrees) [S]: the patient's shoulder and elbow must stay that far inside their
    anatomical ranges (:data:`twin.patient.SHOULDER_RANGE`, :data:`twin.patient.ELBOW_RANGE`,
    AAOS normal ranges, ``models/arm/README.md``); a robot that pushes an arm to its end of range
    loads the joint capsule.
shoulder_torque_max, elbow_torque_max
    16 N·m each: the largest ``|J_handᵀ F|`` the robot's hand force may impose on the patient's
    shoulder / elbow (``arm_interaction_torque``; the metrics ``peak_shoulder_torque_nm``,
    ``peak_elbow_torque_nm``), half [S] the smaller of the two mean isometric maximal voluntary
    torques of the paretic arm reported by Ekstrand, Lexell & Brogårdh 2015 (J Rehabil Med
    47:706, 45 adults, mild-moderate paresis > 6 months post-stroke; shoulder abduction and elbow
    flexion; 32 N·m = the abstract's SEM 3.0 N·m / 9.4 %).  No passive joint-load tolerance of
    the elbow or shoulder is standardised; a robot imposing half the patient's own maximal
    strength is already a strong, unrequested load.  Reasoning in ``models/arm/README.md``.
loop_gap_max
    1e-5 m (validity; also the bound of ``hand_gap``, the patient's hand tied to the handle):
    the loop-closure constraint of the coupled twin holds its pin to < 1e-6 m
    at the default 0.5 ms step on the ellipse (2.9e-7 m with a 5 kg payload); ten times the
    worst tolerated value is far below any geometric error worth reporting, and far above the
    solver's noise.  See :data:`twin.config.MAX_STABLE_TIMESTEP`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twin import constants as C
from twin.errors import ConfigError, MetricsError
from twin.kinematics import DEFAULT_GEOMETRY, jacobian
from twin.patient import ELBOW_RANGE, SHOULDER_RANGE
from twin.record import RunRecord
from twin.units import PWM_MAX

__all__ = [
    "ARM_TORQUE_LIMIT",
    "PARETIC_MVC_NM",
    "ROBOT_POWER_MIN",
    "SafetyLimits",
    "assess",
    "robot_driven_handle_speed",
    "robot_driven_speed",
    "robot_power",
    "saturation_mask",
    "window_mask",
]

_R_MIN, _R_MAX = DEFAULT_GEOMETRY.reachable_radii()

#: Mean isometric maximal voluntary torque of the paretic arm (N m): the smaller of shoulder
#: abduction and elbow flexion in Ekstrand, Lexell & Brogårdh 2015, J Rehabil Med 47:706 (45
#: adults > 6 months post-stroke), read from the abstract's SEM 3.0 N m = 9.4 % of the mean.
PARETIC_MVC_NM = 3.0 / 0.094
#: Fraction [S] of :data:`PARETIC_MVC_NM` the robot may impose on a joint.
ARM_TORQUE_FRACTION = 0.5
#: Default ``shoulder_torque_max`` / ``elbow_torque_max`` (N m), rounded to 16 N m.
ARM_TORQUE_LIMIT = float(round(ARM_TORQUE_FRACTION * PARETIC_MVC_NM))


#: Mechanical power (W) the motors must deliver into the linkage, ``sum_i tau_i qd_i`` (``tau``
#: the motor torque at the joint, after the gearbox), for the motion at that instant to count as
#: robot-driven (:func:`robot_driven_speed`).  0.1 W is 0.4 N of push along the motion at the
#: 0.25 m/s limit, a fifth of the linkage's 2-4 N of friction at the handle: a motion at the
#: limit that the robot drives (friction alone takes >= 0.5 W) is never below it, while a
#: stopped (0 W), short-braked or damping (< 0 W) robot moved by the arm always is.
ROBOT_POWER_MIN = 0.1


def robot_power(tau: NDArray[np.float64], qd: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mechanical power the motors deliver into the linkage (W): ``sum_i tau_i qd_i`` over the
    last axis (``tau`` N m at the joints after the gearbox, ``qd`` rad/s, same shape)."""
    return np.sum(np.asarray(tau, dtype=float) * np.asarray(qd, dtype=float), axis=-1)


def robot_driven_speed(
    speed: NDArray[np.float64],
    tau: NDArray[np.float64],
    qd: NDArray[np.float64],
    power_min: float = ROBOT_POWER_MIN,
) -> NDArray[np.float64]:
    """The handle speed of robot-driven motion (m/s): ``speed`` where the motors deliver more
    than ``power_min`` W into the linkage (:func:`robot_power` of ``tau`` N m and ``qd``
    rad/s, ``(..., n_joints)``), 0 where they do not (a stopped, braking or yielding robot
    moved by the arm: patient-driven motion)."""
    return np.where(robot_power(tau, qd) > power_min, np.asarray(speed, dtype=float), 0.0)


@dataclass(kw_only=True)
class SafetyLimits:
    """Limits a run must respect (SI units; ``None`` disables a check).

    Attributes
    ----------
    workspace_radii : tuple of float or None
        ``(r_min, r_max)`` of the handle's distance from the motor axes (m).
    coupler_angle_max : float or None
        Largest ``|q12 - q1|`` (rad).
    joint_range : dict of str to (float, float)
        ``{joint: (low, high)}`` of the true joint angles (rad); empty: no check.
    handle_speed_max : float or None
        Largest handle speed (m/s).
    current_peak_max : float or None
        Largest ``|i|`` of any motor (A).
    winding_temperature_max : float or None
        Largest winding temperature (°C).
    saturation_fraction_max : float or None
        Largest fraction of ticks with a joint saturated at the driver (1).
    interaction_force_quasi_static_max : float or None
        Largest sliding-mean ``|interaction_force|`` on the patient's hand (N).
    interaction_force_transient_max : float or None
        Largest instantaneous ``|interaction_force|`` (N).
    quasi_static_window_s : float
        Window of the quasi-static mean (s).
    arm_range_margin : float or None
        Smallest distance of the patient's joints from their range ends (rad).
    shoulder_torque_max, elbow_torque_max : float or None
        Largest ``|J_handᵀ F|`` the hand force imposes on the patient's shoulder / elbow (N m).
    loop_gap_max : float
        Validity bound of the loop-closure gap (m); exceeding it makes the run invalid.
    force_override : bool
        Allow hand-force limits above ISO/TS 15066's (140 N quasi-static, 280 N transient);
        without it such a limit is refused.  A lower, per-patient value needs no override.
    """

    workspace_radii: tuple[float, float] | None = (_R_MIN, _R_MAX)
    coupler_angle_max: float | None = 1.4
    joint_range: dict[str, tuple[float, float]] = field(default_factory=dict)
    handle_speed_max: float | None = 0.25
    current_peak_max: float | None = C.I_STALL
    winding_temperature_max: float | None = 100.0
    saturation_fraction_max: float | None = 0.05
    interaction_force_quasi_static_max: float | None = 140.0
    interaction_force_transient_max: float | None = 280.0
    quasi_static_window_s: float = 0.5
    arm_range_margin: float | None = 0.0873
    shoulder_torque_max: float | None = ARM_TORQUE_LIMIT
    elbow_torque_max: float | None = ARM_TORQUE_LIMIT
    loop_gap_max: float = 1e-5
    force_override: bool = False

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a limit that is not a finite positive number."""

        def number(name: str, v: Any, *, allow_zero: bool = False) -> None:
            ok = (
                isinstance(v, int | float)
                and not isinstance(v, bool)
                and math.isfinite(v)
                and (v >= 0 if allow_zero else v > 0)
            )
            if not ok:
                bound = ">= 0" if allow_zero else "> 0"
                raise ConfigError(f"limits.{name} must be a finite number {bound}, got {v!r}")

        positive = (
            "coupler_angle_max",
            "handle_speed_max",
            "current_peak_max",
            "interaction_force_quasi_static_max",
            "interaction_force_transient_max",
        )
        for name in positive:
            if getattr(self, name) is not None:
                number(name, getattr(self, name))
        if self.winding_temperature_max is not None:
            v = self.winding_temperature_max
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"limits.winding_temperature_max must be finite, got {v!r}")
        if self.saturation_fraction_max is not None:
            number("saturation_fraction_max", self.saturation_fraction_max, allow_zero=True)
        number("loop_gap_max", self.loop_gap_max)
        if not isinstance(self.force_override, bool):
            raise ConfigError(
                f"limits.force_override must be true or false, got {self.force_override!r}"
            )
        iso = {
            "interaction_force_quasi_static_max": 140.0,
            "interaction_force_transient_max": 280.0,
        }
        for name, cap in iso.items():
            v = getattr(self, name)
            if v is not None and v > cap and not self.force_override:
                raise ConfigError(
                    f"limits.{name} = {v} N is above ISO/TS 15066's {cap:g} N for the hand; a "
                    "higher limit needs limits.force_override = true"
                )
        number("quasi_static_window_s", self.quasi_static_window_s)
        if self.arm_range_margin is not None:
            number("arm_range_margin", self.arm_range_margin, allow_zero=True)
        for name in ("shoulder_torque_max", "elbow_torque_max"):
            if getattr(self, name) is not None:
                number(name, getattr(self, name))
        if self.workspace_radii is not None:
            r = tuple(self.workspace_radii)
            if len(r) != 2:
                raise ConfigError(f"limits.workspace_radii must be (r_min, r_max) m, got {r!r}")
            number("workspace_radii[0]", r[0], allow_zero=True)
            number("workspace_radii[1]", r[1])
            if not r[0] < r[1]:
                raise ConfigError(f"limits.workspace_radii needs r_min < r_max, got {r!r}")
        if not isinstance(self.joint_range, dict):
            raise ConfigError(
                f"limits.joint_range must map joint -> (low, high), got {self.joint_range!r}"
            )
        for joint, rng in self.joint_range.items():
            lo_hi = tuple(rng)
            if (
                len(lo_hi) != 2
                or not all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in lo_hi
                )
                or not lo_hi[0] < lo_hi[1]
            ):
                raise ConfigError(
                    f"limits.joint_range[{joint!r}] must be (low, high) rad with low < high, "
                    f"got {rng!r}"
                )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists)."""
        d = dataclasses.asdict(self)
        if d["workspace_radii"] is not None:
            d["workspace_radii"] = list(d["workspace_radii"])
        d["joint_range"] = {j: list(r) for j, r in d["joint_range"].items()}
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "<limits>") -> SafetyLimits:
        """Limits from a dict (missing keys keep their defaults), validated.

        Raises
        ------
        ConfigError
            On an unknown key (the valid ones are listed) or an invalid value.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: limits must be a mapping, got {data!r}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"{source}: unknown limit(s) {unknown}; valid keys: {names}")
        kwargs = dict(data)
        if kwargs.get("workspace_radii") is not None:
            kwargs["workspace_radii"] = tuple(kwargs["workspace_radii"])
        if "joint_range" in kwargs and isinstance(kwargs["joint_range"], dict):
            kwargs["joint_range"] = {j: tuple(r) for j, r in kwargs["joint_range"].items()}
        out = cls(**kwargs)
        try:
            out.validate()
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{source}: {exc}") from None
        return out


# ---------------------------------------------------------------------- windows and channels


def window_mask(
    record: RunRecord, start: float = 0.0, stop: float | None = None
) -> NDArray[np.bool_]:
    """Ticks ``t`` with ``start <= t < stop`` (s; ``stop=None``: to the end).

    Raises
    ------
    MetricsError
        If the bounds are not finite, ``stop <= start``, or the window holds no tick.
    """
    if not math.isfinite(start) or (stop is not None and not math.isfinite(stop)):
        raise MetricsError(
            f"window bounds must be finite seconds, got start={start!r}, stop={stop!r}"
        )
    if stop is not None and stop <= start:
        raise MetricsError(f"window needs start < stop, got [{start}, {stop}) s")
    sel = record.t >= start
    if stop is not None:
        sel &= record.t < stop
    if not sel.any():
        span = f"[{record.t[0]:.6g}, {record.t[-1]:.6g}] s" if len(record) else "no ticks"
        raise MetricsError(
            f"window [{start}, {'end' if stop is None else stop}) s holds no tick of the record "
            f"({span})"
        )
    return sel


def saturation_mask(record: RunRecord) -> NDArray[np.bool_] | None:
    """Per tick and joint: ``|u| >= pwm_max`` at the driver input (None without a ``pwm``).

    Uses the record's ``saturated`` channel (the plant's driver) when present, else the ``pwm``
    channel against the config's ``driver.pwm_max`` (the article's 255 without a config).
    """
    if "saturated" in record:
        return np.asarray(record["saturated"], dtype=bool)
    if "pwm" not in record:
        return None
    cfg = record.meta.get("plant_config") or {}
    pwm_max = float(cfg.get("driver", {}).get("pwm_max", PWM_MAX))
    return np.abs(record["pwm"]) >= pwm_max


def handle_speed(record: RunRecord) -> NDArray[np.float64] | None:
    """Handle speed (m/s) per tick, ``|J(q) qd|`` from the true joint channels (coupled only)."""
    if not ("q" in record and "qd" in record and "handle_xy" in record):
        return None
    names = record.joint_names
    if "q1" not in names or "q12" not in names:
        return None
    i1, i12 = names.index("q1"), names.index("q12")
    q, qd = record["q"], record["qd"]
    J = jacobian(q[..., i1], q[..., i12])
    v = J @ np.stack([qd[..., i1], qd[..., i12]], axis=-1)[..., None]
    return np.linalg.norm(v[..., 0], axis=-1)


def robot_driven_handle_speed(record: RunRecord) -> NDArray[np.float64] | None:
    """Handle speed of robot-driven motion (m/s) per tick (None without a handle or without the
    ``motor_torque`` channel).

    The larger of the tick's :func:`robot_driven_speed` (of :func:`handle_speed`,
    ``motor_torque`` and ``qd``) and, where the record has it with a finite value, the substep
    probe ``fault_peak_robot_speed`` (:class:`twin.faults.FaultInjector`: the same judgement at
    every physics substep of the tick, from the first fault onset on).  The quantity the
    speed limit judges, in :func:`assess` and in ``experiments.fault_campaign`` alike.
    """
    speed = handle_speed(record)
    if speed is None or "motor_torque" not in record:
        return None
    tick = robot_driven_speed(speed, record["motor_torque"], record["qd"])
    if "fault_peak_robot_speed" not in record:
        return tick
    sub = np.asarray(record["fault_peak_robot_speed"], dtype=float)
    return np.fmax(tick, np.where(np.isfinite(sub), sub, -np.inf))


def sliding_mean(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Mean of the last ``n`` samples at each sample (fewer at the start), shape of ``x``."""
    c = np.cumsum(np.concatenate([[0.0], np.asarray(x, dtype=float)]))
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - n, 0)
    return (c[i] - c[lo]) / (i - lo)


def _per_tick(x: NDArray[Any], reduce: str) -> NDArray[Any]:
    x = np.asarray(x, dtype=float).reshape(len(x), -1)
    return x.max(axis=1) if reduce == "max" else x.min(axis=1)


def _violation(
    name: str,
    t: NDArray[np.float64],
    value: NDArray[np.float64],
    limit: float,
    unit: str,
    *,
    upper: bool = True,
) -> tuple[dict[str, Any] | None, float]:
    """``value`` per tick (already reduced); a violation dict or None, and the worst value."""
    worst = float(np.nanmax(value)) if upper else float(np.nanmin(value))
    bad = ~(value <= limit) if upper else ~(value >= limit)
    if not bad.any():
        return None, worst
    if np.isnan(value).any():
        worst = float("nan")
    return {
        "name": name,
        "first_time_s": float(t[np.flatnonzero(bad)[0]]),
        "worst": worst,
        "limit": float(limit),
        "unit": unit,
    }, worst


def assess(
    record: RunRecord,
    limits: SafetyLimits | None = None,
    *,
    start: float = 0.0,
    stop: float | None = None,
) -> dict[str, Any]:
    """Check a record against safety limits over the window ``[start, stop)`` (s).

    A check runs only where the record has its channels (the TS model has no current, the bench
    no handle); ``checked`` lists the ones that ran, ``observed`` their worst values.

    Parameters
    ----------
    record : RunRecord
        One twin's record (split a batched record first: :func:`twin.batch.split_record`).
    limits : SafetyLimits, optional
        Default :class:`SafetyLimits()`.
    start, stop : float
        Window (s), the same as the metrics' (:func:`twin.metrics.summary`).

    Returns
    -------
    dict
        ``{"valid": bool, "violations": [{"name", "first_time_s", "worst", "limit", "unit"}],
        "checked": [...], "observed": {name: worst}, "window": {"start_s", "stop_s"},
        "limits": {...}}``; ``valid`` is False when the loop-gap bound is exceeded (or the
        record's run failed as physically invalid).
    """
    limits = limits if limits is not None else SafetyLimits()
    limits.validate()
    sel = window_mask(record, start, stop)
    checks = _Checks(record.t[sel])
    valid = _check_validity(checks, record, sel, limits)
    _check_geometry(checks, record, sel, limits)
    _check_drive(checks, record, sel, limits)
    _check_patient(checks, record, sel, limits)
    if record.meta.get("invalid"):  # the run stopped on the validity bound (twin.loop)
        valid = False
    return {
        "valid": bool(valid),
        "violations": checks.violations,
        "checked": checks.checked,
        "observed": checks.observed,
        "window": {"start_s": float(start), "stop_s": None if stop is None else float(stop)},
        "limits": limits.to_dict(),
    }


@dataclass
class _Checks:
    """The checks of one window, in the order they ran: their names, worst values and
    violations (``t``: the window's tick times, s)."""

    t: NDArray[np.float64]
    violations: list[dict[str, Any]] = field(default_factory=list)
    observed: dict[str, float] = field(default_factory=dict)
    checked: list[str] = field(default_factory=list)

    def check(
        self, name: str, value: NDArray[Any], limit: float, unit: str, upper: bool = True
    ) -> bool:
        """One check of a per-tick value against its limit (``upper``: an upper bound);
        returns whether it held."""
        v, worst = _violation(name, self.t, value, limit, unit, upper=upper)
        self.checked.append(name)
        self.observed[name] = worst
        if v is not None:
            self.violations.append(v)
        return v is None


def _check_validity(
    checks: _Checks, record: RunRecord, sel: NDArray[np.bool_], limits: SafetyLimits
) -> bool:
    """The physics' validity: the loop-closure gap and the patient's hand gap, m.  Returns
    whether both held (True where the record has neither)."""
    valid = True
    if "loop_gap" in record:
        valid = checks.check(
            "loop_gap", _per_tick(record["loop_gap"][sel], "max"), limits.loop_gap_max, "m"
        )
    if "hand_gap" in record:  # the patient's hand tied to the handle: the same validity bound
        gap = _per_tick(record["hand_gap"][sel], "max")
        valid = checks.check("hand_gap", gap, limits.loop_gap_max, "m") and valid
    return valid


def _check_geometry(
    checks: _Checks, record: RunRecord, sel: NDArray[np.bool_], limits: SafetyLimits
) -> None:
    """Where the robot is: the handle's workspace radii (m), the coupler angle and the joint
    ranges (rad)."""
    if limits.workspace_radii is not None and "handle_xy" in record:
        r = np.linalg.norm(np.asarray(record["handle_xy"][sel]), axis=-1)
        lo, hi = limits.workspace_radii
        checks.check("workspace_radius_min", _per_tick(r, "min"), lo, "m", upper=False)
        checks.check("workspace_radius_max", _per_tick(r, "max"), hi, "m")
    names = record.joint_names
    q = record["q"] if "q" in record else (record["q_meas"] if "q_meas" in record else None)
    if limits.coupler_angle_max is not None and q is not None and {"q1", "q12"} <= set(names):
        rel = np.abs(q[sel][..., names.index("q12")] - q[sel][..., names.index("q1")])
        checks.check("coupler_angle", _per_tick(rel, "max"), limits.coupler_angle_max, "rad")
    for joint, (lo, hi) in limits.joint_range.items():
        if q is None or joint not in names:
            continue
        qj = q[sel][..., names.index(joint)]
        checks.check(f"joint_range_low:{joint}", _per_tick(qj, "min"), lo, "rad", upper=False)
        checks.check(f"joint_range_high:{joint}", _per_tick(qj, "max"), hi, "rad")


def _check_drive(
    checks: _Checks, record: RunRecord, sel: NDArray[np.bool_], limits: SafetyLimits
) -> None:
    """How hard it is driven: the speed of robot-driven motion (m/s; the true handle speed
    observed beside it), peak current (A), winding temperature (degC) and the fraction of
    ticks the PWM saturates."""
    speed = handle_speed(record)
    if limits.handle_speed_max is not None and speed is not None:
        v_robot = robot_driven_handle_speed(record)
        if v_robot is None:  # no motor torque: the true speed, an upper bound of the robot's
            checks.check(
                "handle_speed", _per_tick(speed[sel], "max"), limits.handle_speed_max, "m/s"
            )
        else:
            vr = _per_tick(v_robot[sel], "max")
            checks.check("robot_driven_speed", vr, limits.handle_speed_max, "m/s")
            checks.observed["handle_speed"] = float(np.nanmax(speed[sel]))
    if limits.current_peak_max is not None and "current" in record:
        i = np.abs(record["current"][sel])
        checks.check("current_peak", _per_tick(i, "max"), limits.current_peak_max, "A")
    if limits.winding_temperature_max is not None and "temperature" in record:
        temp = _per_tick(record["temperature"][sel], "max")
        checks.check("winding_temperature", temp, limits.winding_temperature_max, "degC")
    sat = saturation_mask(record)
    if limits.saturation_fraction_max is not None and sat is not None:
        s = sat[sel].reshape(int(sel.sum()), -1)
        frac = float(s.mean(axis=0).max())
        checks.checked.append("pwm_saturation_fraction")
        checks.observed["pwm_saturation_fraction"] = frac
        if frac > limits.saturation_fraction_max:
            first = np.flatnonzero(s.any(axis=1))[0]  # the first saturated tick
            checks.violations.append(
                {
                    "name": "pwm_saturation_fraction",
                    "first_time_s": float(checks.t[first]),
                    "worst": frac,
                    "limit": float(limits.saturation_fraction_max),
                    "unit": "1",
                }
            )


def _check_patient(
    checks: _Checks, record: RunRecord, sel: NDArray[np.bool_], limits: SafetyLimits
) -> None:
    """The patient's safety: the interaction force at the hand (transient and quasi-static,
    N), the arm's joint-range margins (rad) and its joint torques (N m)."""
    if "interaction_force" in record:
        F = np.linalg.norm(np.asarray(record["interaction_force"][sel]), axis=-1)
        F = F.reshape(len(F), -1).max(axis=1)
        if limits.interaction_force_transient_max is not None:
            lim = limits.interaction_force_transient_max
            checks.check("interaction_force_transient", F, lim, "N")
        if limits.interaction_force_quasi_static_max is not None:
            mean = sliding_mean(F, max(1, round(limits.quasi_static_window_s / record.Ts)))
            lim = limits.interaction_force_quasi_static_max
            checks.check("interaction_force_quasi_static", mean, lim, "N")
    if limits.arm_range_margin is not None and "arm_q" in record:
        aq = np.asarray(record["arm_q"][sel])
        for j, (name, (lo, hi)) in enumerate(
            (("shoulder", SHOULDER_RANGE), ("elbow", ELBOW_RANGE))
        ):
            qj = aq[..., j].reshape(len(aq), -1)
            margin = np.minimum(qj - lo, hi - qj).min(axis=1)
            checks.check(f"arm_range:{name}", margin, limits.arm_range_margin, "rad", upper=False)
    if "arm_interaction_torque" in record:
        tau = np.abs(np.asarray(record["arm_interaction_torque"][sel]))
        torque_max = (("shoulder", limits.shoulder_torque_max), ("elbow", limits.elbow_torque_max))
        for j, (name, torque_lim) in enumerate(torque_max):
            if torque_lim is not None:
                tj = tau[..., j].reshape(len(tau), -1).max(axis=1)
                checks.check(f"arm_torque:{name}", tj, torque_lim, "N m")
