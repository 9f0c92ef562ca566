"""Start-up self-calibration: dead zone, resistance, motor constant and friction from one motion.

What a real controller has, per joint and tick: the duty it set ``u`` (PWM counts), the encoder
angle ``θ`` (rad, whole counts), the measured motor current ``i`` (A) — and the datasheet
constants it was built with: the supply ``V_s`` (V), the full-scale duty ``u_max`` (counts) and
the gear ratio ``N``.  Never the simulated truth.

Electrical equation (driver law of :func:`twin.driver.pwm_to_voltage`, the winding's
``L di/dt`` neglected: ``L/R`` ≈ 0.3 ms ≪ Ts), for ``|u| > d``:

    V = s (u − d sign u) = R i + K_e ω,      s = V_s / (u_max − d),

so ``u = (R/s) i + (K_e/s) ω + d sign u`` is LINEAR in ``(R/s, K_e/s, d)``: one least-squares
fit over the samples that drive current gives the dead zone ``d``, then ``s``, the resistance
``R`` and the output-side back-EMF constant ``K_e = N K_t`` (the motor constant ``K_t`` on the
motor shaft).  Samples inside the dead zone (``|u| ≤ d̂ + 1``) are dropped and the fit repeated
(three passes).

Mechanical equation at the output, with the torque ``K_e i``:

    K_e i = τ_c sign ω + J α + g₀ + g₁ cos θ + g₂ sin θ,

over the quasi-steady moving samples (``|ω| ≥ OMEGA_MIN``, outside the Stribeck region, and
``|α| ≤ ALPHA_MAX``), ``ω`` and ``α`` the encoder's central differences: Coulomb friction
``τ_c`` (N·m), an effective inertia (α from a 5-tick moving average of ω) and the pose's
gravity terms (nuisance).  The viscous coefficient is NOT estimated: over this short motion
(two ramp speeds within ±10°) a ``b ω`` regressor absorbs the inertia of the accelerating
segments (measured: 20× the twin's value), so it is reported not identifiable and kept
nominal (:data:`VISCOUS_NOT_IDENTIFIABLE`).

Uncertainty: ordinary least-squares standard errors, propagated to ``R``, ``K_t`` by the delta
method (first order).  A parameter is **not identifiable** — reported by name, its nominal value
kept, a flag set — when its regressor is not excited: fewer than :data:`MIN_SAMPLES` samples
drive current (e.g. the dead zone exceeds the test's PWM), the command never takes both signs,
the joint does not move both ways, or the estimate's relative standard error exceeds
:data:`MAX_REL_SE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CURRENT_THRESHOLD_A",
    "MAX_REL_SE",
    "MIN_SAMPLES",
    "OMEGA_MIN",
    "JointEstimate",
    "estimate_joint",
]

#: Current below which a sample is taken to drive no current (A).
CURRENT_THRESHOLD_A = 0.03
#: Fewest samples a fit needs.
MIN_SAMPLES = 20
#: Slowest joint speed (rad/s) used by the friction fit (outside the Stribeck region, 0.1 rad/s).
OMEGA_MIN = 0.15
#: Largest |acceleration| (rad/s²) of a sample the friction fit uses (quasi-steady motion: the
#: encoder's second difference is too noisy and lagged to carry the inertia term).
ALPHA_MAX = 3.0
#: Largest relative standard error an identified value may carry.
MAX_REL_SE = 0.5
#: Why the viscous coefficient is not estimated (measured on the twin: with a ω regressor its
#: estimate is 20x the truth, absorbing the inertia of the short accelerating segments).
VISCOUS_NOT_IDENTIFIABLE = (
    "not separable from the inertia of the accelerating segments at the motion's two speeds "
    "within ±10 deg (a wider speed range needs more workspace)"
)
#: The estimated parameters (names of :class:`twin.config.TwinConfig` fields).
PARAMETERS = ("deadzone", "resistance", "motor_constant", "coulomb", "viscous")


@dataclass
class JointEstimate:
    """Estimates of one joint (SI, counts for the dead zone), their standard errors, and which
    could not be identified (``missing``: name -> reason)."""

    value: dict[str, float] = field(default_factory=dict)
    se: dict[str, float] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "value": self.value,
            "se": self.se,
            "missing": self.missing,
            "samples": self.samples,
        }


def _ols(
    Phi: NDArray[np.float64], y: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares coefficients and their covariance ``σ² (ΦᵀΦ)⁻¹``."""
    theta, *_ = np.linalg.lstsq(Phi, y, rcond=None)
    res = y - Phi @ theta
    dof = max(1, Phi.shape[0] - Phi.shape[1])
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.pinv(Phi.T @ Phi)
    return np.asarray(theta, dtype=float), np.asarray(cov, dtype=float)


