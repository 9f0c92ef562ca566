"""Cause-aware reactions and the force-limiting safety function, over arrays of twins.

The force at the hand
---------------------
Two channels, cross-checked:

* the grip's force sensor (the robot's force on the hand, N, base-frame xy), read by the
  supervisor at its own instants;
* the force estimated from the motor currents: the motors' torques at the gearbox outputs
  ``tau = d K N i`` (``d`` the motor mounting, ``K N`` the calibration's output constant), the
  quasi-static handle force ``F = J(q)^-T tau`` (the robot's inertia and friction neglected: a
  few N of gearbox friction, more while the robot accelerates).

``force`` trips when ``|F_sensor| > force_max`` (N; default 140 N, ISO/TS 15066 Annex A,
"hands and fingers", quasi-static, applied to the instantaneous reading so the reaction starts
before the 280 N transient limit); ``force_crosscheck`` when the channels disagree by more than
``force_crosscheck_tol`` N for ``persist`` s (a failed sensor or a wrong current reading: itself
a fault).

What caused a trip
------------------
:func:`classify` maps a trip to one cause from the check that tripped and the supervisor's own
signals at that instant (:data:`CAUSES`):

* ``timing`` — ``watchdog``;
* ``supply`` — ``supply``;
* ``sensor`` — ``encoder_frozen``, ``emf_plausibility``, ``encoder_disagreement``;
  ``force_crosscheck`` unless it is the patient's (below);
* ``driver`` — ``pwm_runaway``; ``current``, ``i2t`` unless they are the patient's (below);
* ``patient`` — ``force``; ``following_error`` / ``speed`` / ``envelope`` while the hand
  pushes or pulls (``|F_sensor| > patient_force``) on a plausible drive (the encoder agrees
  with the back-EMF and no current has exceeded what the command drives, ``pwm_runaway``'s
  bound): the motion comes from the arm (a spasm, a pull, a strong resistance, a tremor);
  ``current`` / ``i2t`` on the same condition (the controller's own command fighting the arm:
  the current is what the command drives, the hand pushes); ``force_crosscheck`` on the same
  condition while the handle moves (a joint faster than ``frozen_emf_speed``, rad/s: the arm
  accelerating the robot, whose inertia and friction the current-based force neglects; a
  sensor that reads a force the motors do not balance on a still handle is a failed sensor);
* ``motion`` — ``following_error`` / ``speed`` / ``envelope`` otherwise (the robot moved where
  it was not commanded: treated as a driver fault).

Were a patient-classified trip in fact a failed, high-reading force sensor, the yield is still
safe: a damped hold that gives way above ``yield_force`` pushes no one.  But it holds on (the
drive powered) for as long as the sensor reads above ``patient_force``: the controlled stop
waits for the event to be over.

Reactions (``reaction = "cause"``; ``"category"`` keeps the configured stop for every trip):

* a robot fault whose drive may not be trusted to decelerate (``sensor``, ``driver``,
  ``supply``, ``motion``): category 0 with the windings shorted (dynamic braking: no power, no
  sensor needed);
* ``timing`` (the controller is late; drive and encoder healthy): category 1;
* ``patient``: YIELD — a force-limited, damped hold: the supervisor commands the drive
  ``u = -yield_gain w_enc - yield_stiffness (q - q_trip)`` (counts; the robot resists the
  arm's motion like an admittance with a high damping, and a spring holds it near where it
  tripped, so a sustained spasm below ``yield_force`` does not drag the hand to the end of the
  robot's reach) scaled down so that the hand force stays below ``yield_force``
  (``u x yield_force / |F_sensor|`` above it: the robot gives way instead of pushing harder),
  for as long as the event lasts (the hand force above ``patient_force``); once it is over,
  and no sooner than ``yield_time`` s after the trip, a controlled stop (category 1, ending
  shorted).  (A stop while the arm still contracts would leave it a shorted, back-drivable
  robot to drag to the end of its reach.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from twin.kinematics import jacobian

__all__ = ["CAUSES", "classify", "current_force", "yield_command"]

#: Causes (:func:`classify`); the ``supervisor_cause`` channel is the index + 1 (0: none).
CAUSES: tuple[str, ...] = ("timing", "supply", "sensor", "driver", "motion", "patient")

#: Checks that are the patient's on a plausible drive with the hand pushing (module docstring).
_PATIENT_IF_PUSHED = frozenset({"current", "i2t", "force_crosscheck"})
#: The cause a tripping check implies when nothing says it is the patient's.
CAUSE_BY_CHECK: dict[str, str] = {
    "watchdog": "timing",
    "supply": "supply",
    "encoder_frozen": "sensor",
    "emf_plausibility": "sensor",
    "encoder_disagreement": "sensor",
    "force_crosscheck": "sensor",
    "pwm_runaway": "driver",
    "current": "driver",
    "i2t": "driver",
    "force": "patient",
}
#: Checks a motion can trip whoever causes it.
MOTION_CHECKS = frozenset({"following_error", "speed", "envelope"})


def current_force(
    q1: NDArray[np.float64],
    q12: NDArray[np.float64],
    tau: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Quasi-static handle force (N, ``(..., 2)``) of the joint torques ``tau`` (``(..., 2)``,
    N m, q1 and q12): the robot's force on the hand ``F`` with ``J^T F = tau``."""
    J = jacobian(q1, q12)
    return np.linalg.solve(np.swapaxes(J, -1, -2), np.asarray(tau, dtype=float)[..., None])[..., 0]


