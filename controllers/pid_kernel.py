"""The tick of the strong PID (:class:`controllers.pid.PID`) for every (twin, joint) element in
one compiled pass (:func:`pid_tick`).

Same law, same floating-point operations in the same order as the numpy formulas it replaced
(the module doc of :mod:`controllers.pid`), so the commands are bit-identical:

    D ← (Tf D − kd (y − y₁)) / (Tf + Ts)
    v = ((kp e + I) + D + kv ṙ) + kc tanh(ṙ / v_c)
    v ← v (1 − dz / u_max) + dz clip(v / w, −1, 1)        dead-zone inverse
    u = clip(v, ±u_max),   I ← I + Ts (ki e + kaw (u − v))

``tanh(ṙ / v_c)`` comes in computed by numpy (its ``tanh`` need not round as the C library's
does), the rest is elementwise arithmetic, which IEEE 754 rounds the same in both.  Compiled on
first use and cached on disk (numba ``cache=True``), as the PDC's tick
(:func:`controllers.tracking_pdc._tick`).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["GAINS", "pid_tick"]

#: The rows of the gain array handed to :func:`pid_tick`, in order.
GAINS: tuple[str, ...] = ("kp", "ki", "kd", "kv", "kc", "deadzone", "kaw")


@numba.njit(cache=True)
def pid_tick(G, I, D, y1, y, r, rdot, th, first, Ts, tf, u_max, width):
    """One tick of :class:`controllers.pid.PID` for its ``n`` elements (twins × joints).

    Parameters
    ----------
    G : ndarray, shape (7, n)
        The gains per element, rows :data:`GAINS` (counts per rad, per rad·s, s·counts per rad,
        counts per rad/s, counts, counts, 1/s).
    I, D, y1 : ndarray, shape (n,)
        Integrator (counts), derivative filter (counts), last measurement (rad; not read when
        ``first``); read only: the new state is returned.
    y, r, rdot, th : ndarray, shape (n,) or (m,)
        Measurement (rad), reference (rad), its speed (rad/s) and ``tanh(ṙ / v_c)``: one value
        per element, or ``m`` values repeated along the elements (element ``e`` reads
        ``e % m``: a reference per joint broadcast over the twins).
    first : bool
        No past measurement: the derivative's increment is zero.
    Ts, tf, u_max, width : float
        Period (s), derivative filter constant (s), saturation (counts), dead-zone blend width
        (counts).

    Returns
    -------
    ndarray, shape (4, n)
        Rows: the command ``u`` (counts), then the new ``I``, ``D`` and ``y₁``.
    """  # pragma: no cover - compiled
    n = G.shape[1]
    ny = y.shape[0]
    nr = r.shape[0]
    nd = rdot.shape[0]
    nt = th.shape[0]
    out = np.empty((4, n))
    den = tf + Ts
    for e in range(n):
        re = r[e % nr]
        rde = rdot[e % nd]
        ye = y[e % ny]
        err = re - ye
        dy = 0.0 if first else ye - y1[e]
        d = (tf * D[e] - G[2, e] * dy) / den
        v = G[0, e] * err + I[e] + d
        v = v + G[3, e] * rde + G[4, e] * th[e % nt]
        dz = G[5, e]
        c = v / width
        c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
        v = v * (1.0 - dz / u_max) + dz * c
        u = u_max if v > u_max else (-u_max if v < -u_max else v)
        out[0, e] = u
        out[1, e] = I[e] + Ts * (G[1, e] * err + G[6, e] * (u - v))
        out[2, e] = d
        out[3, e] = ye
    return out
