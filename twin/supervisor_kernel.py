"""The supervisor's checks at one instant in one compiled call (:func:`instant`).

:class:`twin.supervisor.Supervisor` reads its sensors (the plant's counts through the encoder's
faults, its own current sensing, the bus, the grip's force sensor) and hands the readings to
:func:`instant`, which does the rest of the instant's arithmetic on preallocated state arrays:
the histories (the encoder angles, the back-EMF speed, the admittance's shift), the encoder and
back-EMF window speeds, the first twelve checks of :data:`twin.supervisor.CHECKS` with their
counters, timers and integrals, their ratios to the thresholds (the margins) and which twins trip
now.  (The thirteenth, ``encoder_disagreement``, compares two readings the kernel is not given:
:class:`twin.supervisor.Supervisor` fills its columns after the kernel, and only with its own
encoder configured; the kernel leaves them False and 0.)
The REACTIONS (the stop, the yield, the drive's circuits) stay in Python: the kernel says which
checks tripped and their values, the supervisor reacts.

The formulas are the ones the module docstring of :mod:`twin.supervisor` states, written out per
twin and joint in the order numpy evaluated them, so that every trip, state and margin is the
bits of the numpy code this replaces (``tests/test_supervisor_kernel.py`` compares the helpers
with numpy's; the campaigns and the rule tests are unchanged): ``J @ w`` as numpy's matmul
computes a 2 x 2 product (one fused multiply-add per row, the BLAS kernel's), the quasi-static
force ``J^-T tau`` as LAPACK's ``dgesv`` solves a 2 x 2 system (partial pivoting, the pivot's
reciprocal for the multiplier, divisions in the back-substitution).

Layouts (indices below): ``par`` the float settings, ``ipar`` the integer settings and the
count of instants seen, ``pj`` per-joint constants ``(N_PJ, n_joints)``, ``hist`` the rings
``(Hq + W + 1 + NM + 1, nsim, n_joints)`` (angles, back-EMF speed, shift), ``fj`` / ``ij``
float / integer state per twin and joint ``(N_FJ | N_IJ, nsim, n_joints)``, ``ft`` float state
per twin ``(N_FT, nsim)``, ``it`` integer state per twin ``(N_IT, nsim)``, ``worst``
``(nsim, n_checks)``, ``flags`` booleans ``(nsim, n_checks + n_joints + 1)``: the trips per
check, the back-EMF mismatch per joint, whether the twin trips now.
Imported with the supervisor (numba's compiled code is cached on disk, ``cache=True``).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from twin.driver import bridge_voltage

__all__ = ["N_CHECKS", "KernelState", "disagreement", "instant", "matvec2", "solve2"]

#: The checks (``twin.supervisor.CHECKS``), the columns of ``worst`` and of the trip flags.
N_CHECKS = 13

# ``par``: the settings (SI units) and the calibration the checks use
(
    WATCHDOG_TIMEOUT,
    HEARTBEAT_MISSED_MAX,
    SUPPLY_MIN,
    NOMINAL,
    FROZEN_TIME,
    FROZEN_CURRENT,
    FROZEN_EMF_SPEED,
    RUNAWAY_MARGIN,
    EMF_TOL,
    CURRENT_MAX,
    I2T_CURRENT,
    I2T_BUDGET,
    FOLLOWING_ERROR_MAX,
    SPEED_MAX,
    R_LO,
    R_HI,
    WORKSPACE_MARGIN,
    COUPLER_MAX,
    FORCE_MAX,
    FORCE_CROSSCHECK_TOL,
    PERIOD,
    RESISTANCE,
    KN,
    SUPPLY_VOLTAGE,
    PWM_MAX,
    DEADZONE,
    REACH,
    L1,
    N_PAR,
) = range(29)
# ``ipar``: windows (instants), joints of the coupled robot (-1: none), switches, the count
(W, NM, HQ, N_PERSIST, JA, JB, HAS_FORCE, USE_CMD, COUNT, N_PERSIST_RUNAWAY, N_IPAR) = range(11)
# ``pj``: per joint
(ENC_DIR, DRV_DIR, JR_LO, JR_HI, N_PJ) = range(5)
# ``fj``: float state per twin and joint
(STILL_SINCE, I2T, W_ENC, N_FJ) = range(4)
# ``ij``: integer state per twin and joint
(RUNAWAY_N, EMF_N, N_IJ) = range(3)
# ``ft``: float state per twin
(LAST_BEAT, MISSED, HAND_FORCE, SPEED, ENV_RATIO, N_FT) = range(6)
# ``it``: integer state per twin
(CROSS_N, N_IT) = range(2)
#: ``state`` of an armed twin (twin.supervisor.ARMED).
_ARMED = 0


def _fma_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:  # pragma: no cover - compiled
    """``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


