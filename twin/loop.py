"""The one simulation loop: physics at its step, controller every Ts, zero-order hold.

Per tick ``k`` (``t_k = k Ts``): measure, compute the command from the reference, latch it, read
the plant's channels, check the physics validity (loop-closure gap), then advance the physics by
``Ts / timestep`` steps with the command held.  Layers between plant and controller (sensing,
computation delay, supervisor, faults, patient) are :class:`twin.stages.TickStage` objects the
loop calls in a fixed order (see :mod:`twin.stages`).

:class:`ClosedLoop` is the stepper (dm_control's Environment shape: ``reset()`` / ``step()`` one
tick, ``done``, ``record()``); :func:`run_closed_loop` drives it to the end, and so does every
other caller (the live viewer steps it in real time).  There is no other tick loop.
"""

from __future__ import annotations

import math
import platform
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import PhysicsInvalidError, SimulationError, TimingError
from twin.fused import FusedTick, fused_enabled
from twin.protocols import Controller, Plant
from twin.record import RunRecord, split_record
from twin.safety import SafetyLimits
from twin.stages import TickStage, overrides, segments

__all__ = ["ClosedLoop", "Reference", "TimingError", "run_closed_loop", "steps_per_tick"]


class Reference(Protocol):
    """What the loop needs of a reference (see :mod:`twin.references`)."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the joints it drives, in column order."""
        ...

    def joint(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint angles (rad), shape (n, n_joints)."""
        ...


def steps_per_tick(Ts: float, timestep: float) -> int:
    """Number of physics steps per control period.

    Raises
    ------
    TimingError
        If ``Ts`` is not positive or not a whole multiple of ``timestep``.
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise TimingError(f"control period Ts must be a positive number of seconds, got {Ts!r}")
    ratio = Ts / timestep
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise TimingError(
            f"control period Ts = {Ts!r} s is not a whole multiple of the physics timestep "
            f"{timestep!r} s (ratio {ratio:.6g}); valid periods are k * {timestep!r} s, "
            "k = 1, 2, ..."
        )
    return int(n)


class ClosedLoop:
    """A closed-loop run, one control tick per :meth:`step`.

    Parameters
    ----------
    plant : Plant
        Any plant (TS model, bench twin, coupled twin, batched twins).
    controller : Controller
        Called once per tick with the measured and reference joint angles (rad).
    reference : Reference
        Sampled at ``t_k = k Ts``, ``k = 0 .. round(duration / Ts) - 1``.
    Ts : float
        Control period (s), a whole multiple of ``plant.timestep``.
    duration : float
        Run length (s), at least one period.
    q0 : array_like, optional
        Initial joint angles (rad); default the reference at ``t = 0``.
    meta : dict, optional
        Extra metadata merged into the record's (config, seed, ...).
    limits : SafetyLimits, optional
        Only the validity bound is enforced while stepping: a loop-closure gap above
        ``limits.loop_gap_max`` raises :class:`~twin.errors.PhysicsInvalidError`.  Default
        :class:`SafetyLimits()`.
    stages : sequence of TickStage, optional
        Layers of the tick between plant and controller (sensing, command path, supervisor,
        faults, patient), called in order as :mod:`twin.stages` describes.  With stages the
        record also holds ``u_ctrl``, the controller's own output.
    single : bool
        The run of ONE twin on a plant of one (a batch of one,
        :class:`twin.batch.BatchedPlant` with ``nsim == 1``): :meth:`record` and :meth:`step`
        give that twin's values without the twin axis, as :meth:`records` ``[0]``.  Default
        False: the record as the plant gives it (a batch's twin axis at 1).
    fused : bool
        Run the ticks that can be in compiled calls (:mod:`twin.fused`: one twin's physics,
        delayed latch and supervisor instants; the same bits).  Default True; False (or the
        environment's ``REHABTWIN_FUSED=0``): every tick the Python way.

    Raises
    ------
    TimingError
        On a bad ``Ts`` or ``duration``.
    ValueError
        If the reference's joints or shape do not match the plant's.

    Examples
    --------
    >>> loop = ClosedLoop(plant, controller, reference, Ts=0.05, duration=2.0)  # doctest: +SKIP
    >>> loop.reset()
    >>> while not loop.done:
    ...     values = loop.step()
    >>> record = loop.record()
    """

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        reference: Reference,
        *,
        Ts: float,
        duration: float,
        q0: ArrayLike | None = None,
        meta: dict[str, Any] | None = None,
        limits: SafetyLimits | None = None,
        stages: tuple[TickStage, ...] | list[TickStage] = (),
        single: bool = False,
        fused: bool = True,
    ) -> None:
        self._fuse = fused
        self._fused: FusedTick | None = None
        if single and getattr(plant, "nsim", None) != 1:
            raise ValueError(
                f"single=True needs a plant of one twin (nsim 1), got nsim "
                f"{getattr(plant, 'nsim', None)}"
            )
        self.single = single
        check = getattr(plant, "check_control_period", None)  # e.g. a TS model's own period
        if check is not None:
            check(Ts)
        self.nstep = steps_per_tick(Ts, plant.timestep)
        if not (math.isfinite(duration) and duration >= Ts):
            raise TimingError(
                f"duration must be at least one control period ({Ts} s), got {duration!r}"
            )
        if tuple(reference.joint_names) != tuple(plant.joint_names):
            raise ValueError(
                f"reference joints {tuple(reference.joint_names)} do not match the plant's "
                f"{tuple(plant.joint_names)}"
            )
        self.plant, self.controller, self.reference = plant, controller, reference
        self.Ts = Ts
        self.limits = limits if limits is not None else SafetyLimits()
        self.limits.validate()
        n = self.n = round(duration / Ts)
        self.times: NDArray[np.float64] = np.arange(n, dtype=np.float64) * Ts
        q_ref = np.asarray(reference.joint(self.times), dtype=float)
        nj = len(plant.joint_names)
        if q_ref.shape != (n, nj):
            raise ValueError(f"reference returned shape {q_ref.shape}, expected {(n, nj)}")
        self.q_ref = q_ref
        handle_fn = getattr(reference, "handle", None)
        self.handle_ref = (
            np.asarray(handle_fn(self.times), dtype=float) if callable(handle_fn) else None
        )
        self.q0 = q0
        self.stages: tuple[TickStage, ...] = tuple(stages)
        # per tick only the stages that override a layer are called (the rest are no-ops)
        mine = {
            name: tuple(st for st in self.stages if overrides(st, name))
            for name in ("measure", "command", "readouts")
        }
        self._measuring, self._commanding, self._reading = (
            mine["measure"],
            mine["command"],
            mine["readouts"],
        )
        self._timed = tuple(
            st for st in self.stages if overrides(st, "latch_step") or overrides(st, "interrupts")
        )
        #: False when a stage latches the commands itself (TickStage.latches)
        self._loop_latches = not any(getattr(st, "latches", False) for st in self.stages)
        record_meta: dict[str, Any] = {
            "Ts": Ts,
            "timestep": plant.timestep,
            "steps_per_tick": self.nstep,
            "duration": n * Ts,
            "joint_names": list(plant.joint_names),
            "plant": type(plant).__name__,
            "controller": type(controller).__name__,
            "reference": type(reference).__name__,
            "scene": getattr(plant, "scene", None),
            "model_hash": getattr(plant, "model_hash", None),
            "versions": {
                "mujoco": mujoco.__version__,
                "numpy": np.__version__,
                "python": platform.python_version(),
            },
        }
        if self.stages:
            record_meta["stages"] = {st.name: dict(st.meta()) for st in self.stages}
        dicts = getattr(plant, "config_dicts", None)  # a twin plant: one config per twin, as
        if dicts is not None:  # dicts; sections of scalars: a copy of each is a deep copy
            record_meta["plant_configs"] = [{k: dict(v) for k, v in d.items()} for d in dicts]
        record_meta.update(meta or {})
        self.meta = record_meta
        self._k = 0
        self._started = False
        self._failed: str | None = None
        self._buffers: dict[str, NDArray[Any]] = {}
        self._q_meas: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------ state
    @property
    def k(self) -> int:
        """Number of ticks done (the index of the next tick)."""
        return self._k

    @property
    def t(self) -> float:
        """Time of the next tick (s): ``k * Ts``; the plant's time after the last step."""
        return self._k * self.Ts

    @property
    def done(self) -> bool:
        """True when every tick of the duration has run (or the run failed)."""
        return self._k >= self.n or self._failed is not None

    # ------------------------------------------------------------------ stepping
    def reset(self) -> None:
        """Put plant and controller in their initial state and clear the record."""
        self.plant.reset(self.q_ref[0] if self.q0 is None else np.asarray(self.q0, dtype=float))
        self.controller.reset()
        for st in self.stages:
            st.reset(self)
        # the channels the stages record themselves (row k written during tick k)
        self._own_rows: dict[str, NDArray[Any]] = {}
        for st in self.stages:
            if overrides(st, "recorded"):
                self._own_rows.update(st.recorded(self.n))
        # the ticks that can run compiled (twin.fused): built on the stages' fresh arrays
        self._fused = FusedTick.build(self) if self._fuse and fused_enabled() else None
        # the tick's marks and fused programs, cached on what the timed stages say of a tick
        self._latching = tuple(st for st in self._timed if overrides(st, "latch_step"))
        self._interrupting = tuple(st for st in self._timed if overrides(st, "interrupts"))
        self._segment_cache: dict[Any, tuple[int, Any, Any]] = {}
        self._k = 0
        self._buffers = {}
        self._q_meas = None
        self._failed = None
        self._started = True

    def _tick(self) -> int:
        """One control tick (see :meth:`step`); returns its index."""
        if not self._started:
            self.reset()
        if self.done:
            raise RuntimeError(
                "the run is over (done); call reset() to start again"
                + (f" (it failed: {self._failed})" if self._failed else "")
            )
        k, plant = self._k, self.plant
        tk = float(self.times[k])
        stored = k  # ticks whose values are stored
        try:
            y = plant.measure()
            stages = self.stages
            for st in self._measuring:
                y = st.measure(k, tk, y)
            if self._q_meas is None:  # (n, n_joints), or (n, nsim, n_joints) for a batched plant
                self._q_meas = np.empty((self.n, *np.shape(y)))
            self._q_meas[k] = y
            u = self.controller.compute(tk, y, self.q_ref[k])
            plain = type(u) is np.ndarray and u.dtype == np.float64  # the usual: no conversion
            total = u.sum() if plain else np.sum(u)
            if not math.isfinite(total) and not np.all(np.isfinite(u)):  # one sum first
                raise SimulationError(f"controller returned a non-finite command {u} at t = {tk} s")
            if not stages:
                plant.apply(u)
                values: Mapping[str, ArrayLike] = plant.readouts()
            else:
                u_ctrl = u.copy() if plain else np.array(u, dtype=float)
                for st in self._commanding:
                    u = st.command(k, tk, y, u)
                latch, marks, prog = self._segments(k)
                fused = self._fused
                lo = 0 if prog is None else fused.run(k, prog, marks, 0, 1, False, u)  # type: ignore[union-attr]
                self._python_marks(k, marks, lo, 1, u, latch, final=False)
                staged: dict[str, ArrayLike] = dict(plant.readouts())
                staged["u_ctrl"] = u_ctrl
                for st in self._reading:
                    staged.update(st.readouts(k))
                values = staged
            if k == 0:
                for name, v in values.items():
                    v = np.asarray(v)
                    self._buffers[name] = np.empty((self.n, *v.shape), dtype=v.dtype)
            for name, v in values.items():
                self._buffers[name][k] = v
            stored = k + 1
            gap = values.get("loop_gap")
            if gap is not None:
                self._check_gap(tk, gap)
            if not stages:
                plant.advance(self.nstep)
            else:
                hi = len(marks)
                lo = 1 if prog is None else fused.run(k, prog, marks, 1, hi, True, u)  # type: ignore[union-attr]
                if lo <= hi:  # not all done compiled (hi + 1: the steps to the end too)
                    self._python_marks(k, marks, lo, hi, u, latch, final=True)
        except SimulationError as exc:
            self._failed = str(exc)
            self._k = stored
            record = self.record()
            record.meta["failed"] = str(exc)
            if isinstance(exc, PhysicsInvalidError):
                record.meta["invalid"] = True  # twin.safety.assess reports it as not valid
            exc.record = record
            raise
        self._k = k + 1
        return k

    def _segments(self, k: int) -> tuple[int, Any, Any]:
        """Tick ``k``'s latch substep and marks (:func:`twin.stages.segments`) and their fused
        program (None: the Python way), cached on what the stages say of the tick (their
        latch substeps and interrupts: a run's ticks have few distinct ones)."""
        nstep = self.nstep
        key = (
            tuple([st.latch_step(k, nstep) for st in self._latching]),
            tuple([tuple(st.interrupts(k, nstep)) for st in self._interrupting]),
        )
        hit = self._segment_cache.get(key)
        if hit is None:
            latch, marks = segments(self._timed, k, nstep)
            fused = self._fused
            prog = None if fused is None else fused.program(marks, latch, self._loop_latches)
            if len(self._segment_cache) >= 256:  # many distinct ticks (a timed fault's): bound it
                self._segment_cache.clear()
            hit = self._segment_cache[key] = (latch, marks, prog)
        return hit

    def _python_marks(
        self,
        k: int,
        marks: list[tuple[int, list[TickStage]]],
        lo: int,
        hi: int,
        u: Any,
        latch: int,
        *,
        final: bool,
    ) -> None:
        """Marks ``lo`` .. ``hi - 1`` of tick ``k`` the Python way, each after the physics up to
        it (none before mark 0): the loop's latch there, then the stages' interrupts, in stage
        order; then the physics to the tick's end if ``final``."""
        plant = self.plant
        for m in range(lo, hi):
            j, due = marks[m]
            if m > 0:
                plant.advance(j - marks[m - 1][0])
            if j == latch and self._loop_latches:
                plant.apply(u)
            for st in due:
                st.on_interrupt(k, j, plant)
        if final:
            plant.advance(self.nstep - marks[-1][0])

    def step(self) -> dict[str, NDArray[Any]]:
        """Run one control tick and return its recorded values (channel -> value at ``t_k``).

        Raises
        ------
        SimulationError
            On a MuJoCo warning, a non-finite state or a non-finite controller command;
            ``exc.record`` holds the ticks recorded so far.
        PhysicsInvalidError
            If the loop-closure gap exceeds ``limits.loop_gap_max``; ``exc.record`` holds the
            ticks so far, the offending one included.
        RuntimeError
            If the run is over (call :meth:`reset` to run again).
        """
        k = self._tick()
        out = {name: buf[k] for name, buf in self._buffers.items()}
        out.update({name: rows[k] for name, rows in self._own_rows.items()})
        if self._q_meas is not None:  # recorded at every tick from the first on
            out["q_meas"] = self._q_meas[k]
        if self.single:
            return {name: v[0] for name, v in out.items()}
        return out

    def _check_gap(self, tk: float, gap: Any) -> None:
        """Raise :class:`PhysicsInvalidError` if any loop gap exceeds the bound (NaN included)."""
        bound = self.limits.loop_gap_max
        if isinstance(gap, float):  # a number (np.float64 is a float)
            if gap <= bound:
                return
        elif getattr(gap, "size", 0) == 1 and gap.item() <= bound:  # a batch of one: no ufunc
            return
        g = np.asarray(gap)
        if not np.all(g <= bound):
            worst = float(np.nanmax(g)) if np.any(np.isfinite(g)) else float("nan")
            where = f" in twins {np.flatnonzero(~(g <= bound)).tolist()}" if g.ndim else ""
            raise PhysicsInvalidError(
                f"loop-closure gap {worst:.3g} m exceeds the validity bound {bound:.3g} m at "
                f"t = {tk:.6g} s{where}: the closed chain has opened and the run is invalid "
                "(a smaller physics.timestep or a lighter load keeps it closed)"
            )

    def run(self, on_tick: Callable[[int], None] | None = None) -> RunRecord:
        """Reset and run every tick: the record (what :func:`run_closed_loop` returns).

        Parameters
        ----------
        on_tick : callable, optional
            Called after every tick with the number of ticks done (1 .. :attr:`n`): a
            progress report (it must not touch the loop).

        Raises
        ------
        SimulationError, PhysicsInvalidError
            As :meth:`step`; ``exc.record`` holds the ticks recorded so far.
        """
        self.reset()
        if on_tick is None:
            for _ in range(self.n):
                self._tick()
        else:
            for _ in range(self.n):
                on_tick(self._tick() + 1)
        return self.record()

    # ------------------------------------------------------------------ results
    def record(self) -> RunRecord:
        """The :class:`RunRecord` of the ticks run so far (copies; the full run once done): the
        one twin's of a :attr:`single` run, else as the plant gives it (see :meth:`records`)."""
        if self.single:
            return self.records()[0]
        return self._record()

    def records(self) -> list[RunRecord]:
        """One :class:`RunRecord` per twin of the ticks run so far (:func:`split_record`; one
        record of a plant without twins)."""
        nsim = getattr(self.plant, "nsim", None)
        record = self._record()
        if nsim is None:
            return [record]
        out = split_record(record, int(nsim))
        if self.single:
            for r in out:
                del r.meta["batch_index"], r.meta["batch_size"]
        return out

    def _record(self) -> RunRecord:
        channels: dict[str, NDArray[Any]] = {"q_ref": self.q_ref}
        if self.handle_ref is not None:
            channels["handle_ref_xy"] = self.handle_ref
        if self._q_meas is not None and self._buffers:
            channels["q_meas"] = self._q_meas
            channels.update(self._buffers)
            channels.update(self._own_rows)
        n = self._k
        return RunRecord(
            t=self.times[:n].copy(),
            channels={c: v[:n].copy() for c, v in channels.items()},
            meta=dict(self.meta),
        )


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    *,
    duration: float,
    Ts: float,
    q0: ArrayLike | None = None,
    meta: dict[str, Any] | None = None,
    limits: SafetyLimits | None = None,
    stages: tuple[TickStage, ...] | list[TickStage] = (),
    single: bool = False,
) -> RunRecord:
    """Run ``controller`` on ``plant`` along ``reference`` and return the record.

    Drives a :class:`ClosedLoop` from :meth:`~ClosedLoop.reset` to :attr:`~ClosedLoop.done`.

    Parameters
    ----------
    plant : Plant
        Any plant (TS model, bench twin, coupled twin).
    controller : Controller
        Called once per tick with the measured and reference joint angles (rad).
    reference : Reference
        Sampled at ``t_k = k Ts``, ``k = 0 .. round(duration / Ts) - 1``.
    duration : float
        Run length (s).
    Ts : float
        Control period (s), a whole multiple of ``plant.timestep``.
    q0 : array_like, optional
        Initial joint angles (rad); default the reference at ``t = 0``.
    meta : dict, optional
        Extra metadata merged into the record's (config, seed, ...).
    limits : SafetyLimits, optional
        Validity bound enforced while running (the loop-closure gap); default
        :class:`SafetyLimits()`.
    stages : sequence of TickStage, optional
        Layers of the tick (:mod:`twin.stages`).
    single : bool
        The run of the one twin of a plant of one: its record without the twin axis
        (:class:`ClosedLoop`).

    Returns
    -------
    RunRecord

    Raises
    ------
    TimingError
        On a bad ``Ts`` or ``duration``.
    SimulationError
        On a MuJoCo warning, a non-finite state or a non-finite controller command;
        ``exc.record`` holds the ticks recorded so far.
    PhysicsInvalidError
        When the loop-closure gap exceeds its bound (``exc.record`` as above).
    """
    loop = ClosedLoop(
        plant,
        controller,
        reference,
        Ts=Ts,
        duration=duration,
        q0=q0,
        meta=meta,
        limits=limits,
        stages=stages,
        single=single,
    )
    return loop.run()
