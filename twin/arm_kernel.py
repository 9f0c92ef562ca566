"""The patient arm's tendon-length polynomial in one compiled pass (:func:`lengths`).

:class:`twin.patient.PatientIndex` models each muscle's tendon length as a tensor-product
polynomial of the normalised (shoulder, elbow) angles; this evaluates it and its joint
derivatives for a batch of postures row by row (so one twin and a batch give the same bits).
Imported on first use (numba's import is not paid by processes without an arm).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["drive_one", "lengths", "muscle_state"]


@numba.njit(cache=True)
def _lengths(q, lo, hi, coef, out_len, out_jac, want_jac):  # pragma: no cover - compiled
    n = q.shape[0]
    nm, ds, de = coef.shape
    X = np.empty(ds)
    Y = np.empty(de)
    dX = np.zeros(ds)
    dY = np.zeros(de)
    ks = 2.0 / (hi[0] - lo[0])
    ke = 2.0 / (hi[1] - lo[1])
    for i in range(n):
        x = (2.0 * q[i, 0] - (lo[0] + hi[0])) / (hi[0] - lo[0])
        y = (2.0 * q[i, 1] - (lo[1] + hi[1])) / (hi[1] - lo[1])
        X[0] = 1.0
        Y[0] = 1.0
        for a in range(1, ds):
            X[a] = X[a - 1] * x
            dX[a] = a * X[a - 1]
        for b in range(1, de):
            Y[b] = Y[b - 1] * y
            dY[b] = b * Y[b - 1]
        for m in range(nm):
            acc = 0.0
            accs = 0.0
            acce = 0.0
            for a in range(ds):
                row = 0.0
                rowe = 0.0
                for b in range(de):
                    c = coef[m, a, b]
                    row += c * Y[b]
                    rowe += c * dY[b]
                acc += X[a] * row
                if want_jac:
                    accs += dX[a] * row
                    acce += X[a] * rowe
            out_len[i, m] = acc
            if want_jac:
                out_jac[i, m, 0] = accs * ks
                out_jac[i, m, 1] = acce * ke


def lengths(
    q: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    coef: NDArray[np.float64],
    jac: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Tendon lengths (..., nm) and, with ``jac``, d(length)/d(shoulder, elbow) (..., nm, 2) at
    joint angles ``q`` (..., 2), for the polynomial ``coef`` (nm, ds+1, de+1) over the joint
    ranges ``[lo, hi]`` (rad)."""
    qa = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(-1, 2))
    nm = coef.shape[0]
    L = np.empty((len(qa), nm))
    J = np.empty((len(qa), nm, 2)) if jac else np.empty((0, nm, 2))
    _lengths(qa, lo, hi, coef, L, J, jac)
    shape = np.shape(q)[:-1]
    return L.reshape(*shape, nm), (J.reshape(*shape, nm, 2) if jac else None)


@numba.njit(cache=True)
def _muscle_state(qs, qe, ws, we, lo, hi, coef, L0, LT, L, Jl, qq, flen, fvel):  # pragma: no cover
    qq[0, 0] = qs
    qq[0, 1] = qe
    _lengths(qq, lo, hi, coef, L, Jl, True)
    for m in range(coef.shape[0]):
        flen[m] = (L[0, m] - LT[m]) / L0[m]
        fvel[m] = (Jl[0, m, 0] * ws + Jl[0, m, 1] * we) / L0[m]


