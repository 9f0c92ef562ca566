"""The record channels of one or many twins in one compiled pass (:class:`ChannelReader`).

Same formulas as :func:`twin.plant.read_channels` (the numpy reference, tested equal): joint
angle and velocity, PWM, saturation at the driver, coupling torque, motor voltage, current,
winding temperature and output torque, and on the coupled robot the handle position and the
loop-closure gap.  One call fills one ``(nsim, columns)`` array allocated per call, and the
channels are views of its columns, so a returned channel is never overwritten by a later read.
Imported on a plant's first :meth:`~twin.batch.BatchedPlant.readouts` (numba's import is not paid
by processes that never read a plant).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

__all__ = ["ChannelReader"]


@numba.njit(cache=True)
def _read(
    qpos,
    qvel,
    act,
    ctrl,
    qacc,
    qfa,
    qfp,
    xpos,
    pwm,
    pwm_max,
    qadr,
    dadr,
    actu,
    itemp,
    icur,
    gear,
    inertia,
    res,
    kt,
    alpha,
    tref,
    tamb,
    handle,
    s1,
    s2,
    out,
    sat,
):
    """Fill ``out[i]`` = q, qd, pwm, coupling, voltage, current, temperature, torque (one block
    of n_joints each), then handle x, y and the loop gap when ``handle >= 0``; ``sat[i]``."""
    nsim = out.shape[0]  # pragma: no cover - compiled
    nj = qadr.shape[0]
    for i in range(nsim):
        im = i if res.shape[0] > 1 else 0  # motor constants: per twin, or one set for all
        ig = i if gear.shape[0] > 1 else 0
        for k in range(nj):
            d = dadr[k]
            out[i, k] = qpos[i, qadr[k]]
            out[i, nj + k] = qvel[i, d]
            out[i, 2 * nj + k] = pwm[i, k]
            sat[i, k] = abs(pwm[i, k]) >= pwm_max[i if pwm_max.shape[0] > 1 else 0]
            out[i, 3 * nj + k] = inertia[ig, k] * qacc[i, d] - qfa[i, d] - qfp[i, d]
            volt = ctrl[i, actu[k]]
            out[i, 4 * nj + k] = volt
            temp = tamb[im] + (act[i, itemp[k]] if itemp[0] >= 0 else 0.0)
            km = kt[im] * gear[ig, k]
            if icur[0] >= 0:
                cur = act[i, icur[k]]
            else:
                r = res[im] * (1 + alpha[im] * (temp - tref[im]))
                cur = (volt - km * qvel[i, d]) / r
            out[i, 5 * nj + k] = cur
            out[i, 6 * nj + k] = temp
            out[i, 7 * nj + k] = km * cur
        if handle >= 0:
            out[i, 8 * nj] = xpos[i, handle, 0]
            out[i, 8 * nj + 1] = xpos[i, handle, 1]
            g = 0.0
            for c in range(3):
                dx = xpos[i, s1, c] - xpos[i, s2, c]
                g += dx * dx
            out[i, 8 * nj + 2] = math.sqrt(g)


#: Channels of the first eight column blocks, in order.
_BLOCKS = ("q", "qd", "pwm", "coupling_torque", "voltage", "current", "temperature", "motor_torque")


class ChannelReader:
    """Reads the record channels of a plant's arrays (one MjData: leading axis of 1).

    Parameters
    ----------
    index : twin.plant.ChannelIndex
    motor : twin.plant.MotorArrays
    pwm_max : array_like
        Full scale of each twin's driver (counts), one value or one per twin.
    single : bool
        Channels without the twin axis (one MjData).
    """

    def __init__(self, index: Any, motor: Any, pwm_max: Any, *, single: bool) -> None:
        nj = len(index.qadr)
        self.nj = nj
        self.single = single
        none = np.full(nj, -1, dtype=np.int64)
        self._ints = tuple(
            np.ascontiguousarray(a, dtype=np.int64)
            for a in (
                index.qadr,
                index.dadr,
                index.actuators,
                none if index.temp is None else index.temp,
                none if index.current is None else index.current,
            )
        )
        self._gear = np.atleast_2d(np.asarray(index.gear, dtype=float))
        self._inertia = np.atleast_2d(np.asarray(index.joint_inertia, dtype=float))
        self._motor = tuple(
            np.ascontiguousarray(np.asarray(getattr(motor, f), dtype=float).reshape(-1))
            for f in (
                "resistance",
                "motor_constant",
                "tempcoef",
                "reference_temperature",
                "ambient_temperature",
            )
        )
        self._pwm_max = np.ascontiguousarray(np.asarray(pwm_max, dtype=float).reshape(-1))
        self.coupled = index.loop is not None
        self._sites = (int(index.handle), *index.loop) if self.coupled else (-1, 0, 0)
        self.columns = 8 * nj + (3 if self.coupled else 0)

    def read(self, qpos, qvel, act, ctrl, qacc, qfrc_actuator, qfrc_passive, site_xpos, pwm):
        """The channels (dict of arrays) from 2-D arrays ``(nsim, ...)``; ``site_xpos`` is
        ``(nsim, nsite, 3)`` and ``pwm`` ``(nsim, n_joints)``."""
        nsim = qpos.shape[0]
        out = np.empty((nsim, self.columns))
        sat = np.empty((nsim, self.nj), dtype=np.bool_)
        _read(
            qpos,
            qvel,
            act,
            ctrl,
            qacc,
            qfrc_actuator,
            qfrc_passive,
            site_xpos,
            pwm,
            self._pwm_max,
            *self._ints,
            self._gear,
            self._inertia,
            *self._motor,
            *self._sites,
            out,
            sat,
        )
        if self.single:
            out, sat = out[0], sat[0]
        nj = self.nj
        blk = {name: out[..., b * nj : (b + 1) * nj] for b, name in enumerate(_BLOCKS)}
        ch = {"q": blk["q"], "qd": blk["qd"], "pwm": blk["pwm"], "saturated": sat}
        ch.update((k, blk[k]) for k in _BLOCKS[3:])
        if self.coupled:
            ch["handle_xy"] = out[..., 8 * nj : 8 * nj + 2]
            ch["loop_gap"] = out[..., 8 * nj + 2]
        return ch
