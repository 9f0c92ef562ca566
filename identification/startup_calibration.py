"""Start-up self-calibration: dead zone, resistance, motor constant and friction from one motion.

What a real controller has, per joint and tick: the duty in effect ``u`` (PWM counts), the
encoder angle ``θ`` (rad, whole counts), the measured motor current ``i`` (A) — and the constants
it was built with: the supply ``V_s`` (V), the full-scale duty ``u_max`` (counts), the gear ratio
``N`` and its own compute delay ``δ`` (s, from the sample to the new duty latching).  Never the
simulated truth.

**Why the motion is not quasi-steady.**  The motor's back-EMF damps the joint with
``K_e²/R`` ≈ 1.4 N·m·s/rad at the output (30× the gearbox's viscous friction), so its mechanical
time constant ``J R / K_e²`` is 2–10 control periods (≈ 55 ms without payload to ≈ 240 ms with
3 kg, the effective inertia the fit finds): each new duty bends the velocity within the tick, and
under the tracking ``pid`` (whose duty changes every tick) the joint never slides at a constant
speed.  The encoder's central difference is a mean over two ticks, not the velocity at the
current's sample (measured on the nominal twin: 0.10–0.14 rad/s RMS apart on ramps of
0.44–0.79 rad/s).  A static fit (``u`` against ``i`` and the encoder's
velocity; ``K_e i`` against ``sign ω`` and an acceleration) therefore biased the motor constant
(+4 %) and let the accelerating segments' inertia into the Coulomb friction (+0.21 N·m, growing
with the payload) — the bias this module's first version carried.

**The estimator.**  Per joint, between two samples the duty is piecewise constant (the old one for
``δ``, then the new one) and, while the joint slides one way, the joint obeys exactly

    V = s (u − d sign u) (|u| > d, else 0),   s = V_s / (u_max − d)     (driver law)
    V = R i + K_e ω                                                      (winding, L di/dt ≪)
    J dω/dt = K_e i − τ_c sign ω − b ω − τ₀                              (output shaft)

so ``ω`` relaxes exponentially towards ``ω∞ = (K_e V / R − τ_c sign ω − τ₀) / (K_e²/R + b)`` with
the time constant ``J / (K_e²/R + b)``.  The velocity at a sample follows from the measured
current, ``ω_k = (V_k − R i_k) / K_e``; from it and the two duties the model predicts the
encoder's advance over the tick and the current at the next sample, in closed form.  A weighted
nonlinear least-squares fit (``scipy.optimize.least_squares``) of those predictions over the
sliding ticks (the velocity above :data:`OMEGA_SLIDE` and of one sign at both samples and on
average, outside the Stribeck region) gives the dead zone ``d``, ``R``, ``K_e = N K_t``, the
effective inertia ``J`` and a constant load ``τ₀`` (nuisance), the Coulomb ``τ_c`` and the viscous
``b`` friction — no acceleration is differentiated, no velocity taken as steady.  A linear fit of
the driver and winding law (``u = (R/s) i + (K_e/s) ω̂ + d sign u``, ``ω̂`` the encoder's central
difference) starts it and decides whether current flows at all.

Uncertainty: the fit's Jacobian, ``σ² (JᵀJ)⁻¹`` with each residual kind (encoder advance,
current) weighted by its own RMS (two passes, the tick selection redone with the estimate).  A
parameter is **not identifiable** — reported by name, its nominal value kept, a flag set — when
its regressor is not excited: fewer than :data:`MIN_SAMPLES` samples drive current (e.g. the dead
zone exceeds the test's PWM), the command never takes both signs, the joint does not slide both
ways on :data:`MIN_SAMPLES` ticks, or the estimate's relative standard error exceeds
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
    "OMEGA_SLIDE",
    "JointEstimate",
    "estimate_joint",
    "predict_tick",
]

#: Current below which a sample is taken to drive no current (A).
CURRENT_THRESHOLD_A = 0.03
#: Fewest samples a fit needs.
MIN_SAMPLES = 20
#: Slowest joint speed (rad/s) of a sliding tick: 2.5× the twin's Stribeck velocity (0.1 rad/s),
#: where the breakaway excess has decayed to exp(−6.25) ≈ 0.2 % of itself.
OMEGA_SLIDE = 0.25
#: Largest relative standard error an identified value may carry.
MAX_REL_SE = 0.5
#: The estimated parameters (names of :class:`twin.config.TwinConfig` fields).
PARAMETERS = ("deadzone", "resistance", "motor_constant", "coulomb", "viscous")
#: Order of the dynamic fit's parameter vector: dead zone (counts), R (Ω), K_e (N·m/A at the
#: output), J (kg·m²), τ_c (N·m), b (N·m·s/rad), τ₀ (N·m).
_DYN = ("deadzone", "resistance", "output_constant", "inertia", "coulomb", "viscous", "load")
#: The fit's lower bounds (a value at its bound is not an estimate: :func:`estimate_joint`).
_LOWER = {
    "deadzone": 0.0,
    "resistance": 1e-3,
    "output_constant": 1e-3,
    "inertia": 1e-5,
    "coulomb": 0.0,
    "viscous": 0.0,
}


@dataclass
class JointEstimate:
    """Estimates of one joint (SI, counts for the dead zone), their standard errors, and which
    could not be identified (``missing``: name -> reason); ``nuisance`` holds the fit's other
    values (effective inertia, kg·m²; constant load, N·m)."""

    value: dict[str, float] = field(default_factory=dict)
    se: dict[str, float] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)
    nuisance: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "value": self.value,
            "se": self.se,
            "missing": self.missing,
            "samples": self.samples,
            "nuisance": self.nuisance,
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


def _volts(u: NDArray[np.float64], d: float, Vs: float, umax: float) -> NDArray[np.float64]:
    """The driver law of :func:`twin.driver.pwm_to_voltage` with dead zone ``d`` (V)."""
    mag = np.maximum(np.minimum(np.abs(u), umax) - d, 0.0)
    return np.asarray(Vs * np.sign(u) * mag / (umax - d), dtype=float)


def _relax(
    w0: NDArray[np.float64],
    V: NDArray[np.float64],
    dt: float,
    p: NDArray[np.float64],
    sgn: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Velocity (rad/s) after ``dt`` (s) at constant voltage, and the angle advanced (rad)."""
    _, R, Ke, J, tc, b, t0 = p
    c = Ke * Ke / R + b
    w_inf = (Ke * V / R - tc * sgn - t0) / c
    tau = J / c
    e = math.exp(-dt / tau) if dt > 0 else 1.0
    w1 = w_inf + (w0 - w_inf) * e
    return w1, w_inf * dt + (w0 - w_inf) * tau * (1.0 - e)