def classify(
    check: str,
    *,
    hand_force: float,
    patient_force: float,
    drive_plausible: bool,
    moving: bool = False,
) -> str:
    """The cause of a trip by ``check`` (module docstring).

    Parameters
    ----------
    check : str
        The check that tripped (:data:`twin.supervisor.CHECKS`).
    hand_force : float
        ``|F_sensor|`` at the trip (N; 0 without a force sensor).
    patient_force : float
        The hand force above which a motion is the patient's (N).
    drive_plausible : bool
        Whether the encoder agrees with the back-EMF and the current with the command.
    moving : bool
        Whether the handle moves (a joint faster than ``frozen_emf_speed``), for
        ``force_crosscheck``.
    """
    pushed = hand_force > patient_force and drive_plausible
    if check in _PATIENT_IF_PUSHED and pushed and (moving or check != "force_crosscheck"):
        return "patient"
    if check in CAUSE_BY_CHECK:
        return CAUSE_BY_CHECK[check]
    if check in MOTION_CHECKS:
        return "patient" if (hand_force > patient_force and drive_plausible) else "motion"
    raise ValueError(f"unknown check {check!r}")


def yield_command(
    w_enc: NDArray[np.float64],
    hand_force: NDArray[np.float64],
    *,
    gain: float,
    force_limit: float,
    pwm_max: float,
    q_offset: NDArray[np.float64] | None = None,
    stiffness: float = 0.0,
) -> NDArray[np.float64]:
    """The hold's duty (counts, ``(nsim, n_joints)``): ``-gain w_enc - stiffness q_offset``
    (``w_enc`` rad/s, ``q_offset = q - q_trip`` rad, gains in counts per rad/s and per rad),
    scaled by ``force_limit / |F|`` where the hand force ``|F|`` (``(nsim,)``, N) is above the
    limit, clipped at full scale."""
    u = -gain * np.asarray(w_enc, dtype=float)
    if q_offset is not None and stiffness:
        u = u - stiffness * np.asarray(q_offset, dtype=float)
    F = np.asarray(hand_force, dtype=float)
    scale = np.where(F > force_limit, force_limit / np.maximum(F, 1e-12), 1.0)
    return np.clip(u * scale[:, None], -pwm_max, pwm_max)
