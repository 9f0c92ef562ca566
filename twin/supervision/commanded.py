"""The robot-commanded motion the supervisor judges, in the compliant frame.

The supervisor's ``following_error`` and ``speed`` checks are about the motion the ROBOT drives,
not the patient's:

* the reference is the one the controller commands this tick, ``q_cmd`` (its setpoint message,
  sent with the heartbeat): in the compliant therapy mode the admittance's shifted reference
  ``q_ref + J(q_ref)^-1 dx`` (:class:`controllers.admittance.AdmittanceController`), in the stiff
  position loop the path ``q_ref`` itself.  ``following_error = |q_cmd - q_meas|``.
* the speed of robot-commanded motion is the measured joint velocity minus the velocity of the
  admittance's shift ``s = q_cmd - q_ref`` (the patient-driven part: the robot yields to the
  hand's force), ``w_robot = w_enc - ds/dt``, through the Jacobian of the measured angles,
  ``v = |J(q_meas) w_robot|``.  The velocities are window means over ``speed_filter`` s
  (differences of the encoder angles and of the shift over the window): a patient's tremor
  (a zero-mean oscillation of the hand about its path, 3-12 Hz) averages out over a window as
  long as its period (a 0.2 s mean passes 5 Hz at |sin(pi f T) / (pi f T)| = 0, 4 Hz at 0.23,
  3 Hz at 0.50), while a runaway's speed, of one sign, passes with a delay of half the window.
  (Not the run's own judgement of the speed limit, :func:`twin.safety.robot_driven_handle_speed`,
  "robot-driven": the true speed where the motors deliver power; the supervisor sees no truth.)

The arithmetic runs in the supervisor's compiled instant (:func:`twin.supervisor_kernel.instant`):
per twin and joint, a ring of the last ``n + 1`` supervisor instants of ``q_meas`` and of the
shift (``n = filter_instants(speed_filter, period)``); ``w_robot = ((q_meas[-1] - q_meas[0]) -
(s[-1] - s[0])) / (m period)`` over the ``m <= n`` periods the ring holds (zero before the second
instant), and the ``speed`` check is armed once the ring is full (``m = n``).
"""

from __future__ import annotations

__all__ = ["filter_instants"]


def filter_instants(speed_filter: float, period: float) -> int:
    """The speed filter's window in supervisor instants (>= 1): ``speed_filter`` (s) over the
    supervisor's ``period`` (s), rounded."""
    return max(1, round(speed_filter / period))