#: ``_fma(a, b, c)`` in compiled code (numba passes the typing context itself).
_fma: Any = intrinsic(_fma_typing)


@numba.njit(cache=True, inline="always")
def _max(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.maximum(a, b)``: a NaN wins, ``a`` on a tie."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, inline="always")
def _reduce(ratio, k, j, x):  # pragma: no cover - compiled
    """``ratio[k] = np.maximum.reduce`` over the joints, one joint ``j`` at a time."""
    ratio[k] = x if j == 0 else _max(ratio[k], x)


@numba.njit(cache=True)
def matvec2(
    j00: float, j01: float, j10: float, j11: float, w0: float, w1: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """``J @ w`` of a 2 x 2 ``J`` as numpy's matmul rounds it: ``fma(J_r0, w0, J_r1 w1)``."""
    return _fma(j00, w0, j01 * w1), _fma(j10, w0, j11 * w1)


@numba.njit(cache=True)
def solve2(
    a00: float, a01: float, a10: float, a11: float, b0: float, b1: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """``np.linalg.solve(A, b)`` of a 2 x 2 ``A`` as LAPACK's ``dgesv`` rounds it (LU with
    partial pivoting, the multiplier by the pivot's reciprocal, then the triangular solves)."""
    if abs(a10) > abs(a00):  # the first largest is the pivot
        a00, a01, a10, a11 = a10, a11, a00, a01
        b0, b1 = b1, b0
    l10 = a10 * (1.0 / a00)
    u11 = a11 - l10 * a01
    y1 = b1 - l10 * b0
    x1 = y1 / u11
    x0 = (b0 - a01 * x1) / a00
    return x0, x1


@numba.njit(cache=True)
def instant(
    t,
    y,
    cur,
    bus,
    u,
    q_path,
    q_cmd,
    force,
    par,
    ipar,
    pj,
    hist,
    fj,
    ij,
    ft,
    it,
    worst,
    flags,
    state,
):  # pragma: no cover - compiled
    """One supervisor instant at ``t`` (s) after its readings: every check, every twin.

    Parameters
    ----------
    t : float
        The instant (s).
    y, cur, bus, u : ndarray
        ``(nsim, n_joints)``: the encoder's angles (rad, the counts' sign), the supervisor's
        current readings (A), the bus voltage (V) and the command it let through (counts).
    q_path : ndarray
        ``(n_joints,)``: the path's reference this tick (rad).
    q_cmd : ndarray
        ``(nsim, n_joints)``: the controller's commanded reference (rad; read when
        ``ipar[USE_CMD]``).
    force : ndarray
        ``(nsim, 2)``: the grip's force sensor (N; read when ``ipar[HAS_FORCE]``).
    par, ipar, pj, hist, fj, ij, ft, it, worst, flags, state : ndarray
        Settings and state (module docstring); the state is updated in place, ``state`` (the
        supervisor's states) is read only.

    Returns
    -------
    int
        How many twins trip at this instant (armed, a check failing).
    """
    nsim, nj = y.shape
    nc = worst.shape[1]
    ratio = np.zeros(nc)  # one twin's ratios to the thresholds (1 = at it)
    w_emf_avg = np.zeros(nj)  # one twin's back-EMF speed over the window (rad/s)
    v_cmd = np.zeros(nj)  # ... and the commanded voltage at its motors (V)
    new = 0
    for s in range(nsim):
        armed = state[s] == _ARMED
        trip = flags[s, :nc]
        trip[:] = False
        _window(s, y, cur, bus, u, par, ipar, pj, hist, fj, w_emf_avg, v_cmd)
        _check_drive(t, s, cur, bus, v_cmd, par, ipar, ft, fj, ij, hist, w_emf_avg, trip, ratio)
        _emf_bad(s, par, ipar, fj, ij, w_emf_avg, trip, ratio, flags[s, nc : nc + nj])
        _check_motion(s, q_path, q_cmd, par, ipar, pj, hist, ft, trip, ratio)
        _check_force(s, cur, force, par, ipar, pj, hist, ft, it, trip, ratio)
        # the margins while armed, and whether the twin trips now
        any_trip = False
        for k in range(nc):
            worst[s, k] = _max(worst[s, k], ratio[k] if armed else 0.0)
            any_trip |= trip[k]
        flags[s, nc + nj] = armed & any_trip
        new += flags[s, nc + nj]
    ipar[COUNT] += 1
    return new


@numba.njit(cache=True, inline="always")
def _rings(ipar, hist):  # pragma: no cover - compiled
    """The rings (angles, back-EMF speed, shift) and the count of instants before this one."""
    w_win, nm, hq = ipar[W], ipar[NM], ipar[HQ]
    qr = hist[:hq]
    er = hist[hq : hq + w_win + 1]
    sr = hist[hq + w_win + 1 : hq + w_win + nm + 2]
    return qr, er, sr, ipar[COUNT]


#: The driver law (:func:`twin.driver.bridge_voltage`, its one definition) compiled; here it is the
#: calibration's driver characteristic (the firmware's belief).
_bridge = numba.njit(cache=True, inline="always")(bridge_voltage)


@numba.njit(cache=True, inline="always")
def _v_cmd(uj, drv, bus_j, par):  # pragma: no cover - compiled
    """The terminal voltage the command gives on the measured bus (the calibration's driver
    characteristic, twin.driver.pwm_to_voltage, scaled by bus / nominal; V)."""
    volts = _bridge(uj, par[SUPPLY_VOLTAGE], par[PWM_MAX], par[DEADZONE])
    return drv * volts * bus_j / par[NOMINAL]


@numba.njit(cache=True, inline="always")
def _window(s, y, cur, bus, u, par, ipar, pj, hist, fj, w_emf_avg, v_cmd):  # pragma: no cover
    """Push twin ``s``'s angles and back-EMF speed into the rings; its encoder speed (``fj``),
    the trapezoid mean of the back-EMF speed over the window (``w_emf_avg``) and the commanded
    voltage (``v_cmd``)."""
    qr, er, _, count = _rings(ipar, hist)
    w_win, hq, P = ipar[W], ipar[HQ], par[PERIOD]
    res, kn = par[RESISTANCE], par[KN]
    c = count + 1  # instants with this one
    n = min(c, w_win + 1) - 1  # the window's periods
    for j in range(y.shape[1]):
        q = y[s, j] * pj[ENC_DIR, j]  # the angle from the counts
        i = cur[s, j]
        v_cmd[j] = _v_cmd(u[s, j], pj[DRV_DIR, j], bus[s, j], par)
        w_emf = (v_cmd[j] - res * i) / kn
        qr[count % hq, s, j] = q
        er[count % (w_win + 1), s, j] = w_emf
        if n >= 1:
            o = (count - n) % (w_win + 1)
            fj[W_ENC, s, j] = (q - qr[(count - n) % hq, s, j]) / (n * P)
            acc = 0.0
            for k in range(1, n):
                e = er[(count - n + k) % (w_win + 1), s, j]
                acc = e if k == 1 else acc + e
            w_emf_avg[j] = (acc + 0.5 * (er[o, s, j] + w_emf)) / n
        else:
            fj[W_ENC, s, j] = 0.0
            w_emf_avg[j] = w_emf


@numba.njit(cache=True, inline="always")
def _check_drive(
    t, s, cur, bus, v_cmd, par, ipar, ft, fj, ij, hist, w_emf_avg, trip, ratio
):  # pragma: no cover - compiled
    """Watchdog, supply, frozen encoder, PWM runaway, current, I2t of twin ``s``: ``trip`` and
    ``ratio`` columns 0 to 3, 5, 6."""
    qr, _, _, count = _rings(ipar, hist)
    hq, n_runaway, P = ipar[HQ], ipar[N_PERSIST_RUNAWAY], par[PERIOD]
    res, kn, nominal = par[RESISTANCE], par[KN], par[NOMINAL]
    watchdog_timeout, heartbeat_missed_max = par[WATCHDOG_TIMEOUT], par[HEARTBEAT_MISSED_MAX]
    supply_min, frozen_time = par[SUPPLY_MIN], par[FROZEN_TIME]
    frozen_current, frozen_emf_speed = par[FROZEN_CURRENT], par[FROZEN_EMF_SPEED]
    runaway_margin, current_max = par[RUNAWAY_MARGIN], par[CURRENT_MAX]
    i2t_current, i2t_budget = par[I2T_CURRENT], par[I2T_BUDGET]
    # watchdog: no heartbeat for too long, or too many missed in the counter's window
    last_beat, missed = ft[LAST_BEAT, s], ft[MISSED, s]
    trip[0] = (t - last_beat > watchdog_timeout + 1e-9) | (missed > heartbeat_missed_max)
    ratio[0] = _max((t - last_beat) / watchdog_timeout, missed / heartbeat_missed_max)
    for j in range(cur.shape[1]):
        i = cur[s, j]
        ai = abs(i)
        w_enc = fj[W_ENC, s, j]
        # supply
        if bus[s, j] < supply_min * nominal:
            trip[1] = True
        _reduce(ratio, 1, j, supply_min * nominal / _max(bus[s, j], 1e-12))
        # encoder frozen under current while the winding's voltage balance says it turns
        moved = True if count == 0 else qr[count % hq, s, j] != qr[(count - 1) % hq, s, j]
        turning = abs(w_emf_avg[j]) > frozen_emf_speed
        if moved | (ai <= frozen_current) | (not turning):
            fj[STILL_SINCE, s, j] = np.nan
        elif np.isnan(fj[STILL_SINCE, s, j]):
            fj[STILL_SINCE, s, j] = t
        still = t - fj[STILL_SINCE, s, j]  # nan where the count moves
        if still >= frozen_time - 1e-12:
            trip[2] = True
        _reduce(ratio, 2, j, 0.0 if np.isnan(still) else still)
        # PWM runaway: more current than the command can drive
        bound = (abs(v_cmd[j]) + kn * abs(w_enc)) / res + runaway_margin
        ij[RUNAWAY_N, s, j] = ij[RUNAWAY_N, s, j] + 1 if ai > bound else 0
        if ij[RUNAWAY_N, s, j] >= n_runaway:  # its own persistence (runaway_persist)
            trip[3] = True
        _reduce(ratio, 3, j, ai - bound + runaway_margin)
        # current, I2t (the integral held >= 0)
        if ai > current_max:
            trip[5] = True
        _reduce(ratio, 5, j, ai)
        fj[I2T, s, j] = _max(0.0, fj[I2T, s, j] + (i**2 - i2t_current**2) * P)
        if fj[I2T, s, j] > i2t_budget:
            trip[6] = True
        _reduce(ratio, 6, j, fj[I2T, s, j])
    ratio[2] = ratio[2] / frozen_time
    ratio[3] = ratio[3] / runaway_margin
    ratio[5] = ratio[5] / current_max
    ratio[6] = ratio[6] / i2t_budget


@numba.njit(cache=True, inline="always")
def _emf_bad(s, par, ipar, fj, ij, w_emf_avg, trip, ratio, out):  # pragma: no cover - compiled
    """Encoder motion against the back-EMF of twin ``s``: ``trip`` and ``ratio`` column 4;
    per joint, whether they disagree this instant (the window full), into ``out``."""
    nj = w_emf_avg.shape[0]
    emf_tol, n_persist = par[EMF_TOL], ipar[N_PERSIST]
    full = min(ipar[COUNT] + 1, ipar[W] + 1) - 1 >= ipar[W]
    for j in range(nj):
        emf_gap = abs(fj[W_ENC, s, j] - w_emf_avg[j])
        bad = full & (emf_gap > emf_tol)
        out[j] = bad
        ij[EMF_N, s, j] = ij[EMF_N, s, j] + 1 if bad else 0
        if ij[EMF_N, s, j] >= n_persist:
            trip[4] = True
        _reduce(ratio, 4, j, emf_gap)
    ratio[4] = (ratio[4] if full else 0.0) / emf_tol


@numba.njit(cache=True, inline="always")
def _check_motion(s, q_path, q_cmd, par, ipar, pj, hist, ft, trip, ratio):  # pragma: no cover
    """Following error (against the commanded reference, twin.supervision.commanded), handle
    speed of the robot-commanded motion, envelope of twin ``s``: columns 7 to 9."""
    qr, _, sr, count = _rings(ipar, hist)
    hq, nm, P = ipar[HQ], ipar[NM], par[PERIOD]
    a, b = ipar[JA], ipar[JB]
    following_error_max, speed_max = par[FOLLOWING_ERROR_MAX], par[SPEED_MAX]
    lo, hi, workspace_margin = par[R_LO], par[R_HI], par[WORKSPACE_MARGIN]
    ish = count % (nm + 1)
    for j in range(q_path.shape[0]):
        q = qr[count % hq, s, j]
        q_ref = q_cmd[s, j] if ipar[USE_CMD] else q_path[j]
        sr[ish, s, j] = q_ref - q_path[j]  # the admittance's shift
        follow = abs(q_ref - q)
        if follow > following_error_max:
            trip[7] = True
        _reduce(ratio, 7, j, follow)
        # a joint outside its range (-inf, inf: none set)
        if (q < pj[JR_LO, j]) | (q > pj[JR_HI, j]):
            trip[9] = True
    ratio[7] = ratio[7] / following_error_max
    ft[SPEED, s] = ft[ENV_RATIO, s] = 0.0
    if a >= 0:  # the coupled robot
        m = min(count + 1, nm + 1) - 1  # the speed filter's periods
        full_s = m == nm
        qa, qb = qr[count % hq, s, a], qr[count % hq, s, b]
        j00, j01, j10, j11 = _jacobian(qa, qb, par)
        wa = wb = 0.0
        if m >= 1:  # the window mean of w_enc - ds/dt
            o, os_ = (count - m) % hq, (count - m) % (nm + 1)
            wa = ((qa - qr[o, s, a]) - (sr[ish, s, a] - sr[os_, s, a])) / (m * P)
            wb = ((qb - qr[o, s, b]) - (sr[ish, s, b] - sr[os_, s, b])) / (m * P)
        vx, vy = matvec2(j00, j01, j10, j11, wa, wb)
        v = math.sqrt(vx * vx + vy * vy)
        if full_s & (v > speed_max):
            trip[8] = True
        ft[SPEED, s] = v if full_s else 0.0
        x = par[REACH] * math.cos(qb) - par[L1] * math.sin(qa)
        yy = par[REACH] * math.sin(qb) + par[L1] * math.cos(qa)
        r = math.sqrt(x * x + yy * yy)
        ft[ENV_RATIO, s] = _max((lo + workspace_margin) / r, r / (hi - workspace_margin))
        if (r < lo + workspace_margin) | (r > hi - workspace_margin):
            trip[9] = True
        if abs(qb - qa) > par[COUPLER_MAX]:
            trip[9] = True
    ratio[8] = ft[SPEED, s] / speed_max
    ratio[9] = ft[ENV_RATIO, s]


@numba.njit(cache=True, inline="always")
def _jacobian(qa, qb, par):  # pragma: no cover - compiled
    """twin.kinematics.jacobian of (q1, q12) = (qa, qb): J00, J01, J10, J11 (m/rad)."""
    return (
        -par[L1] * math.cos(qa),
        -par[REACH] * math.sin(qb),
        -par[L1] * math.sin(qa),
        par[REACH] * math.cos(qb),
    )


@numba.njit(cache=True, inline="always")
def _check_force(s, cur, force, par, ipar, pj, hist, ft, it, trip, ratio):  # pragma: no cover
    """The force at the hand of twin ``s``: the grip's sensor against the motor-current
    estimate (twin.supervision.cause): columns 10 and 11; ``ft[HAND_FORCE]``."""
    qr, _, _, count = _rings(ipar, hist)
    a, b, kn = ipar[JA], ipar[JB], par[KN]
    force_max, force_crosscheck_tol = par[FORCE_MAX], par[FORCE_CROSSCHECK_TOL]
    hand = gap = 0.0
    if ipar[HAS_FORCE] and a >= 0:
        qa, qb = qr[count % ipar[HQ], s, a], qr[count % ipar[HQ], s, b]
        j00, j01, j10, j11 = _jacobian(qa, qb, par)
        tau_a = pj[DRV_DIR, a] * kn * cur[s, a]
        tau_b = pj[DRV_DIR, b] * kn * cur[s, b]
        fx, fy = solve2(j00, j10, j01, j11, tau_a, tau_b)  # J^T F = tau
        sx, sy = force[s, 0], force[s, 1]
        hand = math.sqrt(sx * sx + sy * sy)
        gx, gy = sx - fx, sy - fy
        gap = math.sqrt(gx * gx + gy * gy)
    ft[HAND_FORCE, s] = hand
    if hand > force_max:
        trip[10] = True
    it[CROSS_N, s] = it[CROSS_N, s] + 1 if gap > force_crosscheck_tol else 0
    if it[CROSS_N, s] >= ipar[N_PERSIST]:
        trip[11] = True
    ratio[10] = hand / force_max
    ratio[11] = gap / force_crosscheck_tol


#: ``par``'s entries by name: the settings (``SupervisorConfig``'s names) and the calibration.
_PAR_NAMES = {
    "watchdog_timeout": WATCHDOG_TIMEOUT,
    "heartbeat_missed_max": HEARTBEAT_MISSED_MAX,
    "supply_min": SUPPLY_MIN,
    "nominal": NOMINAL,
    "frozen_time": FROZEN_TIME,
    "frozen_current": FROZEN_CURRENT,
    "frozen_emf_speed": FROZEN_EMF_SPEED,
    "runaway_margin": RUNAWAY_MARGIN,
    "emf_tol": EMF_TOL,
    "current_max": CURRENT_MAX,
    "i2t_current": I2T_CURRENT,
    "i2t_budget": I2T_BUDGET,
    "following_error_max": FOLLOWING_ERROR_MAX,
    "speed_max": SPEED_MAX,
    "r_lo": R_LO,
    "r_hi": R_HI,
    "workspace_margin": WORKSPACE_MARGIN,
    "coupler_max": COUPLER_MAX,
    "force_max": FORCE_MAX,
    "force_crosscheck_tol": FORCE_CROSSCHECK_TOL,
    "period": PERIOD,
    "resistance": RESISTANCE,
    "kn": KN,
    "supply_voltage": SUPPLY_VOLTAGE,
    "pwm_max": PWM_MAX,
    "deadzone": DEADZONE,
    "reach": REACH,
    "l1": L1,
}


@numba.njit(cache=True, inline="always")
def disagreement(
    y_ctrl, y_own, enc_dir, tol, n_persist, count, state, worst, flags, col
):  # pragma: no cover - compiled
    """``encoder_disagreement`` after :func:`instant` (its numpy formula element by element):
    per twin the worst joint's ``|(y_ctrl - y_own) enc_dir|`` (rad; NaN if any is), its run of
    instants above ``tol`` (``count``, reset at or below), the check failing after
    ``n_persist``, its ratio to ``tol`` into ``worst[:, col]`` while armed (``state`` 0), a new
    trip of an armed twin into the trip flags; the number of twins tripping now (the kernel's
    and this check's)."""
    nsim, nj = y_ctrl.shape
    new_col = flags.shape[1] - 1
    n_new = 0
    for s in range(nsim):
        gap = 0.0
        for j in range(nj):
            g = abs((y_ctrl[s, j] - y_own[s, j]) * enc_dir[j])
            if g != g:
                gap = g
                break
            if g > gap:
                gap = g
        count[s] = count[s] + 1 if gap > tol else 0
        armed = state[s] == 0
        bad = count[s] >= n_persist
        flags[s, col] = bad
        ratio = gap / tol if armed else 0.0
        w = worst[s, col]
        if ratio > w or ratio != ratio:
            worst[s, col] = ratio
        if armed and bad:
            flags[s, new_col] = True
        if flags[s, new_col]:
            n_new += 1
    return n_new


class KernelState:
    """The preallocated arrays of :func:`instant` for ``nsim`` twins of ``n_joints`` joints.

    Parameters
    ----------
    nsim, n_joints : int
    settings : mapping
        Every name of ``par`` (:data:`_PAR_NAMES`) to its value (SI units); other keys ignored.
    windows : (int, int)
        The speed window and the speed filter, in instants (>= 1).
    n_persist : int
        Instants a persistent check must fail in a row.
    n_persist_runaway : int, optional
        The same for ``pwm_runaway`` (default ``n_persist``).
    joints : (int, int)
        The columns of ``q1`` and ``q12`` (-1, -1: not the coupled robot).
    has_force : bool
        Whether the grip's force sensor is read.
    per_joint : tuple of array_like
        Encoder signs, motor mountings, joint range low and high (rad; -inf / inf: none).

    The named attributes (``w_enc``, ``i2t``, ``worst``, ``trips``, ...) are views of the
    kernel's arrays: the supervisor reads them, the kernel updates them in place.
    """

    def __init__(
        self,
        nsim: int,
        n_joints: int,
        settings: Any,
        *,
        windows: tuple[int, int],
        n_persist: int,
        n_persist_runaway: int | None = None,
        joints: tuple[int, int],
        has_force: bool,
        per_joint: tuple[Any, Any, Any, Any],
    ) -> None:
        nj = n_joints
        w, nm = int(windows[0]), int(windows[1])
        hq = max(w, nm) + 1
        self.par = np.zeros(N_PAR)
        for name, ix in _PAR_NAMES.items():
            self.par[ix] = float(settings[name])
        self.ipar = np.zeros(N_IPAR, dtype=np.int64)
        self.ipar[[W, NM, HQ, N_PERSIST, JA, JB, HAS_FORCE]] = (
            w,
            nm,
            hq,
            int(n_persist),
            *joints,
            bool(has_force),
        )
        self.ipar[N_PERSIST_RUNAWAY] = int(
            n_persist if n_persist_runaway is None else n_persist_runaway
        )
        self.pj = np.ascontiguousarray(np.array(per_joint, dtype=float).reshape(N_PJ, nj))
        self.hist = np.zeros((hq + w + 1 + nm + 1, nsim, nj))
        self.fj = np.zeros((N_FJ, nsim, nj))
        self.fj[STILL_SINCE] = np.nan
        self.ij = np.zeros((N_IJ, nsim, nj), dtype=np.int64)
        self.ft = np.zeros((N_FT, nsim))
        self.it = np.zeros((N_IT, nsim), dtype=np.int64)
        self.worst = np.zeros((nsim, N_CHECKS))
        self.flags = np.zeros((nsim, N_CHECKS + nj + 1), dtype=np.bool_)
        self.q_cmd = np.zeros((nsim, nj))
        self.no_force = np.zeros((nsim, 2))
        self.still_since, self.i2t, self.w_enc = self.fj[STILL_SINCE], self.fj[I2T], self.fj[W_ENC]
        self.runaway_n, self.emf_n = self.ij[RUNAWAY_N], self.ij[EMF_N]
        self.cross_n = self.it[CROSS_N]
        self.last_beat, self.missed = self.ft[LAST_BEAT], self.ft[MISSED]
        self.hand_force, self.speed, self.env_ratio = (
            self.ft[HAND_FORCE],
            self.ft[SPEED],
            self.ft[ENV_RATIO],
        )
        #: ``(nsim, n_checks)``: the checks failing at the last instant.
        self.trips = self.flags[:, :N_CHECKS]
        #: ``(nsim, n_joints)``: the encoder disagreed with the back-EMF at the last instant.
        self.emf_bad = self.flags[:, N_CHECKS : N_CHECKS + nj]
        #: ``(nsim,)``: the twin tripped at the last instant (armed, a check failing).
        self.new = self.flags[:, N_CHECKS + nj]

    def disagreement(
        self,
        y_ctrl: NDArray[np.float64],
        y_own: NDArray[np.float64],
        enc_dir: NDArray[np.float64],
        tol: float,
        n_persist: int,
        count: NDArray[np.int64],
        state: NDArray[np.int64],
    ) -> int:
        """:func:`disagreement` on these arrays and the kernel's (after :meth:`instant`)."""
        col = N_CHECKS - 1  # encoder_disagreement, the last check
        return int(
            disagreement(
                y_ctrl, y_own, enc_dir, tol, n_persist, count, state, self.worst, self.flags, col
            )
        )

    def command(self, q_cmd: Any) -> None:
        """The controller's commanded reference this tick, ``(nsim, n_joints)`` rad."""
        self.q_cmd[:] = q_cmd
        self.ipar[USE_CMD] = 1

    def instant(
        self,
        t: float,
        y: NDArray[np.float64],
        cur: NDArray[np.float64],
        bus: NDArray[np.float64],
        u: NDArray[np.float64],
        q_path: NDArray[np.float64],
        force: NDArray[np.float64],
        state: NDArray[np.int64],
    ) -> int:
        """:func:`instant` on these arrays; the number of twins tripping now."""
        return int(
            instant(
                t,
                y,
                cur,
                bus,
                u,
                q_path,
                self.q_cmd,
                force,
                self.par,
                self.ipar,
                self.pj,
                self.hist,
                self.fj,
                self.ij,
                self.ft,
                self.it,
                self.worst,
                self.flags,
                state,
            )
        )
