"""The supervisor's own current sensing: its shunt amplifier's offset and noise, seeded per twin.

The supervisor does not read the model's current: it reads ``i_meas = i + offset_j + n``, with a
constant offset per twin and joint drawn once per run, ``U(-current_offset, current_offset)`` A,
and white noise ``n ~ N(0, current_noise^2)`` A at every supervisor instant, from its own
generator (``numpy.random.default_rng([seed, 25])``: not the controller's, not the encoder's).
The same seed gives the same readings.  The noise is drawn :data:`BLOCK` instants at a time (one
generator call per twin per block instead of one per instant): a generator's normal draws of a
block are the draws of as many calls one after the other, so the readings are the same numbers.

:class:`OwnEncoder` is the supervisor's own position channel when it is configured
(``supervisor.own_encoder_counts`` > 0): a second, joint-side encoder of its own resolution,
mounting offset and noise, read from the TRUE joint angle (not through the controller's encoder
or its faults), with its own generator (``numpy.random.default_rng([seed, 26])``).  Without it
the supervisor reads the controller's encoder, through the same faults.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["BLOCK", "CurrentSensing", "OwnEncoder"]

#: Supervisor instants of noise drawn at once.
BLOCK = 256


class _NoiseBlocks:
    """White noise per twin and joint drawn :data:`BLOCK` readings at a time, one generator
    call per twin per block: a generator's normal draws of a block are the draws of as many
    calls one after the other, so the readings are the same numbers."""

    def __init__(self, rngs: Sequence[np.random.Generator], n_joints: int, sigma: float) -> None:
        self.rngs, self.nj, self.sigma = rngs, n_joints, sigma
        self._block = np.zeros((0, len(rngs), n_joints))
        self._next = 0

    def next(self) -> NDArray[np.float64]:
        """The next reading's noise, ``(nsim, n_joints)``."""
        if self._next == len(self._block):
            self._block = np.stack(
                [r.normal(0.0, self.sigma, (BLOCK, self.nj)) for r in self.rngs], axis=1
            )
            self._next = 0
        self._next += 1
        return self._block[self._next - 1]


class CurrentSensing:
    """Offset and noise of the supervisor's current reading, per twin and joint.

    Parameters
    ----------
    seeds : sequence of int
        One per twin (the run seeds).
    n_joints : int
    offset, noise : float
        Offset bound (A) and noise standard deviation (A), both >= 0.
    """

    def __init__(self, seeds: Sequence[int], n_joints: int, *, offset: float, noise: float) -> None:
        self.rngs = [np.random.default_rng([int(s), 25]) for s in seeds]
        self.noise = float(noise)
        self.offset = np.array([r.uniform(-offset, offset, n_joints) for r in self.rngs])
        self._noise = _NoiseBlocks(self.rngs, n_joints, self.noise)

    def read(self, i: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(nsim, n_joints)`` true currents -> what the supervisor reads (A)."""
        out = np.asarray(i, dtype=float) + self.offset
        if self.noise > 0:
            out += self._noise.next()
        return out


class OwnEncoder:
    """The supervisor's own joint-side encoder, per twin and joint.

    It reads ``floor((q + offset_j + n) cpr / 2 pi)`` counts of the true joint angle ``q``
    (rad), with a constant mounting offset per twin and joint drawn once per run,
    ``U(-offset, offset)`` rad, and white noise ``n ~ N(0, (noise 2 pi / cpr)^2)`` rad (``noise``
    in counts) at every reading, from its own generator ``default_rng([seed, 26])``: independent
    of the controller's encoder (another device on the joint, its own counter, no fault of the
    controller's encoder reaches it) and of the current sensing.  The twin has no gear
    compliance or backlash between the motor-side and the joint-side shaft: with no fault, the
    two encoders differ by their resolutions, this offset and this noise only.

    Parameters
    ----------
    seeds : sequence of int
        One per twin (the run seeds).
    n_joints : int
    counts_per_rev : float
        Its resolution (counts per joint revolution, > 0).
    offset : float
        Mounting-offset bound (rad, >= 0).
    noise : float
        Noise standard deviation (counts, >= 0).
    """

    def __init__(
        self,
        seeds: Sequence[int],
        n_joints: int,
        *,
        counts_per_rev: float,
        offset: float,
        noise: float,
    ) -> None:
        self.rngs = [np.random.default_rng([int(s), 26]) for s in seeds]
        self.res = 2.0 * np.pi / float(counts_per_rev)
        self.noise = float(noise) * self.res
        self.offset = np.array([r.uniform(-offset, offset, n_joints) for r in self.rngs])
        self._noise = _NoiseBlocks(self.rngs, n_joints, self.noise)

    def read(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(nsim, n_joints)`` true joint angles (rad) -> the angles it reports (rad).  The
        noise is drawn in blocks, the same numbers as one draw per reading (:class:`_NoiseBlocks`,
        as :class:`CurrentSensing`)."""
        x = np.asarray(q, dtype=float) + self.offset
        if self.noise > 0:
            x = x + self._noise.next()
        return np.floor(x / self.res) * self.res
