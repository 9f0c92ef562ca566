"""Baseline: a controller plus a coupling feed-forward from the twin's inverse dynamics.

The TS model (and hence the PDC) was identified on one decoupled actuator: it knows that motor
with its own link, not the torques the closed chain passes between the joints.  The feed-forward
adds, per actuated joint, the PWM that produces the missing torque along the reference:

    τ_c(t) = τ_chain(q_r, q̇_r, q̈_r) − τ_bench(q_r, q̇_r, q̈_r)

* ``τ_chain``: the actuated-joint torques that make the coupled twin follow the reference.  The
  passive pins of the parallelogram are linear in the actuated angles (``coupler = q12 − q1``,
  ``closing = q1 − q12``, :func:`twin.kinematics.passive_angles`), so the full configuration,
  velocity and acceleration are ``Φ q_r``, ``Φ q̇_r``, ``Φ q̈_r`` with a constant ``Φ``.
  ``mujoco.mj_inverse`` on a private ``MjData`` with the loop-closure equality switched off gives
  the generalised forces ``f = M q̈ + c − f_passive`` of the open tree; the chain's actuated
  torques are their virtual-work projection ``τ_chain = Φᵀ f`` (ideal loop closure).
* ``τ_bench``: the same inverse dynamics for the bench scene (one actuator and its link, what the
  identification saw), joint by joint.

Rotor inertia (actuator armature) is in both, so it cancels.  Velocities and accelerations of the
reference come from central differences with step ``h`` (default 1 ms).  The torque maps to PWM
counts through the motor's static current–torque relation at the gearbox output,
``u_c = τ_c R / K · pwm_max / V`` (the back-EMF part belongs to the actuator's own dynamics,
which the base controller already handles).  The sum ``u_base + u_c`` is saturated at
``±pwm_limit``.  Friction (LuGre, inside the actuator) is not in the inverse dynamics.
"""

from __future__ import annotations

from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from twin.batch import BatchedPlant
from twin.units import PWM_MAX

__all__ = ["CouplingFeedforward", "chain_map"]


class _Reference(Protocol):
    joint_names: tuple[str, ...]

    def joint(self, t: NDArray[np.float64]) -> NDArray[np.float64]: ...


def chain_map(model: mujoco.MjModel, joint_names: tuple[str, ...]) -> NDArray[np.float64]:
    """Constant ``Φ`` (nv, n_act) with ``qvel = Φ q̇_actuated`` for the parallelogram.

    Actuated joints map to themselves; the passive pins ``coupler_pin`` (``q12 − q1``) and
    ``closing_pin`` (``q1 − q12``), when present, follow :func:`twin.kinematics.passive_angles`.
    Requires hinge joints (``nq == nv``).
    """
    if model.nq != model.nv:
        raise ValueError("chain_map needs a model of hinge/slide joints only (nq == nv)")
    phi = np.zeros((model.nv, len(joint_names)))
    idx = {n: i for i, n in enumerate(joint_names)}
    for name, col in idx.items():
        phi[int(model.jnt_dofadr[model.joint(name).id]), col] = 1.0
    pins = {"coupler_pin": (-1.0, 1.0), "closing_pin": (1.0, -1.0)}  # coeffs of (q1, q12)
    for pin, (c1, c12) in pins.items():
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, pin) < 0:
            continue
        if "q1" not in idx or "q12" not in idx:
            raise ValueError(f"pin {pin!r} needs actuated joints 'q1' and 'q12'")
        dof = int(model.jnt_dofadr[model.joint(pin).id])
        phi[dof, idx["q1"]] = c1
        phi[dof, idx["q12"]] = c12
    for j in range(model.njnt):
        if not phi[int(model.jnt_dofadr[j])].any():
            raise ValueError(f"joint {model.joint(j).name!r} is neither actuated nor a known pin")
    return phi


