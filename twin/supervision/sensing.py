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

__all__ = ["BLOCK", "CurrentSensing", "NoiseBlocks", "OwnEncoder"]

#: Supervisor instants of noise drawn at once.
BLOCK = 256


class NoiseBlocks:
    """White noise per twin and joint drawn :data:`BLOCK` readings at a time, one generator
    call per twin per block: a generator's normal draws of a block are the draws of as many
    calls one after the other, so the readings are the same numbers.

    The readings live in one buffer of ``2 BLOCK`` rows (:attr:`buffer`, never re-bound) from
    row :attr:`cursor` on (``cursor[0]``, the next reading; :attr:`filled` rows are drawn): the
    fused tick's compiled instant (:mod:`twin.fused_kernel`) reads them at the cursor and
    moves it, as :meth:`next` does, after a :meth:`reserve` of its instants.
    """

    def __init__(self, rngs: Sequence[np.random.Generator], n_joints: int, sigma: float) -> None:
        self.rngs, self.nj, self.sigma = rngs, n_joints, sigma
        #: ``(2 BLOCK, nsim, n_joints)``: the drawn readings (rows cursor .. filled - 1 unread).
        self.buffer = np.zeros((2 * BLOCK, len(rngs), n_joints))
        #: ``(1,)`` int64 each: the next reading's row, and the rows drawn.
        self.cursor = np.zeros(1, dtype=np.int64)
        self.fill = np.zeros(1, dtype=np.int64)

    @property
    def filled(self) -> int:
        """The rows of :attr:`buffer` drawn."""
        return int(self.fill[0])

    def _draw(self) -> None:
        """The unread readings moved to the front, a new block after them."""
        left = self.filled - int(self.cursor[0])
        self.buffer[:left] = self.buffer[self.cursor[0] : self.filled]
        self.buffer[left : left + BLOCK] = np.stack(
            [r.normal(0.0, self.sigma, (BLOCK, self.nj)) for r in self.rngs], axis=1
        )
        self.fill[0], self.cursor[0] = left + BLOCK, 0

    def next(self) -> NDArray[np.float64]:
        """The next reading's noise, ``(nsim, n_joints)`` (a view, valid until the next call)."""
        if self.cursor[0] == self.fill[0]:
            self._draw()
        self.cursor[0] += 1
        return self.buffer[self.cursor[0] - 1]

    def reserve(self, n: int) -> None:
        """At least ``n`` (<= BLOCK) readings drawn from the cursor on (the same numbers: the
        unread ones first, then the generator's next)."""
        if self.filled - int(self.cursor[0]) < n:
            self._draw()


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
        self.noise_blocks = NoiseBlocks(self.rngs, n_joints, self.noise)

    def read(self, i: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(nsim, n_joints)`` true currents -> what the supervisor reads (A)."""
        out = np.asarray(i, dtype=float) + self.offset
        if self.noise > 0:
            out += self.noise_blocks.next()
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
        self.noise_blocks = NoiseBlocks(self.rngs, n_joints, self.noise)

    def read(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(nsim, n_joints)`` true joint angles (rad) -> the angles it reports (rad).  The
        noise is drawn in blocks, the same numbers as one draw per reading (:class:`NoiseBlocks`,
        as :class:`CurrentSensing`)."""
        x = np.asarray(q, dtype=float) + self.offset
        if self.noise > 0:
            x = x + self.noise_blocks.next()
        return np.floor(x / self.res) * self.res