def estimate_joint(
    t: ArrayLike,
    u: ArrayLike,
    theta: ArrayLike,
    current: ArrayLike,
    *,
    supply_voltage: float,
    pwm_max: float,
    gear_ratio: float,
) -> JointEstimate:
    """Estimate one joint's parameters from its calibration record (module docstring).

    Parameters
    ----------
    t : array_like, shape (N,)
        Tick times (s), uniform.
    u : array_like, shape (N,)
        Duty in effect (PWM counts).
    theta : array_like, shape (N,)
        Encoder angle (rad).
    current : array_like, shape (N,)
        Measured motor current (A).
    supply_voltage, pwm_max, gear_ratio : float
        Datasheet constants (V, counts, motor turns per output turn).

    Returns
    -------
    JointEstimate
    """
    t = np.asarray(t, dtype=float).ravel()
    u = np.asarray(u, dtype=float).ravel()
    th = np.asarray(theta, dtype=float).ravel()
    i = np.asarray(current, dtype=float).ravel()
    if not (t.shape == u.shape == th.shape == i.shape) or t.size < 5:
        raise ValueError("t, u, theta and current must be 1-D of one length >= 5")
    Ts = float(np.median(np.diff(t)))
    w = np.gradient(th, Ts)
    kern = np.ones(5) / 5.0  # the acceleration of a 5-tick moving average of the velocity
    a = np.gradient(np.convolve(w, kern, mode="same"), Ts)
    est = JointEstimate()
    # ---------------------------------------------------------------- electrical fit
    live = np.abs(i) > CURRENT_THRESHOLD_A
    d_hat = 0.0
    ok_el = False
    sel = live & (u != 0)
    for _ in range(3):
        sel = live & (np.abs(u) > d_hat + 1.0)
        if sel.sum() < MIN_SAMPLES:
            break
        if not (np.any(u[sel] > 0) and np.any(u[sel] < 0)):
            break
        Phi = np.column_stack([i[sel], w[sel], np.sign(u[sel])])
        coef, cov = _ols(Phi, u[sel])
        d_hat = max(0.0, float(coef[2]))
        ok_el = True
    est.samples["electrical"] = int(sel.sum())
    if not ok_el:
        why = (
            f"only {int(live.sum())} samples drive current (> {CURRENT_THRESHOLD_A} A): the dead "
            "zone exceeds the test's PWM, or the command never takes both signs"
        )
        for p in ("deadzone", "resistance", "motor_constant", "coulomb", "viscous"):
            est.missing[p] = (
                why
                if p in ("deadzone", "resistance", "motor_constant")
                else ("needs the motor constant (not identified)")
            )
        return est
    cR, cK, d = float(coef[0]), float(coef[1]), float(coef[2])
    s = supply_voltage / (pwm_max - d)
    ds_dd = supply_voltage / (pwm_max - d) ** 2
    R, Ke = cR * s, cK * s
    # delta method: R = cR s(d), Ke = cK s(d)
    JR = np.array([s, 0.0, cR * ds_dd])
    JK = np.array([0.0, s, cK * ds_dd])
    se = {
        "deadzone": math.sqrt(max(cov[2, 2], 0.0)),
        "resistance": math.sqrt(max(float(JR @ cov @ JR), 0.0)),
        "motor_constant": math.sqrt(max(float(JK @ cov @ JK), 0.0)) / gear_ratio,
    }
    vals = {"deadzone": d, "resistance": R, "motor_constant": Ke / gear_ratio}
    for p, v in vals.items():
        scale = max(abs(v), 1.0) if p == "deadzone" else abs(v)
        if not (math.isfinite(v) and v >= 0 and se[p] <= MAX_REL_SE * scale):
            est.missing[p] = f"estimate {v:.4g} ± {se[p]:.2g} is not determined by the motion"
        else:
            est.value[p], est.se[p] = v, se[p]
    if "motor_constant" in est.missing:
        est.missing["coulomb"] = est.missing["viscous"] = "needs the motor constant"
        return est
    # ---------------------------------------------------------------- mechanical fit
    mov = (np.abs(w) >= OMEGA_MIN) & (np.abs(a) <= ALPHA_MAX)
    est.samples["mechanical"] = int(mov.sum())
    if mov.sum() < MIN_SAMPLES or not (np.any(w[mov] > 0) and np.any(w[mov] < 0)):
        why = f"the joint did not move both ways above {OMEGA_MIN} rad/s"
        est.missing["coulomb"] = est.missing["viscous"] = why
        return est
    tau = Ke * i[mov]
    Phi = np.column_stack(
        [np.sign(w[mov]), a[mov], np.ones(int(mov.sum())), np.cos(th[mov]), np.sin(th[mov])]
    )
    cm, covm = _ols(Phi, tau)
    # the torque's own uncertainty through Ke enters at first order as cm · se(Ke)/Ke
    rel_k = se["motor_constant"] / vals["motor_constant"]
    v = float(cm[0])
    sv = math.sqrt(max(covm[0, 0], 0.0) + (v * rel_k) ** 2)
    if not (math.isfinite(v) and v >= 0 and sv <= MAX_REL_SE * abs(v)):
        est.missing["coulomb"] = f"estimate {v:.4g} ± {sv:.2g} is not determined by the motion"
    else:
        est.value["coulomb"], est.se["coulomb"] = v, sv
    est.missing["viscous"] = VISCOUS_NOT_IDENTIFIABLE
    return est