class _InverseDynamics:
    """Actuated-joint torques along a joint trajectory, on a private MjData (loop closure off)."""

    def __init__(self, model: mujoco.MjModel, joint_names: tuple[str, ...]) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.data.eq_active[:] = 0
        self.phi = chain_map(model, joint_names)

    def torques(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], qdd: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        d = self.data
        d.qpos[:] = self.phi @ q
        d.qvel[:] = self.phi @ qd
        d.qacc[:] = self.phi @ qdd
        mujoco.mj_inverse(self.model, d)
        return self.phi.T @ d.qfrc_inverse


class CouplingFeedforward:
    """Wrap a controller and add the coupling feed-forward of the coupled twin.

    Parameters
    ----------
    base : Controller
        The feedback controller (PDC, PID, ...); its output is in PWM counts.
    plant : BatchedPlant
        The coupled twin, a plant of one twin (its ``model`` and ``config`` are read, never
        modified).
    reference : object with ``joint(t) -> (n, n_joints)`` rad
        The reference the loop runs (for ``q_r`` and its derivatives).
    bench : BatchedPlant, optional
        The decoupled actuator scene whose dynamics the base controller already covers; default
        ``BatchedPlant.from_scene("bench")``.  ``None`` after construction means "subtract
        nothing" only if ``subtract_bench=False``.
    subtract_bench : bool
        Subtract ``τ_bench`` (default) or feed the whole ``τ_chain``.
    pwm_limit : float
        Saturation of the sum (counts).
    h : float
        Step of the central differences (s).
    """

    def __init__(
        self,
        base: Any,
        plant: Any,
        reference: _Reference,
        *,
        bench: Any | None = None,
        subtract_bench: bool = True,
        pwm_limit: float = PWM_MAX,
        h: float = 1e-3,
    ) -> None:
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"h must be a positive step in s, got {h}")
        if tuple(reference.joint_names) != tuple(plant.joint_names):
            raise ValueError(
                f"reference joints {reference.joint_names} differ from the plant's "
                f"{plant.joint_names}"
            )
        self.base = base
        self.reference = reference
        self.joint_names = tuple(plant.joint_names)
        self.pwm_limit = float(pwm_limit)
        self.h = float(h)
        self._chain = _InverseDynamics(plant.model, self.joint_names)
        self._bench: _InverseDynamics | None = None
        if subtract_bench:
            if bench is None:
                bench = BatchedPlant.from_scene("bench")
            if len(bench.joint_names) != 1:
                raise ValueError("the bench scene must have exactly one actuated joint")
            self._bench = _InverseDynamics(bench.model, tuple(bench.joint_names))
        cfg = plant.config
        self._torque_to_pwm = (cfg.motor.resistance / cfg.motor.output_constant) * (
            cfg.driver.pwm_max / cfg.driver.supply_voltage
        )

    def reset(self) -> None:
        """Reset the base controller (the feed-forward has no state)."""
        self.base.reset()

    def reference_derivatives(
        self, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``q_r, q̇_r, q̈_r`` at ``t`` (rad, rad/s, rad/s²) by central differences."""
        h = self.h
        q = np.asarray(self.reference.joint(np.array([t - h, t, t + h])), dtype=float)
        return q[1], (q[2] - q[0]) / (2 * h), (q[2] - 2 * q[1] + q[0]) / h**2

    def coupling_torque(self, t: float) -> NDArray[np.float64]:
        """``τ_c(t) = τ_chain − τ_bench`` per actuated joint (N·m)."""
        q, qd, qdd = self.reference_derivatives(t)
        tau = self._chain.torques(q, qd, qdd)
        if self._bench is not None:
            for j in range(len(q)):
                tau[j] -= self._bench.torques(q[j : j + 1], qd[j : j + 1], qdd[j : j + 1])[0]
        return tau

    def feedforward(self, t: float) -> NDArray[np.float64]:
        """Feed-forward PWM counts per joint at ``t`` (before saturation)."""
        return self.coupling_torque(t) * self._torque_to_pwm

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Base command plus feed-forward, saturated (counts)."""
        u = np.asarray(self.base.compute(t, measurement, reference), dtype=float)
        return np.clip(u + self.feedforward(t), -self.pwm_limit, self.pwm_limit)
