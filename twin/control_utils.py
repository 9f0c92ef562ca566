"""The one controller that belongs to the plant side: open-loop playback (identification).

Every feedback controller lives in ``controllers/`` (the twin's simple PID is
:class:`controllers.pid.JointPID`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


class PlaybackController:
    """Plays a PWM sequence open loop, one row per control tick (ignores measurements).

    Parameters
    ----------
    pwm : array_like, shape (n,) or (n, n_joints)
        Commands in counts; after the last row the last row is held.
    """

    def __init__(self, pwm: ArrayLike) -> None:
        u = np.asarray(pwm, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if u.ndim != 2 or len(u) == 0 or not np.all(np.isfinite(u)):
            raise ValueError("PWM sequence must be a non-empty finite (n,) or (n, n_joints) array")
        self.pwm = u
        self._k = 0

    def reset(self) -> None:
        """Rewind to the first sample."""
        self._k = 0

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Return the next row of the sequence (counts)."""
        row = self.pwm[min(self._k, len(self.pwm) - 1)]
        self._k += 1
        return row.copy()
