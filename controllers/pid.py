"""PID controllers: the strong baseline ``pid`` (:class:`PID`), the model-tuned :class:`DiscretePID`
and the twin's simple :class:`JointPID`.

One name, one controller: ``pid`` in every registry and table is :class:`PID` with the gains
tuned on the coupled-twin scenario set (:func:`tuned_pid`, ``controllers/data/tuned_pid.json``).

The strong baseline (:class:`PID`), per joint, tick ``k``, error ``e = r − y`` (rad), reference
velocity ``ṙ`` (rad/s, central difference of the preview reference):

    u_ff = kv ṙ + kc tanh(ṙ / v_c)                        velocity and Coulomb feed-forward
    D(k) = (Tf D(k−1) − kd (y(k) − y(k−1))) / (Tf + Ts)    filtered measurement derivative
    v = kp e + I + D + u_ff,  dead-zone inverse,  u = clip(v, ±u_max)
    I ← I + Ts (ki e + kaw (u − v))                        back-calculation anti-windup

Gains broadcast over a leading twin axis (a GWO pack is scored on a batch of twins).

The model-tuned baseline (:class:`DiscretePID`) below:

Controller (:class:`DiscretePID`), per joint, tick ``k`` (period ``Ts``), error ``e = r − y`` (rad):

    P = kp e
    D(k) = (Tf D(k−1) − kd (y(k) − y(k−1))) / (Tf + Ts)     derivative of the MEASUREMENT,
                                                            first-order filter Tf (backward Euler)
    v = P + I + D,   u = sat(v) = clip(v, ±u_max)
    I ← I + Ts (ki e + kaw (u − v))                         back-calculation anti-windup

Differentiating the measurement avoids the derivative kick on reference steps; the back-calculation
term bleeds the integrator while the command is saturated (``kaw = 0`` disables it).

Tuning (:func:`tune_pid`): the joint driven through the PWM driver is, to first order, the DC
motor with its load inertia,

    θ(s) / u(s) = k / (s (τ s + 1)),   k = (V/255)(K/R) / b,   τ = J / b,   b = K²/R + b_visc

(``u`` in PWM counts, ``K`` output-side motor constant, ``R`` winding resistance, ``J`` inertia at
the joint including the reflected rotor, ``b_visc`` viscous friction; :func:`motor_model` reads
them from the twin's configuration and MuJoCo mass matrix).  With the PID
``C(s) = kp + ki/s + kd s`` the closed loop has characteristic polynomial
``τ s³ + (1 + k kd) s² + k kp s + k ki``; matching it to ``τ (s + ω)³`` gives

    kp = 3 τ ω² / k,   ki = τ ω³ / k,   kd = max(0, (3 τ ω − 1) / k).

The bandwidth ``ω`` is then chosen on the sampled loop: :func:`discrete_closed_loop_poles` gives
the poles of the design on the ZOH discretisation at ``Ts`` (closed form; linear, no
saturation or friction), and the default ``ω`` (:func:`best_omega`) is the one on a grid of
``[0.5, 1/Ts]`` rad/s that minimises their spectral radius — the fastest-decaying sampled loop.
For the twin's bench joint at ``Ts`` = 0.05 s that is ω ≈ 12 rad/s (radius ≈ 0.63).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.compensation import (
    COMPENSATION_REFERENCE,
    compensation_scale,
    scale_compensation,
)
from controllers.feedforward import chain_map
from controllers.preview import BlockPreview
from controllers.shipped import check_period, joint_columns, load_shipped
from twin.units import PWM_MAX

__all__ = [
    "COMPENSATION_REFERENCE",
    "PID",
    "TUNED_PID_FILE",
    "DiscretePID",
    "JointPID",
    "MotorModel",
    "PIDGains",
    "best_omega",
    "compensation_scale",
    "discrete_closed_loop_poles",
    "load_tuned_pid",
    "motor_model",
    "motor_model_of_plant",
    "tune_pid",
    "tuned_pid",
]


@dataclass(frozen=True, kw_only=True)
class PIDGains:
    """PID gains in PWM counts and rad.

    Attributes
    ----------
    kp : float
        counts / rad.
    ki : float
        counts / (rad·s).
    kd : float
        counts·s / rad.
    tf : float
        Derivative filter time constant (s).
    kaw : float
        Back-calculation gain (1/s).
    """

    kp: float
    ki: float
    kd: float
    tf: float = 0.0
    kaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "tf", "kaw"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"PID gain {name} must be finite and >= 0, got {v}")


class DiscretePID:
    """Discrete PID per joint with measurement derivative and back-calculation anti-windup.

    Parameters
    ----------
    gains : PIDGains or sequence of PIDGains
        One set shared by every joint, or one per joint.
    Ts : float
        Control period (s).
    n_joints : int
        Number of joints.
    u_max : float
        Saturation (PWM counts).
    """

    def __init__(
        self,
        gains: PIDGains | list[PIDGains] | tuple[PIDGains, ...],
        *,
        Ts: float,
        n_joints: int = 1,
        u_max: float = PWM_MAX,
    ) -> None:
        if not (np.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")
        if not (np.isfinite(u_max) and u_max > 0):
            raise ValueError(f"u_max must be a positive count, got {u_max}")
        g = [gains] * n_joints if isinstance(gains, PIDGains) else list(gains)
        if len(g) != n_joints:
            raise ValueError(f"{len(g)} gain sets for {n_joints} joints")
        self.gains = tuple(g)
        self.Ts = float(Ts)
        self.n_joints = int(n_joints)
        self.u_max = float(u_max)
        self._kp = np.array([x.kp for x in g])
        self._ki = np.array([x.ki for x in g])
        self._kd = np.array([x.kd for x in g])
        self._tf = np.array([x.tf for x in g])
        self._kaw = np.array([x.kaw for x in g])
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and the derivative filter; forget the last measurement."""
        self._i = np.zeros(self.n_joints)
        self._d = np.zeros(self.n_joints)
        self._y1: NDArray[np.float64] | None = None

    @property
    def integral(self) -> NDArray[np.float64]:
        """Current integrator state (counts)."""
        return self._i.copy()

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts for tick time ``t`` (s); angles in rad, shape (n_joints,)."""
        y = np.asarray(measurement, dtype=float).reshape(-1)
        r = np.asarray(reference, dtype=float).reshape(-1)
        if y.shape != (self.n_joints,) or r.shape != (self.n_joints,):
            raise ValueError(
                f"measurement and reference must have shape ({self.n_joints},), got "
                f"{y.shape} and {r.shape}"
            )
        e = r - y
        dy = np.zeros_like(y) if self._y1 is None else y - self._y1
        self._y1 = y.copy()
        self._d = (self._tf * self._d - self._kd * dy) / (self._tf + self.Ts)
        v = self._kp * e + self._i + self._d
        u = np.clip(v, -self.u_max, self.u_max)
        self._i = self._i + self.Ts * (self._ki * e + self._kaw * (u - v))
        return u


@dataclass(frozen=True, kw_only=True)
class MotorModel:
    """First-order-lag-plus-integrator joint model ``k / (s (τ s + 1))`` (PWM counts -> rad).

    Attributes
    ----------
    k : float
        Steady-state speed gain, rad/s per PWM count.
    tau : float
        Mechanical time constant (s).
    """

    k: float
    tau: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.k) and self.k > 0 and np.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"motor model needs k > 0 and tau > 0, got k={self.k}, tau={self.tau}")


def motor_model(
    *,
    inertia: float,
    motor_constant: float,
    resistance: float,
    viscous: float = 0.0,
    supply_voltage: float = 24.0,
    pwm_max: float = PWM_MAX,
) -> MotorModel:
    """Joint model from the motor constants (all at the gearbox output, SI).

    Parameters
    ----------
    inertia : float
        Inertia at the joint (kg·m²), the reflected rotor included.
    motor_constant : float
        Output-side torque / back-EMF constant (N·m/A = V·s/rad).
    resistance : float
        Winding resistance (Ω).
    viscous : float
        Viscous friction (N·m·s/rad).
    supply_voltage, pwm_max : float
        Driver: ``V = supply_voltage · u / pwm_max``.
    """
    b = motor_constant**2 / resistance + viscous
    return MotorModel(
        k=(supply_voltage / pwm_max) * (motor_constant / resistance) / b, tau=inertia / b
    )


def motor_model_of_plant(plant: object, joint: int = 0) -> MotorModel:
    """:func:`motor_model` of a joint of a plant of one twin (:class:`twin.batch.BatchedPlant`)
    at its current pose.

    Inertia: the diagonal entry of the actuated-joint mass matrix ``Φᵀ M Φ`` (MuJoCo's
    joint-space ``M``, armature = reflected rotor included; ``Φ`` maps the actuated velocities to
    all joints, :func:`controllers.feedforward.chain_map`, so on the coupled twin the
    parallelogram's passive links moving with the joint count); constants from ``plant.config``
    (motor, friction, driver).
    """

    m = plant.model  # type: ignore[attr-defined]
    cfg = plant.config  # type: ignore[attr-defined]
    names = tuple(plant.joint_names)  # type: ignore[attr-defined]
    d = mujoco.MjData(m)  # private copy: the plant's own data is not touched
    d.qpos[:] = plant.data.qpos  # type: ignore[attr-defined]
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    phi = chain_map(m, names)
    dof = int(m.jnt_dofadr[m.joint(names[joint]).id])
    return motor_model(
        inertia=float((phi.T @ M @ phi)[joint, joint]),
        motor_constant=cfg.motor.output_constant,
        resistance=cfg.motor.resistance,
        viscous=cfg.friction.viscous + float(m.dof_damping[dof]),
        supply_voltage=cfg.driver.supply_voltage,
        pwm_max=cfg.driver.pwm_max,
    )


def tune_pid(
    model: MotorModel,
    *,
    Ts: float,
    omega: float | None = None,
    tf_ratio: float = 0.5,
    kaw: float | None = None,
) -> PIDGains:
    """PID gains placing the continuous closed-loop poles at a triple pole ``−ω``.

    Parameters
    ----------
    model : MotorModel
    Ts : float
        Control period (s).
    omega : float, optional
        Closed-loop bandwidth (rad/s); default :func:`best_omega`.
    tf_ratio : float
        Derivative filter time constant as a multiple of ``Ts``.
    kaw : float, optional
        Back-calculation gain (1/s); default ``ω`` (a tracking time constant of ``1/ω``).
    """
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")
    w = best_omega(model, Ts=Ts, tf_ratio=tf_ratio) if omega is None else float(omega)
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"omega must be a positive rate (rad/s), got {omega}")
    k, tau = model.k, model.tau
    return PIDGains(
        kp=3 * tau * w**2 / k,
        ki=tau * w**3 / k,
        kd=max(0.0, (3 * tau * w - 1) / k),
        tf=tf_ratio * Ts,
        kaw=w if kaw is None else float(kaw),
    )


def _zoh_plant(model: MotorModel, Ts: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH discretisation of ``k / (s (τ s + 1))`` at ``Ts``, in closed form (numerator,
    monic denominator, descending powers of z).

    With ``e = exp(−Ts/τ)``: ``G(z) = k [(Ts − τ(1 − e)) z + (τ(1 − e) − Ts e)] / ((z − 1)(z − e))``
    (``(1 − z⁻¹) Z{G(s)/s}``, partial fractions ``1/s² − τ/s + τ/(s + 1/τ)``); tested equal to
    python-control's ``c2d(..., "zoh")``.
    """
    k, tau = float(model.k), float(model.tau)
    e = np.exp(-Ts / tau)
    num = k * np.array([Ts - tau * (1.0 - e), tau * (1.0 - e) - Ts * e])
    den = np.array([1.0, -(1.0 + e), e])
    return num, den


def _poles(num: NDArray, den: NDArray, gains: PIDGains, Ts: float) -> NDArray[np.complex128]:
    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    filt = np.array([tf + Ts, -tf])  # (Tf + Ts) z - Tf
    zm1 = np.array([1.0, -1.0])  # z - 1
    c_num = np.polyadd(np.polymul(np.polyadd(kp * zm1, [ki * Ts]), filt), kd * np.polymul(zm1, zm1))
    c_den = np.polymul(zm1, filt)
    return np.roots(np.polyadd(np.polymul(den, c_den), np.polymul(num, c_num))).astype(complex)


def discrete_closed_loop_poles(
    model: MotorModel, gains: PIDGains, *, Ts: float
) -> NDArray[np.complex128]:
    """Closed-loop poles of :class:`DiscretePID` around the ZOH-discretised motor model.

    Linear analysis (no saturation, no friction): plant ``G = c2d(k / (s (τ s + 1)), Ts, 'zoh')``
    (closed form, :func:`_zoh_plant`), controller ``C_r = kp + ki Ts / (z − 1)`` on the error
    (the integrator is updated after the output, so its effect on ``u(k)`` is delayed one tick)
    plus the filtered measurement derivative ``C_y = kd (z − 1) / ((Tf + Ts) z − Tf)``.  The poles
    are the roots of
    ``den_G den_C + num_G num_C`` with ``C = C_r + C_y`` over a common denominator.
    """
    num, den = _zoh_plant(model, Ts)
    return _poles(num, den, gains, Ts)


def best_omega(model: MotorModel, *, Ts: float, tf_ratio: float = 0.5, n: int = 60) -> float:
    """Bandwidth ω on a log grid of ``[0.5, 1/Ts]`` rad/s minimising the sampled loop's pole radius.

    Parameters
    ----------
    model : MotorModel
    Ts : float
        Control period (s).
    tf_ratio : float
        Derivative filter constant as a multiple of ``Ts`` (as in :func:`tune_pid`).
    n : int
        Grid size.
    """
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")
    grid = np.geomspace(0.5, 1.0 / Ts, n)
    num, den = _zoh_plant(model, Ts)
    radius = []
    for w in grid:
        g = tune_pid(model, Ts=Ts, omega=w, tf_ratio=tf_ratio)
        radius.append(float(np.abs(_poles(num, den, g, Ts)).max()))
    return float(grid[int(np.argmin(radius))])


# ---------------------------------------------------------------------------- the strong PID
#: The shipped tuned gains of :class:`PID` (``controllers/data/tuned_pid.json``).
TUNED_PID_FILE = "data/tuned_pid.json"

_EMPTY = np.empty(0)  # the last measurement before the first tick (not read)


class _Preview(Protocol):
    joint_names: tuple[str, ...]

    def joint(self, t: NDArray[np.float64]) -> NDArray[np.float64]: ...


class _Gain:
    """A gain of :class:`PID` (a read-only float array): setting it drops the controller's cached
    gain rows (an edit in place, which would not reach them, raises)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.attr = "_" + name

    def __get__(self, obj: Any, objtype: Any = None) -> NDArray[np.float64]:
        if obj is None:  # the class's attribute: the descriptor itself
            return self  # type: ignore[return-value]
        return getattr(obj, self.attr)

    def __set__(self, obj: Any, value: ArrayLike) -> None:
        a = np.array(value, dtype=float)
        a.setflags(write=False)
        setattr(obj, self.attr, a)
        obj._gains = None


_TICK: Any = None  #: the compiled tick, once imported


def _compiled_tick() -> Any:
    """The compiled tick, :func:`controllers.pid_kernel.pid_tick` (numba: imported at the first
    tick, not with this module, so a worker that only takes tasks stays light)."""
    global _TICK
    if _TICK is None:
        from controllers.pid_kernel import pid_tick

        _TICK = pid_tick
    return _TICK


class PID:
    """Discrete PID with anti-windup, velocity feed-forward and Coulomb compensation (module doc).

    Parameters
    ----------
    Ts : float
        Control period (s).
    kp, ki, kd : array_like
        Gains in counts/rad, counts/(rad·s), counts·s/rad; broadcast to ``(..., n_joints)``.
    kv : array_like
        Velocity feed-forward, counts per rad/s.
    kc : array_like
        Coulomb feed-forward amplitude (counts).
    deadzone : array_like
        Dead-zone compensation (counts): the inverse of twin.driver's dead zone, blended linearly
        over ``deadzone_width`` counts around zero.
    tf : float
        Derivative filter time constant (s); default ``Ts / 2``.
    kaw : array_like
        Back-calculation gain (1/s); default ``ki / kp`` (the integral time's inverse).
    coulomb_velocity : float
        Velocity scale of the Coulomb term (rad/s).
    n_joints : int
    u_max : float
        Saturation (counts).
    reference : object with ``joint(t)`` (rad), optional
        Preview reference for ``ṙ``; without it ``ṙ = (r(k) − r(k−1)) / Ts``.
    joint : sequence of int, optional
        Columns of the preview reference that are this controller's joints.
    """

    # the gains, one row each of the compiled tick's gain array (controllers.pid_kernel.GAINS)
    kp = _Gain()
    ki = _Gain()
    kd = _Gain()
    kv = _Gain()
    kc = _Gain()
    deadzone = _Gain()
    kaw = _Gain()

    def __init__(
        self,
        *,
        Ts: float,
        kp: ArrayLike,
        ki: ArrayLike = 0.0,
        kd: ArrayLike = 0.0,
        kv: ArrayLike = 0.0,
        kc: ArrayLike = 0.0,
        deadzone: ArrayLike = 0.0,
        tf: float | None = None,
        kaw: ArrayLike | None = None,
        coulomb_velocity: float = 0.03,
        deadzone_width: float = 1.0,
        n_joints: int = 2,
        u_max: float = PWM_MAX,
        reference: _Preview | None = None,
        joint: Sequence[int] | None = None,
    ) -> None:
        if not (np.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")
        for name, v in (
            ("coulomb_velocity", coulomb_velocity),
            ("deadzone_width", deadzone_width),
            ("u_max", u_max),
        ):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        arrs = {}
        for name, gain in (
            ("kp", kp),
            ("ki", ki),
            ("kd", kd),
            ("kv", kv),
            ("kc", kc),
            ("deadzone", deadzone),
        ):
            a = np.asarray(gain, dtype=float)
            if not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"PID {name} must be finite and >= 0, got {gain!r}")
            arrs[name] = a
        if np.any(arrs["deadzone"] >= u_max):
            raise ValueError(f"deadzone compensation must be below u_max = {u_max} counts")
        self.Ts = float(Ts)
        self._gains: tuple[tuple[int, ...], tuple[int, ...], NDArray[np.float64]] | None = None
        self.kp, self.ki, self.kd = arrs["kp"], arrs["ki"], arrs["kd"]
        self.kv, self.kc, self.deadzone = arrs["kv"], arrs["kc"], arrs["deadzone"]
        self.tf = 0.5 * self.Ts if tf is None else float(tf)
        if not (np.isfinite(self.tf) and self.tf >= 0):
            raise ValueError(f"tf must be >= 0 s, got {tf}")
        if kaw is None:
            with np.errstate(divide="ignore", invalid="ignore"):
                self.kaw = np.where(self.kp > 0, self.ki / np.where(self.kp > 0, self.kp, 1), 0.0)
        else:
            self.kaw = np.asarray(kaw, dtype=float)
        self.coulomb_velocity = float(coulomb_velocity)
        self.deadzone_width = float(deadzone_width)
        self.n_joints = int(n_joints)
        self.u_max = float(u_max)
        self.reference = reference
        self.joint = None if joint is None else np.asarray(joint, dtype=int)
        self.reset()

    def use_preview(self, preview: BlockPreview) -> None:
        """Read ``r(t ± Ts)`` from ``preview`` (``around(t)``, rad; its ``reference`` this
        controller's) instead of sampling the reference: an outer loop that shifts the reference
        (:class:`controllers.admittance.AdmittanceController`) shifts the preview with it."""
        self._preview: BlockPreview | None = preview

    def reset(self) -> None:
        """Zero the integrator and the derivative filter; forget the past samples (and any
        outer loop's preview)."""
        self._preview = None  # the reference's preview (use_preview, or made at the first tick)
        # the state per element of the command's shape, flat (a float: the same for every one)
        self._i: NDArray[np.float64] | float = 0.0
        self._d: NDArray[np.float64] | float = 0.0
        self._y1: NDArray[np.float64] | None = None
        self._r1: NDArray[np.float64] | None = None
        self._shape: tuple[int, ...] | None = None  # the command's shape at the last tick
        # the preview block last read, its ṙ and tanh(ṙ / v_c) (rows: ticks)
        self._block: tuple[NDArray[np.float64], ...] | None = None

    def counterfactual(self, *, compensation: bool, feedback: bool) -> PID:
        """A shallow copy in the same state with the compensations (``kc``, ``deadzone``) and /
        or the feedback (``kp``, ``ki``, ``kd``, the integrator and the derivative filter)
        switched off (the command decomposition of :mod:`experiments.command_parts`)."""
        cp = copy.copy(self)
        if not compensation:
            cp.kc = np.zeros_like(self.kc)
            cp.deadzone = np.zeros_like(self.deadzone)
        if not feedback:
            cp.kp, cp.ki, cp.kd = (
                np.zeros_like(self.kp),
                np.zeros_like(self.ki),
                np.zeros_like(self.kd),
            )
            cp._i, cp._d = 0.0, 0.0
        return cp

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts, shape of ``measurement`` ``(..., n_joints)`` broadcast with the gains';
        angles in rad.  One compiled pass over the elements (:func:`controllers.pid_kernel.
        pid_tick`, the module doc's law, bit-identical to its numpy formulas)."""
        y = np.asarray(measurement, dtype=float)
        if y.shape[-1] != self.n_joints:
            raise ValueError(f"measurement must end with {self.n_joints} joints, got {y.shape}")
        r = np.asarray(reference, dtype=float)
        if r.shape != y.shape:
            np.broadcast_to(r, y.shape)  # raises where the reference does not fit
        if self.reference is not None:
            rdot, th = self._rates(t)
            if rdot.shape != y.shape:
                np.broadcast_to(rdot, y.shape)
        else:
            rb = np.broadcast_to(r, y.shape)
            rdot = np.zeros(y.shape) if self._r1 is None else (rb - self._r1) / self.Ts
            self._r1 = np.array(rb)
            th = np.tanh(rdot / self.coulomb_velocity)
        shape, G = self._gain_rows(y.shape)
        out = _compiled_tick()(
            G,
            self._state(self._i, shape),
            self._state(self._d, shape),
            _EMPTY if self._y1 is None else self._state(self._y1, shape),
            _flat(y, shape),
            _flat(r, shape),
            _flat(rdot, shape),
            _flat(th, shape),
            self._y1 is None,
            self.Ts,
            self.tf,
            self.u_max,
            self.deadzone_width,
        )
        self._i, self._d, self._y1 = out[1], out[2], out[3]
        self._shape = shape
        return out[0].reshape(shape)

    def _rates(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The preview's ``ṙ = (r(t + Ts) − r(t − Ts)) / (2 Ts)`` (rad/s) and ``tanh(ṙ / v_c)``
        at ``t``: from the block of the controller's own preview, computed once per block (the
        same elementwise operations), or per tick from an outer loop's preview."""
        pv = self._preview
        if pv is None or pv.reference is not self.reference:
            pv = self._preview = BlockPreview(self.reference, self.Ts, self.joint)
        at = pv.block_at(t) if isinstance(pv, BlockPreview) else None
        if at is None:
            q0, q1 = pv.around(t)
            rdot = (q1 - q0) / (2 * self.Ts)
            return rdot, np.tanh(rdot / self.coulomb_velocity)
        q, j = at
        if self._block is None or self._block[0] is not q:
            rd = (q[1] - q[0]) / (2 * self.Ts)
            self._block = (q, rd, np.tanh(rd / self.coulomb_velocity))
        return self._block[1][j], self._block[2][j]

    def _gain_rows(self, shape: tuple[int, ...]) -> tuple[tuple[int, ...], NDArray[np.float64]]:
        """The command's shape (``shape`` broadcast with the gains') and the gains per element,
        rows :data:`controllers.pid_kernel.GAINS` (cached until a gain is set or the shape
        changes)."""
        g = self._gains
        if g is None or g[0] != shape:
            from controllers.pid_kernel import GAINS

            arrs = [getattr(self, "_" + k) for k in GAINS]
            full = np.broadcast_shapes(shape, *(a.shape for a in arrs))
            G = np.stack([np.broadcast_to(a, full).reshape(-1) for a in arrs])
            g = self._gains = (shape, full, G)
        return g[1], g[2]

    def _state(self, x: NDArray[np.float64] | float, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """A state (flat over the last tick's shape, or one float) over the elements of
        ``shape``, flat and contiguous."""
        if isinstance(x, np.ndarray) and self._shape == shape:
            return x
        if isinstance(x, np.ndarray) and self._shape is not None:
            x = x.reshape(self._shape)
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), shape)).reshape(-1)


def _flat(a: NDArray[np.float64], shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``a`` (broadcastable to ``shape``) as a flat contiguous array that element ``e`` of
    ``shape`` reads at ``e % a.size``: ``a`` itself where its shape, leading ones dropped, ends
    ``shape`` (a per-joint reference over the twins), else ``a`` broadcast and copied."""
    s = a.shape
    while s and s[0] == 1:
        s = s[1:]
    if s != shape[len(shape) - len(s) :]:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a).reshape(-1)


def load_tuned_pid(path: str | Path | None = None) -> dict[str, Any]:
    """The tuned gains of :class:`PID` (JSON written by ``rehabtwin tune coupled``)."""
    return load_shipped(
        path, default_file=TUNED_PID_FILE, fmt="rehabtwin.tuned_pid/1", what="tuned-PID"
    )


def tuned_pid(
    *,
    Ts: float,
    reference: _Preview | None = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    path: str | Path | None = None,
    twin_config: Any = None,
    **overrides: Any,
) -> PID:
    """The strong baseline ``pid``: :class:`PID` with the gains tuned on the coupled twin.

    Parameters
    ----------
    Ts : float
        Control period (s); must equal the period of the shipped tuning.
    reference : object, optional
        Preview reference (rad) for the velocity feed-forward.
    joint_names : sequence of str
        Joints to control.
    path : path, optional
        Another tuned-PID JSON file.
    twin_config : TwinConfig, optional
        The twin driven.  When the file records a ``compensation_reference`` (the twin its
        compensations were tuned for), ``kc`` and ``deadzone`` are scaled by
        :func:`controllers.compensation.scale_compensation` (the twin's Coulomb friction and
        dead zone over the reference's); ``None`` = the reference twin; a sequence (one told
        config per twin of a batch) gives per-twin compensations.  Older files: not used.
    **overrides
        :class:`PID` arguments replacing the shipped ones.
    """
    data = load_tuned_pid(path)
    check_period(data, Ts, what="PID")
    cols = joint_columns(data, joint_names, what="tuned PID")
    g = data["params"]
    kwargs: dict[str, Any] = {
        k: np.asarray(g[k], dtype=float)[cols] for k in ("kp", "ki", "kd", "kv", "kc", "deadzone")
    }
    kwargs["coulomb_velocity"] = float(g["coulomb_velocity"])
    if "compensation_reference" in data:
        kwargs["deadzone"], kwargs["kc"] = scale_compensation(
            kwargs["deadzone"], kwargs["kc"], twin_config, data["compensation_reference"]
        )
    if reference is not None and tuple(getattr(reference, "joint_names", ())) != tuple(joint_names):
        ref_names = list(getattr(reference, "joint_names", ()))
        kwargs["joint"] = [ref_names.index(j) for j in joint_names]
    kwargs.update(overrides)
    return PID(Ts=Ts, n_joints=len(cols), reference=reference, **kwargs)


# ---------------------------------------------------------------------------- the twin's PID
@dataclass(kw_only=True)
class JointPID:
    """Discrete PID per joint, PWM output, with clamping anti-windup.

    ``u = kp e + ki Ts sum(e) + kd (e_k - e_{k-1}) / Ts`` on the angle error ``e`` (rad), then
    clipped to ``[-u_max, u_max]``; the integrator only accumulates while the output is not pushed
    further into saturation (conditional integration).

    Not the ``pid`` of the registries (that is :class:`PID`); kept for the twin's own tests and
    the viewer.  Default gains: the best worst case of a grid (kp in {400, 700, 1000, 1500},
    ki in {500, 1000, 2000, 4000}, kd in {0, 5, 10}) on three coupled twins (nominal, +2 kg payload,
    friction off)
    along the article's ellipse at Ts = 0.05 s, scored by the larger joint RMSE over the second lap
    (0.52 / 0.70 / 0.34 deg).  The nominal-only optimum (kp 1500, ki 4000, kd 5: 0.54 deg)
    limit-cycles at 11 deg with the payload, so it was not taken.

    Attributes
    ----------
    Ts : float
        Control period (s).
    kp : float
        PWM counts per rad.
    ki : float
        PWM counts per (rad·s).
    kd : float
        PWM counts per (rad/s).
    n_joints : int
    u_max : float
        Output limit (counts).
    """

    Ts: float
    kp: float = 1000.0
    ki: float = 4000.0
    kd: float = 10.0
    n_joints: int = 2
    u_max: float = float(PWM_MAX)
    _integral: NDArray[np.float64] = field(init=False, repr=False)
    _prev: NDArray[np.float64] | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        if not self.Ts > 0:
            raise ValueError(f"Ts must be > 0 s, got {self.Ts}")
        self.reset()

    def reset(self) -> None:
        """Clear the integrator and the derivative memory."""
        self._integral = np.zeros(self.n_joints)
        self._prev = None

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts for the angle error ``reference - measurement`` (rad)."""
        e = np.asarray(reference, dtype=float) - np.asarray(measurement, dtype=float)
        de = np.zeros_like(e) if self._prev is None else (e - self._prev) / self.Ts
        self._prev = e
        trial = self._integral + e * self.Ts
        u = self.kp * e + self.ki * trial + self.kd * de
        clipped = np.clip(u, -self.u_max, self.u_max)
        # conditional integration: keep the new integral only where it does not deepen saturation
        ok = (u == clipped) | (np.sign(e) != np.sign(u))
        self._integral = np.where(ok, trial, self._integral)
        u = self.kp * e + self.ki * self._integral + self.kd * de
        return np.clip(u, -self.u_max, self.u_max)
