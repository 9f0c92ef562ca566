"""Metrics as pure functions of a run record (the article's units at this boundary).

Every metric is computed over one window of ticks ``start <= t < stop`` (s; ``stop=None``: to
the end), the same window for all of them (:func:`summary`): a "second lap" table row has its
RMSE, peak current, saturation, loop gap and temperature all from the second lap.
"""

from __future__ import annotations

import numpy as np

from twin.effort import effort_metrics
from twin.record import RunRecord
from twin.safety import handle_speed, saturation_mask, window_mask
from twin.supervisor import supervisor_summary
from twin.units import rad_to_deg

__all__ = [
    "coupling_parts",
    "handle_error_mm",
    "joint_max_error_deg",
    "joint_rmse_deg",
    "patient_metrics",
    "reference_coupling_rms",
    "summary",
    "window_mask",
]


def joint_rmse_deg(
    record: RunRecord, *, start: float = 0.0, stop: float | None = None
) -> dict[str, float]:
    """RMSE of ``q_ref - q_meas`` per joint in degrees (article Eq. 39) over ``[start, stop)`` s."""
    sel = window_mask(record, start, stop)
    err = rad_to_deg(record["q_ref"][sel] - record["q_meas"][sel])
    rmse = np.sqrt(np.mean(err**2, axis=0))
    return {name: float(v) for name, v in zip(record.joint_names, rmse, strict=True)}


def joint_max_error_deg(
    record: RunRecord, *, start: float = 0.0, stop: float | None = None
) -> dict[str, float]:
    """Largest absolute joint error per joint in degrees over ``[start, stop)`` s."""
    sel = window_mask(record, start, stop)
    err = np.abs(rad_to_deg(record["q_ref"][sel] - record["q_meas"][sel]))
    return {name: float(v) for name, v in zip(record.joint_names, err.max(axis=0), strict=True)}


def handle_error_mm(
    record: RunRecord, *, start: float = 0.0, stop: float | None = None
) -> dict[str, float]:
    """RMS and maximum Euclidean handle error in mm over ``[start, stop)`` s (needs
    ``handle_xy`` and ``handle_ref_xy``)."""
    sel = window_mask(record, start, stop)
    e = np.linalg.norm(record["handle_xy"][sel] - record["handle_ref_xy"][sel], axis=1) * 1e3
    return {"rms_mm": float(np.sqrt(np.mean(e**2))), "max_mm": float(e.max())}


def summary(
    record: RunRecord, *, start: float = 0.0, stop: float | None = None
) -> dict[str, object]:
    """All applicable metrics of a record over the window ``[start, stop)`` s, JSON-ready.

    Keys: ``joint_rmse_deg``, ``joint_max_error_deg``, ``start_s``, ``stop_s`` (None: the end),
    ``duration_s`` (ticks in the window x Ts), and where the record has the channels
    ``handle_error_mm``, ``max_loop_gap_m``, ``max_abs_pwm``, ``saturated_fraction`` (ticks with
    ``|u| >= pwm_max`` at the driver input, per joint, the largest joint's),
    ``effort`` (per joint: PWM total variation counts/s, sign reversals /s, dominant error
    ripple Hz and its amplitude deg, :func:`twin.effort.effort_metrics`),
    ``peak_current_a`` (largest ``|i|``), ``rms_current_a`` (per motor), ``max_temperature_c``,
    ``final_temperature_c`` (per motor, at the window's last tick), ``max_handle_speed_m_s``,
    and over the whole run (events, not window values) ``supervisor`` (tripped, trip time s,
    reason, final state: :func:`twin.supervisor.supervisor_summary`) and ``first_fault_s`` (the
    first tick with a fault active, None if none).

    Raises
    ------
    MetricsError
        If the window holds no tick or its bounds are invalid.
    """
    sel = window_mask(record, start, stop)
    out: dict[str, object] = {
        "joint_rmse_deg": joint_rmse_deg(record, start=start, stop=stop),
        "joint_max_error_deg": joint_max_error_deg(record, start=start, stop=stop),
        "duration_s": float(np.count_nonzero(sel) * record.Ts),
        "start_s": start,
        "stop_s": stop,
    }
    if "handle_xy" in record and "handle_ref_xy" in record:
        out["handle_error_mm"] = handle_error_mm(record, start=start, stop=stop)
    if "loop_gap" in record:
        out["max_loop_gap_m"] = float(np.nanmax(record["loop_gap"][sel]))
    if "pwm" in record:
        out["max_abs_pwm"] = float(np.abs(record["pwm"][sel]).max())
        sat = saturation_mask(record)
        assert sat is not None  # a record with pwm has a saturation mask
        out["saturated_fraction"] = float(sat[sel].reshape(int(sel.sum()), -1).mean(axis=0).max())
    if "pwm" in record and "q_ref" in record and np.ndim(record["pwm"]) == 2:
        out["effort"] = effort_metrics(record, sel)  # twin.effort: TV, reversals, ripple
    if "current" in record:
        i = record["current"][sel]
        out["peak_current_a"] = float(np.abs(i).max())
        out["rms_current_a"] = [float(v) for v in np.sqrt(np.mean(i**2, axis=0)).reshape(-1)]
    if "temperature" in record:
        temp = record["temperature"][sel]
        out["max_temperature_c"] = float(temp.max())
        out["final_temperature_c"] = [float(v) for v in temp[-1].reshape(-1)]
    speed = handle_speed(record)
    if speed is not None:
        out["max_handle_speed_m_s"] = float(speed[sel].max())
    if "supervisor_state" in record:  # over the whole run, not the window: a trip is an event
        out["supervisor"] = supervisor_summary(record)
    if "fault_active" in record:
        active = np.asarray(record["fault_active"]).reshape(len(record), -1).any(axis=1)
        out["first_fault_s"] = float(record.t[np.argmax(active)]) if active.any() else None
    if "interaction_force" in record:
        out["patient"] = patient_metrics(record, start=start, stop=stop)
    return out


