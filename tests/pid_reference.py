"""Frozen copy of the numpy tick of the strong PID as it was before the compiled kernel
(commit f6ac01e, ``controllers.pid.PID.compute``): the oracle the compiled tick is tested
against, bit for bit."""

# ruff: noqa

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers.compensation import deadzone_inverse
from controllers.pid import PID
from controllers.preview import BlockPreview


class ReferencePID(PID):
    """:class:`controllers.pid.PID` with the numpy tick of commit f6ac01e."""

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        y = np.asarray(measurement, dtype=float)
        if y.shape[-1] != self.n_joints:
            raise ValueError(f"measurement must end with {self.n_joints} joints, got {y.shape}")
        r = np.broadcast_to(np.asarray(reference, dtype=float), y.shape)
        if self.reference is not None:
            if self._preview is None or self._preview.reference is not self.reference:
                self._preview = BlockPreview(self.reference, self.Ts, self.joint)
            q0, q1 = self._preview.around(t)
            rdot = np.broadcast_to((q1 - q0) / (2 * self.Ts), y.shape)
        else:
            rdot = np.zeros_like(y) if self._r1 is None else (r - self._r1) / self.Ts
        e = r - y
        dy = np.zeros_like(y) if self._y1 is None else y - self._y1
        self._y1, self._r1 = y.copy(), np.array(r)
        self._d = (self.tf * self._d - self.kd * dy) / (self.tf + self.Ts)
        v = self.kp * e + self._i + self._d
        v = v + self.kv * rdot + self.kc * np.tanh(rdot / self.coulomb_velocity)
        v = deadzone_inverse(v, self.deadzone, self.deadzone_width, self.u_max)
        u = np.clip(v, -self.u_max, self.u_max)
        self._i = self._i + self.Ts * (self.ki * e + self.kaw * (u - v))
        return u
