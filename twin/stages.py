"""Layers of the control tick between the plant and the controller.

A :class:`TickStage` is one layer of the tick that :class:`twin.loop.ClosedLoop` runs: sensing
(encoder noise, direction), the command path (integer PWM, computation delay and jitter), a
safety supervisor, a fault injector, a patient's muscles.  Each layer is one object with no-op
defaults; it overrides only what it does.  The loop calls, per tick ``k`` at ``t_k = k Ts``:

1. ``y = plant.measure()``; then ``y = stage.measure(k, t_k, y)`` for every stage, in order
   (what the controller sees, recorded as ``q_meas``);
2. ``u = controller.compute(t_k, y, r_k)`` (recorded as ``u_ctrl``); then
   ``u = stage.command(k, t_k, y, u)`` for every stage, in order;
3. the physics of the tick runs in segments: the command latches at substep
   ``j_latch = max(stage.latch_step(k, nstep))`` (0: at ``t_k``), unless a stage latches the
   commands itself (:attr:`TickStage.latches`: a computation delay, each twin's at its own
   substep, the previous command held until then), and at every substep ``j`` some stage lists in
   ``stage.interrupts(k, nstep)`` the loop calls ``stage.on_interrupt(k, j, plant)`` (after the
   latch at the same ``j``), so a layer may act mid-tick (a faster supervisor, a timed fault);
4. at ``j = 0``, after the latch (if ``j_latch == 0``) and the ``j = 0`` interrupts, the plant's
   read-outs and every stage's :meth:`TickStage.readouts` are recorded and the loop-closure gap
   checked; then the physics advances segment by segment to ``t_{k+1}``.

Arrays are rows of twins, ``(nsim, n_joints)``: every MuJoCo plant is a batch (a single run a
batch of one, :class:`twin.batch.BatchedPlant`).  A stage is written once, over those rows: it
reads an array as rows with :func:`rows` (an ``(n,)`` array of a test's stand-in is one row) and
gives its results back as rows, the twin axis :func:`twin_axes` names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.protocols import Plant

__all__ = ["LoopView", "TickStage", "overrides", "rows", "segments", "twin_axes"]


class LoopView(Protocol):
    """What a stage reads of the loop that runs it, at :meth:`TickStage.reset`
    (:class:`twin.loop.ClosedLoop` is one; a protocol, so that this module, which the loop
    imports, does not import the loop)."""

    @property
    def plant(self) -> Plant:
        """The plant the loop drives."""
        ...

    @property
    def Ts(self) -> float:
        """Control period (s)."""
        ...

    @property
    def n(self) -> int:
        """Ticks of the run."""
        ...

    @property
    def nstep(self) -> int:
        """Physics steps per tick."""
        ...

    @property
    def q_ref(self) -> NDArray[np.float64]:
        """Reference joint angles at the ticks (rad), shape (n, n_joints)."""
        ...

    @property
    def handle_ref(self) -> NDArray[np.float64] | None:
        """Reference handle path at the ticks (m), shape (n, 2); None without one."""
        ...

    @property
    def stages(self) -> tuple[TickStage, ...]:
        """Every stage of the loop, in order."""
        ...


class TickStage:
    """One layer of the control tick (every method a no-op by default).

    Subclasses override what their layer does; see the module docstring for the order in which
    :class:`twin.loop.ClosedLoop` calls them.  A stage is stateful and belongs to one loop.
    """

    #: Short name (record metadata, error messages).
    name: str = "stage"
    #: True for a stage that latches the commands itself, in :meth:`on_interrupt` (each twin's
    #: at its own substep: the computation delay); the loop then latches none.
    latches: bool = False

    def reset(self, loop: LoopView) -> None:
        """Start of a run: called by :meth:`ClosedLoop.reset` after the plant and controller."""

    def measure(self, k: int, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """What the controller sees, from the measurement so far (rad)."""
        return y

    def command(
        self, k: int, t: float, y: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """What the driver gets, from the command so far (PWM counts)."""
        return u

    def latch_step(self, k: int, nstep: int) -> int:
        """Physics substep (``0 <= j < nstep``) at which tick ``k``'s command latches."""
        return 0

    def interrupts(self, k: int, nstep: int) -> Sequence[int]:
        """Substeps ``j`` (``0 <= j < nstep``) of tick ``k`` at which :meth:`on_interrupt` runs."""
        return ()

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """Act on the plant at substep ``j`` of tick ``k`` (may call ``plant.apply``)."""

    def readouts(self, k: int) -> Mapping[str, ArrayLike]:
        """Extra record channels at tick ``k`` (the same names and shapes every tick)."""
        return {}

    def recorded(self, n: int) -> Mapping[str, NDArray[Any]]:
        """Record channels the layer keeps itself, ``(n, ...)`` arrays for a run of ``n``
        ticks, row ``k`` written during tick ``k`` (by its :meth:`readouts`, which then gives
        the loop nothing for them); asked once, after :meth:`reset`.  Default none."""
        return {}

    def meta(self) -> Mapping[str, Any]:
        """What the record's metadata says of this layer (its configuration)."""
        return {}


def twin_axes(plant: Any) -> tuple[int]:
    """The leading twin axis of a plant's per-twin arrays, ``(nsim,)``: every plant a stage
    runs on is a batch (:class:`twin.batch.BatchedPlant`; a single run a batch of one)."""
    return (int(plant.nsim),)


def rows(a: ArrayLike, nsim: int) -> NDArray[Any]:
    """``a`` (a plant's ``(n,)`` or ``(nsim, n)`` array) as rows of twins, ``(nsim, n)``: a view
    where the array allows it."""
    return np.reshape(np.asarray(a), (nsim, -1))


def overrides(stage: TickStage, method: str) -> bool:
    """Whether ``stage`` does something in ``method`` (its class overrides the no-op default)."""
    return getattr(type(stage), method) is not getattr(TickStage, method)


def segments(
    stages: Sequence[TickStage], k: int, nstep: int
) -> tuple[int, list[tuple[int, list[TickStage]]]]:
    """The latch substep and the boundaries of tick ``k``'s physics.

    Returns
    -------
    latch : int
        Substep at which the command latches (the largest of the stages' ``latch_step``).
    boundaries : list of (int, list of TickStage)
        Sorted substeps ``j`` (``0`` always first, the latch included) with the stages to
        interrupt there (in stage order).

    Raises
    ------
    ValueError
        If a stage names a substep outside ``[0, nstep)``.
    """
    latch = 0
    marks: dict[int, list[TickStage]] = {0: []}
    for st in stages:
        j = int(st.latch_step(k, nstep))
        if not 0 <= j < nstep:
            raise ValueError(f"stage {st.name!r}: latch substep {j} outside [0, {nstep})")
        latch = max(latch, j)
    marks.setdefault(latch, [])
    for st in stages:
        for j in st.interrupts(k, nstep):
            j = int(j)
            if not 0 <= j < nstep:
                raise ValueError(f"stage {st.name!r}: interrupt substep {j} outside [0, {nstep})")
            marks.setdefault(j, []).append(st)
    return latch, sorted(marks.items())