def _floats(a: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(a).reshape(-1)]


def patient_metrics(
    record: RunRecord, *, start: float = 0.0, stop: float | None = None
) -> dict[str, object]:
    """What the patient felt over ``[start, stop)`` s (a record with the arm's channels).

    Keys: ``rms_force_n``, ``peak_force_n`` (of ``|interaction_force|``, the robot's force on
    the hand), ``peak_force_direction_deg`` (direction of the peak force in the base frame,
    atan2(Fy, Fx)), ``mean_force_xy_n``, ``peak_arm_torque_nm`` (largest ``|J_handᵀ F|`` per arm
    joint: shoulder, elbow; the same two numbers as ``peak_shoulder_torque_nm`` and
    ``peak_elbow_torque_nm``, N m: the load the robot imposes on the patient's joints, checked by
    :class:`twin.safety.SafetyLimits`), ``peak_muscle_torque_nm`` (the muscles'),
    ``arm_angle_min_rad`` /
    ``arm_angle_max_rad`` (shoulder, elbow), ``peak_arm_speed_rad_s`` (largest ``|qd|``,
    shoulder, elbow), ``max_stretch_velocity_l0_s`` (largest fibre lengthening velocity of any
    muscle, optimal fibre lengths per s), ``peak_muscle_activation`` (largest activation of any
    muscle), ``work_on_patient_j`` (``sum(hand_power) Ts``: net mechanical work
    of the robot on the arm; > 0 the robot drove the arm) and ``positive_work_j`` (the work of the
    ticks in which the robot delivered power).
    """
    sel = window_mask(record, start, stop)
    F = np.asarray(record["interaction_force"][sel])
    mag = np.linalg.norm(F, axis=-1)
    i = int(np.argmax(mag))
    power = np.asarray(record["hand_power"][sel])
    tau = np.abs(np.asarray(record["arm_interaction_torque"][sel])).reshape(-1, 2)
    out: dict[str, object] = {
        "rms_force_n": float(np.sqrt(np.mean(mag**2))),
        "peak_force_n": float(mag[i]),
        "peak_force_direction_deg": float(np.degrees(np.arctan2(F[i, 1], F[i, 0]))),
        "mean_force_xy_n": [float(v) for v in F.mean(axis=0)],
        "peak_arm_torque_nm": _floats(tau.max(axis=0)),
        "peak_shoulder_torque_nm": float(tau[:, 0].max()),
        "peak_elbow_torque_nm": float(tau[:, 1].max()),
        "peak_muscle_torque_nm": _floats(np.abs(record["arm_muscle_torque"][sel]).max(axis=0)),
        "arm_angle_min_rad": [float(v) for v in record["arm_q"][sel].min(axis=0)],
        "arm_angle_max_rad": [float(v) for v in record["arm_q"][sel].max(axis=0)],
        "peak_arm_speed_rad_s": _floats(np.abs(record["arm_qd"][sel]).max(axis=0)),
        "max_stretch_velocity_l0_s": float(np.max(record["muscle_stretch_velocity"][sel])),
        "peak_muscle_activation": float(np.max(record["muscle_activation"][sel])),
        "work_on_patient_j": float(power.sum() * record.Ts),
        "positive_work_j": float(np.clip(power, 0, None).sum() * record.Ts),
    }
    return out