def predict_tick(
    p: ArrayLike,
    u_now: ArrayLike,
    u_next: ArrayLike,
    i_now: ArrayLike,
    *,
    Ts: float,
    delay: float,
    supply_voltage: float,
    pwm_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One tick of the sliding joint's model (module docstring), in closed form.

    Parameters
    ----------
    p : array_like, shape (7,)
        Dead zone (counts), R (Ω), K_e (N·m/A, output side), J (kg·m²), τ_c (N·m),
        b (N·m·s/rad), τ₀ (N·m).
    u_now, u_next : array_like
        Duty in effect at the sample (counts) and the one that latches ``delay`` after it.
    i_now : array_like
        Current at the sample (A).
    Ts, delay : float
        Control period and compute delay (s).
    supply_voltage, pwm_max : float
        Supply (V) and full-scale duty (counts).

    Returns
    -------
    dtheta, i_next : ndarray
        Angle advanced over the tick (rad) and the current at the next sample (A), with the
        friction's sign taken from the velocity at the sample.
    """
    q = np.asarray(p, dtype=float)
    d, R, Ke = float(q[0]), float(q[1]), float(q[2])
    Va = _volts(np.asarray(u_now, dtype=float), d, supply_voltage, pwm_max)
    Vb = _volts(np.asarray(u_next, dtype=float), d, supply_voltage, pwm_max)
    w0 = (Va - R * np.asarray(i_now, dtype=float)) / Ke
    sgn = np.sign(w0)
    w1, th1 = _relax(w0, Va, delay, q, sgn)
    w2, th2 = _relax(w1, Vb, Ts - delay, q, sgn)
    return th1 + th2, (Vb - Ke * w2) / R


def _dynamic_fit(
    Ts: float,
    u: NDArray[np.float64],
    th: NDArray[np.float64],
    i: NDArray[np.float64],
    p0: NDArray[np.float64],
    *,
    delay: float,
    Vs: float,
    umax: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int, bool]:
    """The weighted fit of :func:`predict_tick` over the sliding ticks.

    Returns the parameters, their standard errors, the ticks used and whether the joint slid
    both ways on enough ticks (False: the other values are the start, unusable)."""
    u0, u1, i0, i1 = u[:-1], u[1:], i[:-1], i[1:]
    dth = np.diff(th)
    wm = dth / Ts
    lo = np.array([_LOWER.get(k, -np.inf) for k in _DYN])
    hi = np.array([0.95 * umax, np.inf, np.inf, np.inf, np.inf, np.inf, np.inf])
    p = np.clip(np.asarray(p0, dtype=float), lo + 1e-9, hi)
    sig = np.array([1e-4, 0.01])  # rad per tick, A: a start; each pass re-weights by the RMS
    se = np.full(p.size, math.nan)
    n = 0
    for _ in range(3):
        d, R, Ke = float(p[0]), float(p[1]), float(p[2])
        w0 = (_volts(u0, d, Vs, umax) - R * i0) / Ke
        w1 = (_volts(u1, d, Vs, umax) - R * i1) / Ke
        s = np.sign(wm)
        sel = (
            (np.sign(w0) == s)
            & (np.sign(w1) == s)
            & (np.minimum(np.minimum(np.abs(w0), np.abs(w1)), np.abs(wm)) >= OMEGA_SLIDE)
        )
        n = int(sel.sum())
        if n < MIN_SAMPLES or not (np.any(s[sel] > 0) and np.any(s[sel] < 0)):
            return p, se, n, False
        a0, a1, ii, yt, yi = u0[sel], u1[sel], i0[sel], dth[sel], i1[sel]
        w = sig.copy()

        def res(q: NDArray[np.float64], a0=a0, a1=a1, ii=ii, yt=yt, yi=yi, w=w) -> Any:
            pt, pi = predict_tick(
                q, a0, a1, ii, Ts=Ts, delay=delay, supply_voltage=Vs, pwm_max=umax
            )
            return np.concatenate([(yt - pt) / w[0], (yi - pi) / w[1]])

        from scipy.optimize import least_squares  # scipy: imported by the fit only

        fit = least_squares(res, p, bounds=(lo, hi), x_scale="jac")
        p = np.asarray(fit.x, dtype=float)
        r = np.asarray(fit.fun, dtype=float)
        sig = w * np.array([math.sqrt(np.mean(r[:n] ** 2)), math.sqrt(np.mean(r[n:] ** 2))])
        Jm = np.asarray(fit.jac, dtype=float)
        cov = np.linalg.pinv(Jm.T @ Jm) * float(r @ r) / max(1, r.size - p.size)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return p, se, n, True


def _linear_only(
    est: JointEstimate,
    coef: NDArray[np.float64],
    cov: NDArray[np.float64],
    R0: float,
    s: float,
    *,
    supply_voltage: float,
    pwm_max: float,
) -> JointEstimate:
    """``est`` from the linear driver + winding fit alone (the joint did not slide): it still
    places the dead zone (counts) and the resistance (ohm; its velocity regressor is the tick's
    mean, which biases the motor constant: that one is not kept); the rest is missing.  ``s``:
    the driver's volts per count above the fitted dead zone (V)."""
    why = f"the joint did not slide both ways above {OMEGA_SLIDE} rad/s on {MIN_SAMPLES} ticks"
    d = float(coef[2])
    JR = np.array([s, 0.0, float(coef[0]) * supply_voltage / (pwm_max - d) ** 2])
    lin = {
        "deadzone": (d, math.sqrt(max(float(cov[2, 2]), 0.0))),
        "resistance": (R0, math.sqrt(max(float(JR @ cov @ JR), 0.0))),
    }
    for name in PARAMETERS:
        v, e = lin.get(name, (math.nan, math.nan))
        scale = max(abs(v), 1.0) if name == "deadzone" else abs(v)
        if math.isfinite(v) and v >= 0 and e <= MAX_REL_SE * scale:
            est.value[name], est.se[name] = v, e
        else:
            est.missing[name] = why
    return est


def estimate_joint(
    t: ArrayLike,
    u: ArrayLike,
    theta: ArrayLike,
    current: ArrayLike,
    *,
    supply_voltage: float,
    pwm_max: float,
    gear_ratio: float,
    compute_delay: float = 0.0,
) -> JointEstimate:
    """Estimate one joint's parameters from its calibration record (module docstring).

    Parameters
    ----------
    t : array_like, shape (N,)
        Tick times (s), uniform.
    u : array_like, shape (N,)
        Duty in effect at each sample (PWM counts); the duty set at tick ``k`` latches
        ``compute_delay`` after it and is ``u[k + 1]``.
    theta : array_like, shape (N,)
        Encoder angle (rad).
    current : array_like, shape (N,)
        Measured motor current (A).
    supply_voltage, pwm_max, gear_ratio : float
        Datasheet constants (V, counts, motor turns per output turn).
    compute_delay : float
        The controller's own delay from a sample to its new duty latching (s), ``< Ts``.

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
    if not (0.0 <= compute_delay < Ts):
        raise ValueError(f"compute_delay must be in [0, Ts = {Ts:g}) s, got {compute_delay}")
    w = np.gradient(th, Ts)
    est = JointEstimate()
    # ------------------------------------------- linear driver + winding fit: the start
    live = np.abs(i) > CURRENT_THRESHOLD_A
    d_hat = 0.0
    ok_el = False
    sel = live & (u != 0)
    for _ in range(3):  # every pass must stand on its own samples (above the last d̂)
        sel = live & (np.abs(u) > d_hat + 1.0)
        ok_el = bool(sel.sum() >= MIN_SAMPLES and np.any(u[sel] > 0) and np.any(u[sel] < 0))
        if not ok_el:
            break
        Phi = np.column_stack([i[sel], w[sel], np.sign(u[sel])])
        coef, cov = _ols(Phi, u[sel])
        d_hat = max(0.0, float(coef[2]))
    est.samples["electrical"] = int(sel.sum())
    if not ok_el:
        why = (
            f"only {int(sel.sum())} samples drive current (> {CURRENT_THRESHOLD_A} A) with the "
            "duty above the dead zone: the dead zone exceeds the test's PWM, or the command "
            "never takes both signs"
        )
        for name in PARAMETERS:
            est.missing[name] = (
                why
                if name in ("deadzone", "resistance", "motor_constant")
                else ("needs the motor constant (not identified)")
            )
        return est
    s = supply_voltage / (pwm_max - d_hat)
    R0, Ke0 = float(coef[0]) * s, float(coef[1]) * s
    # ------------------------------------------- the joint's model over the sliding ticks
    p0 = np.array([d_hat, max(R0, 1e-2), max(Ke0, 1e-2), 0.1, 0.5, 0.05, 0.0])
    p, se_p, n, slid = _dynamic_fit(
        Ts, u, th, i, p0, delay=compute_delay, Vs=supply_voltage, umax=pwm_max
    )
    est.samples["dynamic"] = n
    if not slid:
        return _linear_only(est, coef, cov, R0, s, supply_voltage=supply_voltage, pwm_max=pwm_max)
    vals = dict(zip(_DYN, map(float, p), strict=True))
    ses = dict(zip(_DYN, map(float, se_p), strict=True))
    at_bound = [k for k in ("inertia", "coulomb") if not vals[k] > _LOWER[k] + 2 * ses[k]]
    if at_bound:
        # the Coulomb friction or the inertia not clear of its bound (2 SE): the motion does not
        # separate the terms (e.g. one slow speed: Coulomb and viscous collinear) and the others
        # absorb what is missing, so no value of this fit is kept
        why = (
            f"the fit leaves {', '.join(at_bound)} within 2 SE of its bound "
            f"({', '.join(f'{vals[k]:.3g} ± {ses[k]:.2g}' for k in at_bound)}): the motion does "
            "not separate the joint's friction, inertia and motor terms"
        )
        for name in PARAMETERS:
            est.missing[name] = why
        est.samples["dynamic"] = n
        return est
    vals["motor_constant"] = vals["output_constant"] / gear_ratio
    ses["motor_constant"] = ses["output_constant"] / gear_ratio
    for name in PARAMETERS:
        v, e = vals[name], ses[name]
        scale = max(abs(v), 1.0) if name == "deadzone" else abs(v)
        if not (math.isfinite(v) and math.isfinite(e) and v >= 0 and e <= MAX_REL_SE * scale):
            est.missing[name] = f"estimate {v:.4g} ± {e:.2g} is not determined by the motion"
        else:
            est.value[name], est.se[name] = v, e
    est.nuisance = {"inertia": vals["inertia"], "load": vals["load"]}
    return est
