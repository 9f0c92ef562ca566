"""Compliant therapy mode: an admittance outer loop around a joint-space inner controller.

The handle yields to the patient: the hand-space offset ``dx`` (m) of the reference obeys

    B d(dx)/dt + K dx = F_p,

with ``F_p`` the force the patient applies on the handle as the robot's sensing reports it
(low-pass filtered, ``filter_hz``, default 5 Hz), ``K``
the stiffness (N/m) and ``B`` the damping (N·s/m) of the virtual spring-damper; the inner
controller (``pdc``, ``pid``, ``pdc-article``) tracks ``q_ref + J(q_ref)^-1 dx`` (``J`` the
parallelogram's Jacobian, :func:`twin.kinematics.jacobian`).  ``K → ∞`` is the stiff position
loop; a soft ``K`` lets a resisting arm push the handle off the path, trading tracking error for
interaction force.  The offset is integrated by backward Euler (``dx_k+1 = (B dx_k + Ts F) /
(B + Ts K)``, stable for every K, B >= 0 with B + Ts K > 0) and clipped to ``max_offset`` m.

The inner controllers read the reference one tick ahead and behind, ``r(t ± Ts)`` (the tracking
PDC's model-inverse feed-forward targets ``r(k+1)``; both take ``ṙ`` from it for the Coulomb
compensation).  The admittance serves them the SHIFTED path there too (:class:`ShiftedPreview`):
``r(k-1) + J⁻¹ dx_k-1`` behind and ``r(k+1) + J⁻¹ dx_k+1|k`` ahead, ``dx_k+1|k`` the law's
next offset with the force held.  (With the unshifted path as the preview the feed-forward
would aim at the path while the feedback aims at the shifted reference, a jump of ``J⁻¹ dx``
every tick; with the offset at its 50 mm clip the ``pdc-rules`` inverse law then saturates, the
handle reaches 1.9 m/s and the run is invalid.)

``F_p`` comes from :class:`ForceSensing`, a tick stage (:mod:`twin.stages`) that reads, at each
tick's measurement, what a robot can measure:

* ``source = "sensor"``: the 3-axis force sensor at the grip (the ``arm_interaction_force``
  sensor), ``F_p = -interaction_force``;
* ``source = "current"``: no force sensor; the estimate from the motor currents through the
  motor model the controller is told (``K_t N`` per joint from its twin config) and the
  parallelogram's Jacobian: ``tau_m = K_t N i``, ``tau_f = coulomb tanh(qd / w) + viscous qd``
  (the calibrated gearbox friction, qd from encoder differences), quasi-static
  ``J^T F_p = -(tau_m - tau_f)`` (the robot's inertia is neglected).

Neither reads the simulated truth beyond those sensors (encoder angles, currents, force sensor).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from controllers.preview import BlockPreview
from twin.errors import ConfigError
from twin.kinematics import jacobian
from twin.protocols import twin_plant
from twin.stages import LoopView, TickStage

if TYPE_CHECKING:  # pragma: no cover
    from twin.config import TwinConfig

__all__ = ["SOURCES", "AdmittanceController", "Compliance", "ForceSensing", "ShiftedPreview"]

#: Where the compliant mode reads the patient's force.
SOURCES: tuple[str, ...] = ("sensor", "current")


@dataclass(frozen=True, kw_only=True)
class Compliance:
    """Parameters of the admittance loop (a run spec's ``compliance`` mapping).

    Attributes
    ----------
    stiffness : float
        Virtual stiffness K (N/m), >= 0.
    damping : float
        Virtual damping B (N·s/m), >= 0, with B + Ts K > 0.
    source : {"sensor", "current"}
        Force sensor at the grip, or the motor-current estimate.
    max_offset : float
        Largest hand-space offset from the path (m), > 0.
    filter_hz : float
        Cut-off of the first-order low-pass filter on the force reading (Hz), > 0.
    """

    stiffness: float = 500.0
    damping: float = 50.0
    source: str = "sensor"
    max_offset: float = 0.05
    filter_hz: float = 5.0

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> Compliance:
        """Validated parameters; errors name ``compliance.KEY`` and the valid values."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"compliance must be a mapping of {cls.keys()}, got {data!r}")
        unknown = sorted(set(data) - set(cls.keys()))
        if unknown:
            raise ConfigError(f"unknown compliance key(s) {unknown}; valid keys: {cls.keys()}")
        out = cls(**dict(data))
        for key in ("stiffness", "damping", "max_offset", "filter_hz"):
            v = getattr(out, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"compliance.{key} must be a finite number, got {v!r}")
            strict = key in ("max_offset", "filter_hz")
            if v < 0 or (strict and v == 0):
                bound = "> 0" if strict else ">= 0"
                raise ConfigError(f"compliance.{key} must be {bound}, got {v!r}")
        if out.stiffness == 0 and out.damping == 0:
            raise ConfigError("compliance.stiffness and compliance.damping cannot both be 0")
        if out.source not in SOURCES:
            raise ConfigError(f"compliance.source {out.source!r} is not one of {list(SOURCES)}")
        return cls(
            stiffness=float(out.stiffness),
            damping=float(out.damping),
            source=out.source,
            max_offset=float(out.max_offset),
            filter_hz=float(out.filter_hz),
        )

    @staticmethod
    def keys() -> list[str]:
        """The valid keys."""
        return ["damping", "filter_hz", "max_offset", "source", "stiffness"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {k: getattr(self, k) for k in self.keys()}


class ForceSensing(TickStage):
    """The patient's force on the handle as the robot senses it, read at each tick (N).

    Parameters
    ----------
    configs : sequence of TwinConfig
        The twin each controller is told (its motor constant, gear and friction calibration),
        one per twin.
    source : {"sensor", "current"}
    Ts : float
        Control period (s).
    filter_hz : float
        Cut-off of the first-order low-pass filter on the reading (Hz).
    """

    name = "force_sensing"

    def __init__(
        self,
        configs: list[TwinConfig],
        *,
        source: str,
        Ts: float,
        filter_hz: float = 5.0,
    ) -> None:
        if source not in SOURCES:
            raise ConfigError(f"compliance.source {source!r} is not one of {list(SOURCES)}")
        self.source = source
        self.Ts = float(Ts)
        # first-order low-pass, backward Euler: a = Ts / (Ts + 1 / (2 pi fc))
        self.alpha = self.Ts / (self.Ts + 1.0 / (2 * math.pi * float(filter_hz)))

        def col(values: list[float]) -> NDArray[np.float64]:  # one row per twin
            return np.asarray(values, dtype=float).reshape(-1, 1)

        self.kt = col([c.motor.motor_constant * c.motor.gear_ratio for c in configs])
        self.coulomb = col([c.friction.coulomb if c.friction.enabled else 0.0 for c in configs])
        self.viscous = col([c.friction.viscous if c.friction.enabled else 0.0 for c in configs])
        self.nsim = len(configs)
        self.value: NDArray[np.float64] = np.zeros((self.nsim, 2))

    def reset(self, loop: LoopView) -> None:
        """Bind the plant; zero the reading."""
        self.plant = twin_plant(loop.plant, self.name)
        names = tuple(loop.plant.joint_names)
        self._i = [names.index("q1"), names.index("q12")]
        self.value = np.zeros((self.nsim, 2))
        self.raw = self.value
        self._y1: NDArray[np.float64] | None = None

    def measure(self, k: int, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Read the sensor (or estimate) at ``t_k``; the measurement passes unchanged."""
        if self.source == "sensor":
            raw = -np.asarray(self.plant.interaction_force_sensor(), dtype=float)
        else:
            qd = np.zeros_like(y) if self._y1 is None else (y - self._y1) / self.Ts
            self._y1 = np.array(y, dtype=float)
            current = np.asarray(self.plant.motor_state()["current"], dtype=float)
            tau = self.kt * current - (self.coulomb * np.tanh(qd / 0.01) + self.viscous * qd)
            tau = tau[..., self._i]
            q = y[..., self._i]
            J = jacobian(q[..., 0], q[..., 1])
            raw = -np.linalg.solve(np.swapaxes(J, -1, -2), tau[..., None])[..., 0]
        self.raw = raw
        self.value = raw if k == 0 else self.value + self.alpha * (raw - self.value)
        return y

    def readouts(self, k: int) -> Mapping[str, Any]:
        """``patient_force_sensed``: the robot's reading of the force on the hand (N)."""
        return {"patient_force_sensed": -self.raw}

    def meta(self) -> Mapping[str, Any]:
        """The source."""
        return {"source": self.source}


class ShiftedPreview:
    """``r(t - Ts)`` and ``r(t + Ts)`` of the admittance-shifted path (rad), for an inner
    controller's preview (the interface of :class:`controllers.preview.BlockPreview`).

    ``around(t)`` at the tick being computed returns the path's preview with the offset
    ``J(r)⁻¹ dx`` added on the admittance's joints: the previous tick's offset behind, the
    predicted next offset ahead (:meth:`AdmittanceController.compute` sets both before calling
    the inner controller).

    Parameters
    ----------
    reference : object with ``joint(t)``
        The path (the inner controller's own reference; kept as ``reference`` so the
        controller's identity check accepts this preview).
    Ts : float
        Control period (s).
    columns : tuple of int
        The (q1, q12) columns of the reference.
    """

    def __init__(self, reference: Any, Ts: float, columns: tuple[int, int]) -> None:

        self.reference = reference
        self._path = BlockPreview(reference, Ts, None)
        self._i = list(columns)
        self.behind: NDArray[np.float64] = np.zeros(2)
        self.ahead: NDArray[np.float64] = np.zeros(2)

    def _shift(self, r: NDArray[np.float64], dx: NDArray[np.float64]) -> NDArray[np.float64]:
        shape = np.broadcast_shapes(np.shape(r), (*np.shape(dx)[:-1], np.shape(r)[-1]))
        out = np.array(np.broadcast_to(r, shape), dtype=float)
        J = jacobian(out[..., self._i[0]], out[..., self._i[1]])
        out[..., self._i] = out[..., self._i] + np.linalg.solve(J, dx[..., None])[..., 0]
        return out

    def around(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(r(t - Ts) + J⁻¹ dx_behind, r(t + Ts) + J⁻¹ dx_ahead)``, rad."""
        q0, q1 = self._path.around(t)
        return self._shift(q0, self.behind), self._shift(q1, self.ahead)


class AdmittanceController:
    """An inner joint controller tracking the path shifted by the admittance offset.

    Parameters
    ----------
    inner : Controller
        The joint-space controller (rad in, PWM counts out).
    sensing : ForceSensing
        Its force reading, updated at each tick's measurement (before :meth:`compute`).
    compliance : Compliance
    Ts : float
        Control period (s).
    joint_names : tuple of str
        The plant's joints (``q1``, ``q12``).
    """

    def __init__(
        self,
        inner: Any,
        sensing: ForceSensing,
        compliance: Compliance,
        *,
        Ts: float,
        joint_names: tuple[str, ...],
    ) -> None:
        self.inner = inner
        self.sensing = sensing
        self.compliance = compliance
        self.Ts = float(Ts)
        self._i = [joint_names.index("q1"), joint_names.index("q12")]
        self.reset()

    def reset(self) -> None:
        """Zero the offset; reset the inner controller."""
        self.inner.reset()
        self.dx: NDArray[np.float64] | float = 0.0
        self.r_cmd: NDArray[np.float64] | None = None
        ref = getattr(self.inner, "reference", None)
        joint = getattr(self.inner, "joint", None)
        # the inner controller's preview, shifted like its reference (a controller without a
        # reference extrapolates from the shifted r(k), r(k-1) it is given: consistent already)
        self.preview = (
            ShiftedPreview(ref, self.Ts, (self._i[0], self._i[1]))
            if ref is not None and joint is None and hasattr(self.inner, "use_preview")
            else None
        )

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts of the inner controller on the shifted reference (angles in rad)."""
        F = np.asarray(self.sensing.value, dtype=float)
        behind = np.zeros_like(F) + self.dx
        dx = self._step(self.dx, F)
        self.dx = dx
        r = np.array(np.broadcast_to(reference, np.shape(measurement)), dtype=float)
        J = jacobian(r[..., self._i[0]], r[..., self._i[1]])
        dq = np.linalg.solve(J, dx[..., None])[..., 0]
        r[..., self._i] = r[..., self._i] + dq
        self.r_cmd = r  # the commanded (shifted) reference: the supervisor's setpoint message
        if self.preview is not None:
            self.preview.behind, self.preview.ahead = behind, self._step(dx, F)
            self.inner.use_preview(self.preview)
        return self.inner.compute(t, measurement, r)

    def commanded_reference(self) -> NDArray[np.float64]:
        """The reference the inner controller was given at the last :meth:`compute` (rad)."""
        if self.r_cmd is None:
            raise RuntimeError("commanded_reference() before the first compute()")
        return np.array(self.r_cmd, dtype=float)

    def _step(self, dx: Any, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """The next offset (m): backward Euler of ``B ẋ + K x = F``, clipped to max_offset."""
        c = self.compliance
        nxt = (c.damping * dx + self.Ts * F) / (c.damping + self.Ts * c.stiffness)
        n = np.linalg.norm(nxt, axis=-1, keepdims=True)
        return np.where(n > c.max_offset, nxt * (c.max_offset / np.maximum(n, 1e-300)), nxt)
