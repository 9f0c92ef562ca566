"""Compiled batch simulation of the PDC on its own TS model (the GWO cost ``RMS_GWO``).

:func:`pdc_rmse_batch` simulates, for every gain set of a pack, the closed loop of
:class:`controllers.pdc.PDCController` (same law, same premise handling, same saturation) around
the TS model used as the plant (:class:`identification.ts_plant.TSPlant`: ``θ(k+1)`` is the TS
prediction with the applied ``u(k)`` in its premise) and returns the tracking RMSE in degrees

    RMSE = sqrt( (1/N) Σ_{k=0..N−1} (θ(k) − r(k))² )          (article Eq. 39)

over the ``N`` control ticks — the same samples as :func:`twin.metrics.joint_rmse_deg` of a
:func:`twin.loop.run_closed_loop` record of duration ``N·Ts`` (tick ``k`` measures ``θ(k)``, then
commands ``u(k)``), so ``RMS_GWO`` and ``RMS_SIMU`` are computed on identical grids.  The
reference needs one sample more, ``r(N)``, for the feed-forward preview at the last tick.

The loop over the pack is a numba ``prange``: it uses every core numba is allowed
(``NUMBA_NUM_THREADS``); each gain set is simulated independently, so the result does not depend
on the thread count.  A run whose angle leaves ±1e6 deg or turns non-finite scores ``inf``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.pdc import LAWS, PREMISES, TSArrays

__all__ = ["pdc_rmse_batch", "pdc_simulate"]

_DIVERGED = 1e6


@numba.njit(cache=True, inline="always")
def _memb(cen, sig, i, x, out):  # pragma: no cover - compiled
    """Memberships of input ``i`` scaled by their maximum (log-domain safe, max entry 1)."""
    m = -np.inf
    for j in range(out.shape[0]):
        z = (x - cen[i, j]) / sig[i, j]
        out[j] = -0.5 * z * z
        if out[j] > m:
            m = out[j]
    for j in range(out.shape[0]):
        out[j] = math.exp(out[j] - m)


@numba.njit(cache=True, inline="always")
def _firing(rules, m0, m1, m2, h):  # pragma: no cover - compiled
    """Normalised firing ``h`` from per-input memberships (each scaled so its max is 1)."""
    s = 0.0
    for i in range(rules.shape[0]):
        w = m0[rules[i, 0]] * m1[rules[i, 1]] * m2[rules[i, 2]]
        h[i] = w
        s += w
    for i in range(rules.shape[0]):
        h[i] /= s


@numba.njit(cache=True, inline="always")
def _law(h, K, a1, a2, b, c, e0, e1, r, r1, rn, ff, b_min, umax):  # pragma: no cover
    k0 = 0.0
    k1 = 0.0
    for i in range(h.shape[0]):
        k0 += h[i] * K[i, 0]
        k1 += h[i] * K[i, 1]
    u = -(k0 * e0 + k1 * e1)
    if ff:
        bbar = 0.0
        pred = 0.0
        for i in range(h.shape[0]):
            bbar += h[i] * b[i]
            pred += h[i] * (a1[i] * r + a2[i] * r1 + c[i])
        if abs(bbar) < b_min:
            bbar = b_min if bbar >= 0.0 else -b_min
        u += (rn - pred) / bbar
    if u > umax:
        u = umax
    elif u < -umax:
        u = -umax
    return u


@numba.njit(cache=True)
def _simulate(
    cen, sig, rules, a1, a2, b, c, K, ref, rnext, th0, ff, n_fp, b_min, umax, out
):  # pragma: no cover - compiled
    """One closed-loop run; returns the sum of squared errors, writes θ(0..N) into ``out``."""
    r_n = rules.shape[0]
    n_mf = cen.shape[1]
    m0 = np.empty(n_mf)
    m1 = np.empty(n_mf)
    m2 = np.empty(n_mf)
    h = np.empty(r_n)
    n = ref.shape[0] - 1
    th = th0
    th1 = th0
    r1 = ref[0]
    u_prev = 0.0
    sse = 0.0
    if out.shape[0] > 0:
        out[0] = th
    for k in range(n):
        r = ref[k]
        e0 = th - r
        e1 = th1 - r1
        rn = rnext[k]
        u = u_prev
        _memb(cen, sig, 0, th, m0)  # theta(k), theta(k-1) memberships: shared by all premises
        _memb(cen, sig, 1, th1, m1)
        for _ in range(n_fp):
            _memb(cen, sig, 2, u, m2)
            _firing(rules, m0, m1, m2, h)
            u = _law(h, K, a1, a2, b, c, e0, e1, r, r1, rn, ff, b_min, umax)
        # plant: TS prediction with the applied u(k) in the premise
        _memb(cen, sig, 2, u, m2)
        _firing(rules, m0, m1, m2, h)
        y = 0.0
        for i in range(r_n):
            y += h[i] * (a1[i] * th + a2[i] * th1 + b[i] * u + c[i])
        d = th - r
        sse += d * d
        th1 = th
        th = y
        r1 = r
        u_prev = u
        if out.shape[0] > 0:
            out[k + 1] = th
        if not (abs(th) < _DIVERGED):
            return np.inf
    return sse


@numba.njit(cache=True, parallel=True)
def _batch(cen, sig, rules, a1, a2, b, c, K, ref, rnext, th0, ff, n_fp, b_min, umax):
    s = K.shape[0]  # pragma: no cover - compiled
    n = ref.shape[0] - 1
    res = np.empty(s)
    empty = np.empty(0)
    for i in numba.prange(s):
        sse = _simulate(
            cen, sig, rules, a1, a2, b, c, K[i], ref, rnext, th0, ff, n_fp, b_min, umax, empty
        )
        res[i] = math.sqrt(sse / n) if math.isfinite(sse) else np.inf
    return res


def _prepare(
    ts: TSArrays, ref_deg: ArrayLike, rnext_deg: ArrayLike | None, law: str, premise_u: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r}; valid: {LAWS}")
    if premise_u not in PREMISES:
        raise ValueError(f"unknown premise_u {premise_u!r}; valid: {PREMISES}")
    ref = np.ascontiguousarray(np.asarray(ref_deg, dtype=float).reshape(-1))
    if ref.size < 2 or not np.all(np.isfinite(ref)):
        raise ValueError("ref_deg must hold at least 2 finite samples r(0..N) in deg")
    if rnext_deg is None:
        rnext = np.empty(ref.size - 1)
        rnext[:] = ref[1:]
    else:
        rnext = np.ascontiguousarray(np.asarray(rnext_deg, dtype=float).reshape(-1))
        if rnext.size != ref.size - 1:
            raise ValueError(f"rnext_deg must have N = {ref.size - 1} samples, got {rnext.size}")
    if law != "feedforward":
        rnext = np.ascontiguousarray(ref[:-1])
    return ref, rnext, law == "feedforward"


def pdc_rmse_batch(
    ts: TSArrays,
    gains: ArrayLike,
    ref_deg: ArrayLike,
    *,
    theta0_deg: float = 0.0,
    law: str = "feedforward",
    premise_u: str = "previous",
    n_fixed_point: int = 5,
    b_min: float = 1e-2,
    pwm_limit: float = 255.0,
    rnext_deg: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Tracking RMSE (deg) of the PDC on its TS model for a pack of gain sets.

    Parameters
    ----------
    ts : TSArrays
        The TS model (plant and controller premise), see :func:`controllers.pdc.ts_arrays`.
    gains : array_like, shape (S, r, 2)
        One gain set per agent (PWM counts per degree).
    ref_deg : array_like, shape (N + 1,)
        Reference ``r(0), …, r(N)`` in degrees, sampled at the control period.
    theta0_deg : float
        Initial angle; the model starts at rest, ``θ(−1) = θ(0)``, ``u(−1) = 0``.
    law, premise_u, n_fixed_point, b_min, pwm_limit
        As in :class:`controllers.pdc.PDCController`.
    rnext_deg : array_like, shape (N,), optional
        The ``r(k+1)`` the feed-forward law sees at tick ``k``; default the true next sample
        (what a ``preview`` reference gives the Python controller).

    Returns
    -------
    ndarray, shape (S,)
        RMSE over the ticks ``k = 0 … N−1`` in degrees (``inf`` for diverged runs).
    """
    K = np.ascontiguousarray(np.asarray(gains, dtype=float))
    if K.ndim != 3 or K.shape[1:] != (ts.n_rules, 2):
        raise ValueError(f"gains must have shape (S, {ts.n_rules}, 2), got {K.shape}")
    ref, rnext, ff = _prepare(ts, ref_deg, rnext_deg, law, premise_u)
    n_fp = int(n_fixed_point) if premise_u == "fixed_point" else 1
    return _batch(
        *ts.kernel_model(),
        K,
        ref,
        rnext,
        float(theta0_deg),
        ff,
        n_fp,
        float(b_min),
        float(pwm_limit),
    )


def pdc_simulate(
    ts: TSArrays,
    gains: ArrayLike,
    ref_deg: ArrayLike,
    *,
    theta0_deg: float = 0.0,
    law: str = "feedforward",
    premise_u: str = "previous",
    n_fixed_point: int = 5,
    b_min: float = 1e-2,
    pwm_limit: float = 255.0,
    rnext_deg: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Trajectory ``θ(0), …, θ(N)`` (deg) of one gain set (arguments as :func:`pdc_rmse_batch`).

    Entries after a divergence are left undefined; check the RMSE first.
    """
    K = np.ascontiguousarray(np.asarray(gains, dtype=float))
    if K.shape != (ts.n_rules, 2):
        raise ValueError(f"gains must have shape ({ts.n_rules}, 2), got {K.shape}")
    ref, rnext, ff = _prepare(ts, ref_deg, rnext_deg, law, premise_u)
    n_fp = int(n_fixed_point) if premise_u == "fixed_point" else 1
    out = np.full(ref.size, np.nan)
    _simulate(
        *ts.kernel_model(),
        K,
        ref,
        rnext,
        float(theta0_deg),
        ff,
        n_fp,
        float(b_min),
        float(pwm_limit),
        out,
    )
    return out