def coupling_parts(
    record: RunRecord, k: float, *, start: float = 0.0, stop: float | None = None
) -> dict[str, dict[str, float]]:
    """RMS (N·m) per joint of the coupling torque and of its two parts over ``[start, stop)`` s.

    The coupled robot's mass matrix over (q1, q12) has constant diagonal terms d11, d22 (the
    inertia each joint's bench carries, payload included) and ``d12 = k sin(q12 − q1)``, so the
    channel ``coupling_torque`` (what a joint needs beyond its bench) is

    ``tau_c = −d12 (q̈12, q̈1) − k cos(q12 − q1) (q̇12², −q̇1²)``:

    the **velocity-product part** ``v = −k cos(q12 − q1) (q̇12², −q̇1²)`` (centripetal terms:
    the Coriolis terms of this linkage cancel), computed here from the record's true ``q`` and
    ``qd``, and the **inertial part** ``tau_c − v`` (``−d12 q̈`` of the other joint, plus what
    the loop constraint's compliance adds: its pins accelerate slightly off the rigid map, up
    to 0.03 N·m at 1.5 kg and joint accelerations of 10–180 rad/s², far less along the
    ellipse).  Valid for the coupled twin on a level
    table without the patient's arm (a tilt adds gravity, the arm ``Jᵀ F``, to ``tau_c``).

    Parameters
    ----------
    record : RunRecord
        A coupled run with channels ``q``, ``qd`` and ``coupling_torque`` for joints q1, q12.
    k : float
        The coefficient of ``d12 = k sin(q12 − q1)`` (kg·m²) of the run's twin:
        :func:`twin.config.off_diagonal_coefficient` with its payload and counterweight.
    start, stop : float
        The window (s).

    Returns
    -------
    dict
        ``{"total": {...}, "inertial": {...}, "velocity": {...}}``, each joint name -> RMS N·m.
    """
    sel = window_mask(record, start, stop)
    names = record.joint_names
    i1, i2 = names.index("q1"), names.index("q12")
    q, qd = np.asarray(record["q"][sel]), np.asarray(record["qd"][sel])
    tau = np.asarray(record["coupling_torque"][sel])
    c = k * np.cos(q[:, i2] - q[:, i1])
    vel = np.zeros_like(tau)
    vel[:, i1] = -c * qd[:, i2] ** 2
    vel[:, i2] = c * qd[:, i1] ** 2
    parts = {"total": tau, "inertial": tau - vel, "velocity": vel}
    return {
        key: {n: float(v) for n, v in zip(names, np.sqrt(np.mean(a**2, axis=0)), strict=True)}
        for key, a in parts.items()
    }


def reference_coupling_rms(
    record: RunRecord, k: float, *, start: float = 0.0, stop: float | None = None
) -> dict[str, float]:
    """RMS (N·m) per joint of the coupling torque the REFERENCE motion itself carries, over
    ``[start, stop)`` s: :func:`coupling_parts`' ``tau_c`` evaluated along ``q_ref`` (its
    velocity and acceleration by second-order central differences over the record's ticks), i.e.
    what a perfect tracker would feel.  The measured ``tau_c`` beyond it comes from the
    controller's own motion about the reference (its error and oscillation).

    Parameters
    ----------
    record : RunRecord
        A record with ``q_ref`` for joints q1, q12 (at least three ticks).
    k : float
        The coefficient of ``d12 = k sin(q12 − q1)`` (kg·m²).
    start, stop : float
        The window (s).
    """
    sel = window_mask(record, start, stop)
    names = record.joint_names
    i1, i2 = names.index("q1"), names.index("q12")
    t = np.asarray(record.t, dtype=float)
    q = np.asarray(record["q_ref"], dtype=float)
    qd = np.gradient(q, t, axis=0, edge_order=2)
    qdd = np.gradient(qd, t, axis=0, edge_order=2)
    delta = q[:, i2] - q[:, i1]
    d12, c = k * np.sin(delta), k * np.cos(delta)
    tau = np.empty_like(q)
    tau[:, i1] = -(d12 * qdd[:, i2] + c * qd[:, i2] ** 2)
    tau[:, i2] = -(d12 * qdd[:, i1] - c * qd[:, i1] ** 2)
    rms = np.sqrt(np.mean(tau[sel] ** 2, axis=0))
    return {n: float(v) for n, v in zip(names, rms, strict=True)}
