"""The preview a controller reads at each tick, sampled for a block of ticks at once.

A tracking controller needs the reference one tick ahead and behind, ``r(t_k ± Ts)`` (rad), at
every tick ``t_k = k Ts``.  :class:`BlockPreview` samples the reference at ``j Ts ± Ts`` for
``block`` ticks ``j = k, k+1, ...`` in one call of ``reference.joint`` (the ellipse's inverse
kinematics costs about as much for 128 instants as for 2), and serves the following ticks from
that block.  The instants are the same numbers (``j * Ts - Ts`` and ``j * Ts + Ts`` with
``j * Ts == t`` exactly, as the loop's tick times are), so the values equal per-tick sampling up
to the reference's own vectorisation; a time off the grid is sampled directly.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BlockPreview"]


class BlockPreview:
    """``r(t − Ts)`` and ``r(t + Ts)`` of ``reference`` (rad), served from blocks of ticks.

    Parameters
    ----------
    reference : object with ``joint(t) -> (n, n_joints)``
    Ts : float
        Control period (s).
    columns : array of int, optional
        Columns of the reference to keep (default all).
    block : int
        Ticks sampled per call of the reference.
    """

    def __init__(self, reference: Any, Ts: float, columns: Any = None, block: int = 64) -> None:
        self.reference = reference
        self.Ts = float(Ts)
        self.columns = columns
        self.block = int(block)
        self._k0 = -1
        self._q: NDArray[np.float64] | None = None  # (2, block, n_joints)

    def _sample(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        q = np.asarray(self.reference.joint(t), dtype=float)
        return q if self.columns is None else q[:, self.columns]

    def around(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(r(t − Ts), r(t + Ts))``, each of shape (n_joints,)."""
        at = self.block_at(t)
        if at is not None:
            q, j = at
            return q[0, j], q[1, j]
        h = self.Ts
        q = self._sample(np.array([t - h, t + h]))
        return q[0], q[1]

    def block_at(self, t: float) -> tuple[NDArray[np.float64], int] | None:
        """The block serving the tick at ``t`` (s) and the tick's row in it, ``(q, j)``:
        ``q[0, j], q[1, j] = r(t − Ts), r(t + Ts)``, ``q`` of shape (2, block, n_joints) and a
        new array for each block sampled (what a controller derives from a block it can keep
        until ``q`` changes); ``None`` for a time off the tick grid."""
        h = self.Ts
        k = round(t / h)
        if not (k >= 0 and k * h == t):
            return None
        if self._q is None or not (self._k0 <= k < self._k0 + self.block):
            tk = np.arange(k, k + self.block) * h
            q = self._sample(np.concatenate([tk - h, tk + h]))
            self._q, self._k0 = q.reshape(2, self.block, -1), k
        return self._q, k - self._k0