def muscle_state(
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    coef: NDArray[np.float64],
    L0: NDArray[np.float64],
    LT: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(fibre length (L0), fibre lengthening velocity (L0/s)) of each muscle of ONE arm at joint
    angles ``q`` (2,) rad and velocities ``qd`` (2,) rad/s, in one compiled pass: the numbers of
    ``(lengths(q)[0] - LT) / L0`` and ``(dl/dq . qd) / L0`` (the same operations in the same
    order, so the same bits), without their per-call array handling."""
    nm = coef.shape[0]
    flen = np.empty(nm)
    fvel = np.empty(nm)
    L, J, qq = np.empty((1, nm)), np.empty((1, nm, 2)), np.empty((1, 2))
    _muscle_state(
        float(q[0]),
        float(q[1]),
        float(qd[0]),
        float(qd[1]),
        lo,
        hi,
        coef,
        L0,
        LT,
        L,
        J,
        qq,
        flen,
        fvel,
    )
    return flen, fvel


@numba.njit(cache=True)
def drive_one(
    c, pattern, reflex, hist, i, idx, fl, sv, mu, lam, gain, noisy, noise, z, out
):  # pragma: no cover
    """One arm's excitations without voluntary / tremor terms (:class:`twin.patient.MuscleDrive`
    ``excitation``'s numpy, element by element in its order, numpy's ``maximum`` / ``minimum``
    rules included (NaN and signed zeros), so the same bits): co-contraction, the delayed
    stretch reflex (``hist[i]`` written first, ``hist[idx]`` read), motor noise, clip to
    [0, 1]."""
    for m in range(pattern.shape[0]):
        e = c * pattern[m]
        if reflex:
            hist[i, m] = fl[m] + mu * sv[m]
            s = hist[idx, m] - lam[m]
            e = e + gain[m] * (s if (s >= 0.0 or s != s) else 0.0)
        if noisy:
            e = e + noise * z[m]
        e = e if (e >= 0.0 or e != e) else 0.0
        out[m] = e if (e <= 1.0 or e != e) else 1.0


@numba.njit(cache=True)
def _channels(
    sensordata,
    site_xmat,
    site_xpos,
    qpos,
    qvel,
    heading,
    sadr,
    grip,
    hand,
    handle,
    qadr,
    dadr,
    l1,
    l2,
    lo,
    hi,
    coef,
    L0,
    LT,
    F,
    q,
    qd,
    tau,
    gap,
    power,
    flen,
    fvel,
):  # pragma: no cover - compiled
    n = sensordata.shape[0]
    nm = coef.shape[0]
    L = np.empty((1, nm))
    Jl = np.empty((1, nm, 2))
    qq = np.empty((1, 2))
    for i in range(n):
        f0 = sensordata[i, sadr]
        f1 = sensordata[i, sadr + 1]
        f2 = sensordata[i, sadr + 2]
        R = site_xmat[i, grip]
        Fx = R[0] * f0 + R[1] * f1 + R[2] * f2
        Fy = R[3] * f0 + R[4] * f1 + R[5] * f2
        F[i, 0] = Fx
        F[i, 1] = Fy
        qs = qpos[i, qadr[0]]
        qe = qpos[i, qadr[1]]
        ws = qvel[i, dadr[0]]
        we = qvel[i, dadr[1]]
        q[i, 0] = qs
        q[i, 1] = qe
        qd[i, 0] = ws
        qd[i, 1] = we
        a1 = heading[i] + qs
        a2 = a1 + qe
        s1, c1, s2, c2 = np.sin(a1), np.cos(a1), np.sin(a2), np.cos(a2)
        J00 = -l1 * s1 - l2 * s2
        J01 = -l2 * s2
        J10 = l1 * c1 + l2 * c2
        J11 = l2 * c2
        vx = J00 * ws + J01 * we
        vy = J10 * ws + J11 * we
        tau[i, 0] = J00 * Fx + J10 * Fy
        tau[i, 1] = J01 * Fx + J11 * Fy
        power[i] = Fx * vx + Fy * vy
        dx = site_xpos[i, hand, 0] - site_xpos[i, handle, 0]
        dy = site_xpos[i, hand, 1] - site_xpos[i, handle, 1]
        dz = site_xpos[i, hand, 2] - site_xpos[i, handle, 2]
        gap[i] = np.sqrt(dx * dx + dy * dy + dz * dz)
        qq[0, 0] = qs
        qq[0, 1] = qe
        _lengths(qq, lo, hi, coef, L, Jl, True)
        for m in range(nm):
            flen[i, m] = (L[0, m] - LT[m]) / L0[m]
            fvel[i, m] = (Jl[0, m, 0] * ws + Jl[0, m, 1] * we) / L0[m]


def channels(
    ix: Any,
    sensordata: NDArray[np.float64],
    site_xmat: NDArray[np.float64],
    site_xpos: NDArray[np.float64],
    qpos: NDArray[np.float64],
    qvel: NDArray[np.float64],
    heading: NDArray[np.float64],
    handle: int,
    lengths_lo: NDArray[np.float64],
    lengths_hi: NDArray[np.float64],
    l1: float,
    l2: float,
) -> dict[str, NDArray[np.float64]]:
    """The arm's computed record channels (:func:`twin.patient.patient_channels`) in one pass,
    row by row: one MjData's arrays or a batch's with a leading axis."""
    batched = sensordata.ndim == 2
    sd = sensordata if batched else sensordata[None]
    n = sd.shape[0]
    xm = np.ascontiguousarray(site_xmat.reshape(n, -1, 9))
    xp = np.ascontiguousarray(site_xpos.reshape(n, -1, 3))
    qp = qpos if batched else qpos[None]
    qv = qvel if batched else qvel[None]
    hd = np.ascontiguousarray(np.broadcast_to(np.asarray(heading, dtype=float).reshape(-1), (n,)))
    nm = ix.coef.shape[0]
    out = {
        "interaction_force": np.empty((n, 2)),
        "arm_q": np.empty((n, 2)),
        "arm_qd": np.empty((n, 2)),
        "arm_interaction_torque": np.empty((n, 2)),
        "hand_gap": np.empty(n),
        "hand_power": np.empty(n),
        "muscle_fibre_length": np.empty((n, nm)),
        "muscle_stretch_velocity": np.empty((n, nm)),
    }
    _channels(
        np.ascontiguousarray(sd),
        xm,
        xp,
        np.ascontiguousarray(qp),
        np.ascontiguousarray(qv),
        hd,
        int(ix.sensor),
        int(ix.grip_site),
        int(ix.hand_site),
        int(handle),
        ix.qadr,
        ix.dadr,
        float(l1),
        float(l2),
        lengths_lo,
        lengths_hi,
        ix.coef,
        ix.L0,
        ix.LT,
        out["interaction_force"],
        out["arm_q"],
        out["arm_qd"],
        out["arm_interaction_torque"],
        out["hand_gap"],
        out["hand_power"],
        out["muscle_fibre_length"],
        out["muscle_stretch_velocity"],
    )
    if not batched:
        out = {k: v[0] for k, v in out.items()}
    return out
