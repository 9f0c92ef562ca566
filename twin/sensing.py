"""Measure and command like the robot: encoder count noise, the integer duty, the computation delay.

The plant's :meth:`measure` already reports whole encoder counts (``encoder.counts_per_rev``).
Three tick stages (:mod:`twin.stages`) add what an ideal twin leaves out, each from its twin's
configuration (one per twin of a batch, so a batch gives every twin its own inline run):

* :class:`EncoderNoise` — ``round(noise_counts * z)`` extra counts per sample, ``z ~ N(0, 1)``
  drawn from the run's seed (``encoder.noise_counts``);
* :class:`DutyQuantiser` — the command rounded to whole duty steps (``driver.pwm_resolution``
  counts; the article's H-bridge takes an integer duty);
* :class:`ComputeDelay` — the new duty latches ``timing.delay + U(0, timing.jitter)`` after the
  sample (rounded to the physics step); the previous duty holds until then.

:func:`sensing_stages` builds the ones a configuration needs, in that order.  Each draws its
random numbers once per run, at :meth:`reset`, from ``numpy.random.default_rng([seed, stream])``
(one stream per stage), so the same seed gives the same samples whatever the batch.

Each stage is written once, over rows of twins ``(nsim, n_joints)``: a plant of one twin is a
batch of one, its ``(n_joints,)`` arrays seen as one row (:func:`_rows`) and given back in the
plant's own shape.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from twin.config import TwinConfig
from twin.errors import TimingError
from twin.stages import LoopView, TickStage

if TYPE_CHECKING:  # pragma: no cover
    from twin.protocols import Plant

__all__ = ["ComputeDelay", "DutyQuantiser", "EncoderNoise", "sensing_stages"]

#: Random stream of each stage (the second word of the generator's seed sequence).
_STREAM_NOISE, _STREAM_JITTER = 1, 2


def _rows(a: NDArray[np.float64], nsim: int) -> NDArray[np.float64]:
    """``a`` as rows of twins, (nsim, n_joints): a view of a plant's (n_joints,) or
    (nsim, n_joints) array."""
    return np.reshape(a, (nsim, -1))


def _seeds(seed: int | Sequence[int], n: int) -> list[int]:
    flat = np.atleast_1d(np.asarray(seed))
    seeds = [int(flat[0])] * n if np.ndim(seed) == 0 else [int(s) for s in flat]
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for {n} twins")
    return seeds


class EncoderNoise(TickStage):
    """Count noise of the encoders: ``y + round(sigma z) * resolution`` per joint and sample.

    Parameters
    ----------
    noise_counts : sequence of float
        Standard deviation (counts), one per twin.
    counts_per_rev : sequence of int
        Encoder resolution (counts/rev), one per twin.
    seeds : sequence of int
        Seed of each twin's run.
    """

    name = "encoder_noise"

    def __init__(
        self, noise_counts: Sequence[float], counts_per_rev: Sequence[int], seeds: Sequence[int]
    ) -> None:
        self._sigma = list(map(float, noise_counts))
        self._res = [2.0 * np.pi / c if c else 0.0 for c in counts_per_rev]
        self._seeds = list(seeds)
        self._offsets: NDArray[np.float64] | None = None  # (n, nsim, n_joints)

    def reset(self, loop: LoopView) -> None:
        """Draw every sample's extra counts of the run (one generator per twin)."""
        nj = len(loop.plant.joint_names)
        rows = []
        for sigma, res, seed in zip(self._sigma, self._res, self._seeds, strict=True):
            z = np.random.default_rng([seed, _STREAM_NOISE]).standard_normal((loop.n, nj))
            rows.append(np.rint(sigma * z) * res)
        self._offsets = np.stack(rows, axis=1)  # (n, nsim, nj)

    def measure(self, k: int, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The measured angles with this sample's extra counts (rad), in ``y``'s shape."""
        assert self._offsets is not None, "reset() first"
        off = self._offsets[k]
        return y + (off if off.shape == np.shape(y) else off.reshape(np.shape(y)))

    def meta(self) -> Mapping[str, Any]:
        """Standard deviations (counts) and seeds."""
        return {"noise_counts": self._sigma, "seeds": self._seeds}


class DutyQuantiser(TickStage):
    """The command rounded to whole duty steps: ``round(u / step) * step`` (counts).

    Parameters
    ----------
    resolution : sequence of float
        Duty step (counts), one per twin; 0 leaves that twin's command continuous.
    """

    name = "duty"

    def __init__(self, resolution: Sequence[float]) -> None:
        self._resolution = list(map(float, resolution))
        step = np.asarray(self._resolution, dtype=float)[:, None]  # (nsim, 1)
        self._step = np.where(step > 0, step, 1.0)
        self._on = step > 0
        self._unit = all(r == 1.0 for r in self._resolution)  # whole counts everywhere

    def command(
        self, k: int, t: float, y: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Whole duty steps (counts); twins with resolution 0 unchanged."""
        if self._unit:
            return np.rint(u)
        rows = _rows(u, len(self._resolution))
        out = np.where(self._on, np.rint(rows / self._step) * self._step, rows)
        return out.reshape(np.shape(u))

    def meta(self) -> Mapping[str, Any]:
        """Duty steps (counts)."""
        return {"pwm_resolution": self._resolution}


class ComputeDelay(TickStage):
    """The microcontroller's computation delay: the new duty latches after ``delay + U(0, jitter)``.

    Each twin's new command latches at its own substep ``round((delay + jitter * v) /
    timestep)``, ``v ~ U(0, 1)`` from the run's seed.  The twins of a batch latch at different
    substeps, so this stage latches the commands itself (:attr:`~twin.stages.TickStage.latches`:
    the drivers hold their last command from ``t_k``) and applies each twin's new one by
    interrupting the tick there (:meth:`twin.stages.TickStage.on_interrupt`); a plant of one
    twin is a batch of one.  The
    record's ``pwm`` at ``t_k`` is therefore the duty in effect at ``t_k``; ``u_ctrl`` is the
    one just computed.  The plant must say what its drivers hold (``latched_command()``).

    Parameters
    ----------
    delay, jitter : sequence of float
        Delay and largest extra delay (s), one per twin.
    seeds : sequence of int
        Seed of each twin's run.

    Raises
    ------
    TimingError
        At :meth:`reset`, if a twin's ``delay + jitter`` reaches the control period.
    """

    name = "compute_delay"
    latches = True

    def __init__(
        self, delay: Sequence[float], jitter: Sequence[float], seeds: Sequence[int]
    ) -> None:
        self._delay = list(map(float, delay))
        self._jitter = list(map(float, jitter))
        self._seeds = list(seeds)
        self._latch: NDArray[np.int64] | None = None  # (n, nsim)
        self._new: NDArray[np.float64] | None = None

    def reset(self, loop: LoopView) -> None:
        """Draw every tick's latch substep of the run; the held duty starts at 0."""
        dt, nstep = float(loop.plant.timestep), loop.nstep
        cols = []
        for delay, jitter, seed in zip(self._delay, self._jitter, self._seeds, strict=True):
            if delay + jitter >= loop.Ts:
                raise TimingError(
                    f"timing.delay + timing.jitter = {delay + jitter:.6g} s must stay below the "
                    f"control period Ts = {loop.Ts} s"
                )
            v = np.random.default_rng([seed, _STREAM_JITTER]).random(loop.n) if jitter else 0.0
            latch = np.minimum(np.rint((delay + jitter * np.asarray(v)) / dt), nstep - 1)
            cols.append(np.broadcast_to(latch, (loop.n,)))
        self._latch = np.stack(cols, axis=1).astype(np.int64)
        self._marks = [tuple(sorted(set(row))) for row in self._latch.tolist()]
        self._new = None

    @property
    def latch_substeps(self) -> NDArray[np.int64]:
        """The physics substep at which each tick's new duty latches, per twin, shape
        (ticks, nsim) (drawn at :meth:`reset`; a copy)."""
        if self._latch is None:
            raise RuntimeError("the latch substeps are drawn at reset(): reset the loop first")
        return self._latch.copy()

    def command(
        self, k: int, t: float, y: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Keep each twin's new duty for its own substep (latched by :meth:`on_interrupt`; until
        then each driver holds what it holds: its last duty, or a command another stage latched
        since, e.g. a supervisor's brake between ticks)."""
        self._new = np.array(u, dtype=float)
        return u

    def interrupts(self, k: int, nstep: int) -> Sequence[int]:
        """The distinct latch substeps of the twins at tick ``k``."""
        return self._marks[k]

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """Latch the new duty of the twins whose delay ends at substep ``j``."""
        assert self._latch is not None and self._new is not None
        if len(self._marks[k]) == 1:  # every twin latches at this one substep (one twin: always)
            plant.apply(self._new)
            return
        due = self._latch[k] == j
        # the others keep what their driver holds (a stage may have latched a twin since t_k)
        held = plant.latched_command()  # type: ignore[attr-defined]
        rows = _rows(held, len(due)).copy()
        rows[due] = _rows(self._new, len(due))[due]
        plant.apply(rows.reshape(np.shape(held)))  # the plant copies what it latches

    def fused_command(self, k: int) -> NDArray[np.float64] | None:
        """The duty the fused tick (:mod:`twin.fused`) latches at this stage's mark of tick
        ``k``: the new duty when every twin latches at one substep (as :meth:`on_interrupt`
        does then), else None (the Python way)."""
        if self._new is None or len(self._marks[k]) != 1:
            return None
        return self._new

    def meta(self) -> Mapping[str, Any]:
        """Delays and jitters (s) and seeds."""
        return {"delay": self._delay, "jitter": self._jitter, "seeds": self._seeds}


def sensing_stages(
    configs: TwinConfig | Sequence[TwinConfig], *, seed: int | Sequence[int] = 0
) -> list[TickStage]:
    """The sensing and command-path stages a twin configuration asks for, in tick order.

    Parameters
    ----------
    configs : TwinConfig or sequence of TwinConfig
        One configuration per twin of the plant (one alone: a plant of one twin).
    seed : int or sequence of int
        The run's seed (one per twin).

    Returns
    -------
    list of TickStage
        :class:`EncoderNoise` (if any twin has noise), :class:`DutyQuantiser` (if any twin has a
        duty step), :class:`ComputeDelay` (if any twin has a delay or jitter); empty for an ideal
        twin.
    """
    cfgs = [configs] if isinstance(configs, TwinConfig) else list(configs)
    seeds = _seeds(seed, len(cfgs))
    stages: list[TickStage] = []
    if any(c.encoder.noise_counts > 0 and c.encoder.counts_per_rev > 0 for c in cfgs):
        stages.append(
            EncoderNoise(
                [c.encoder.noise_counts for c in cfgs],
                [c.encoder.counts_per_rev for c in cfgs],
                seeds,
            )
        )
    if any(c.driver.pwm_resolution > 0 for c in cfgs):
        stages.append(DutyQuantiser([c.driver.pwm_resolution for c in cfgs]))
    if any(c.timing.delay > 0 or c.timing.jitter > 0 for c in cfgs):
        stages.append(
            ComputeDelay(
                [c.timing.delay for c in cfgs],
                [c.timing.jitter for c in cfgs],
                seeds,
            )
        )
    return stages
