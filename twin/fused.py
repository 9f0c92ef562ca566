"""The fused tick: one twin's physics, delayed latch and supervisor instants in compiled calls.

:class:`twin.loop.ClosedLoop` runs a tick's physics in segments between its marks (a latch, a
supervisor instant; :func:`twin.stages.segments`).  For one twin whose marks are only these
(the stages offering :meth:`~twin.supervisor.Supervisor.fused_instant` and
:meth:`~twin.sensing.ComputeDelay.fused_command`), a healthy drive and every twin armed,
:class:`FusedTick` runs them in two compiled calls a tick (:func:`twin.fused_kernel.run`: the
marks at ``t_k``, the supervisor's record row and the read-outs' ``mj_forward``; then the rest
with the steps between) instead of a Python call per segment and per instant: the same
operations in the same order on the same arrays, so the same bits (``tests/test_fused.py``).
The compiled calls hold the GIL for their tick (about 0.3 ms; the bindings' ``mj_step``
releases it).  Any other tick runs the Python way: a tick with a mark
of another stage (a fault's instant), a drive fault, a twin not armed (the hold, the stop:
Python's reactions), many twins (``mujoco.batch`` steps them in its threads).  A trip at a
compiled instant stops the call there; the supervisor's reaction (:meth:`~twin.supervisor.
Supervisor.react`) and the rest of the tick run the Python way.

``ClosedLoop(..., fused=False)`` (or the environment's ``REHABTWIN_FUSED=0``) turns it off:
the benchmark's and the tests' Python reference.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from twin.protocols import Plant
from twin.stages import TickStage

__all__ = ["FusedTick", "Program", "fused_enabled"]

_DTYPE = {
    "f": np.dtype(np.float64),
    "i": np.dtype(np.int64),
    "b": np.dtype(np.bool_),
    "w": np.dtype(np.int32),
}


class Program(NamedTuple):
    """One tick's marks as the kernel runs them, and what each part of the tick (the marks at
    ``t_k``: ``lo`` 0; the rest: ``lo`` 1) holds."""

    #: ``(n_marks, 4)`` int64, read only: each mark's substep and its operations in order.
    ops: NDArray[np.int64]
    #: per part (by ``lo``): its supervisor instants, whether the delayed latch is among its
    #: operations, per mark whether one latches, and whether the part steps or latches
    parts: dict[int, tuple[int, bool, list[bool], bool]]


def fused_enabled() -> bool:
    """Whether the environment allows the fused tick (``REHABTWIN_FUSED`` not ``0``)."""
    return os.environ.get("REHABTWIN_FUSED", "1") != "0"


@functools.cache
def _mujoco_functions() -> dict[str, int] | None:
    """Addresses of the C functions the kernel calls, in the ``libmujoco`` the bindings load
    (the shared library next to the package); None where it is not found (then no tick fuses)."""
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco*")))
    if not found:
        return None
    try:
        lib = ctypes.CDLL(found[0])
        names = (
            "mj_step",
            "mj_forward",
            "mj_checkPos",
            "mj_checkVel",
            "mj_checkAcc",
            "mj_Euler",
            "mj_implicit",
        )
        return {n: ctypes.cast(getattr(lib, n), ctypes.c_void_p).value or 0 for n in names}
    except (OSError, AttributeError):
        return None


def _kernel() -> Any:
    from twin import fused_kernel  # numba's import is paid where a loop fuses (cached on disk)

    return fused_kernel


class FusedTick:
    """A loop's ticks in compiled calls where they can be (module docstring).

    Built by :meth:`build` from a loop after its stages' reset (their arrays bound then).

    Parameters
    ----------
    plant : Plant
        The one twin's plant (:meth:`twin.batch.BatchedPlant.fused_stepping`).
    stepping : dict
        Its stepping arrays and addresses.
    ops : dict
        Each fusable stage (by ``id``) to its operation code.
    supervisor, delay : TickStage or None
        The supervisor stage whose instants are compiled, the delayed latch.
    instant : dict or None
        The supervisor's arrays and scalars (:meth:`twin.supervisor.Supervisor.fused_instant`).
    nstep : int
        Physics steps per tick.
    Ts : float
        Control period (s).
    """

    def __init__(
        self,
        plant: Plant,
        stepping: dict[str, Any],
        ops: dict[int, int],
        supervisor: Any,
        delay: Any,
        instant: dict[str, Any] | None,
        *,
        nstep: int,
        Ts: float,
    ) -> None:
        kn = _kernel()
        self.kn, self.plant, self.ops = kn, plant, ops
        self.supervisor, self.delay, self.Ts = supervisor, delay, Ts
        arrays = dict(stepping["arrays"])
        scalars = {
            "cur_noise_on": 0.0,
            "own": 0.0,
            "own_noise_on": 0.0,
            "own_res": 1.0,
            "disagree_max": 1.0,
            "n_persist_disagree": 1.0,
        }
        if instant is not None:
            arrays.update(instant["arrays"])
            scalars.update(instant["scalars"])
        self._keep: list[NDArray[Any]] = []  # every array the table points to
        tab = np.zeros((kn.N_SLOTS, 4), dtype=np.int64)
        for name, a in arrays.items():
            tab[kn.SLOT[name]] = self._slot(name, a)
        tab[kn.SLOT["warnings"]] = (*stepping["warnings"], 2, 1)
        self.tab = tab
        ip = np.zeros(len(kn.IP), dtype=np.int64)
        fns = _mujoco_functions()
        assert fns is not None  # build() checked
        ip[kn.IP["data"]] = stepping["data"]
        for name in ("mj_step", "mj_forward", "mj_checkPos", "mj_checkVel", "mj_checkAcc"):
            ip[kn.IP[name]] = fns[name]
        integ = stepping["integrate"]
        ip[kn.IP["integrate"]] = 0 if integ is None else fns[integ]
        ip[kn.IP["nstep"]] = nstep
        for name in ("cur_noise_on", "own", "own_noise_on", "n_persist_disagree"):
            ip[kn.IP[name]] = int(scalars[name])
        ip[kn.IP["rows"]] = int(instant is not None)
        self.ip = ip
        self._i_model, self._i_fwd = kn.IP["model"], kn.IP["forward_done"]
        self._i_k, self._i_inst = kn.IP["k"], kn.IP["instants"]
        self._run = kn.run
        self.fp = np.zeros(kn.N_FP)
        self.fp[kn.FP_DT] = float(plant.timestep)
        self.fp[kn.FP_OWN_RES] = scalars["own_res"]
        self.fp[kn.FP_DISAGREE_MAX] = scalars["disagree_max"]
        #: Ticks whose steps after the read-outs all ran compiled.
        self.compiled_ticks = 0
        self._model: Any = None
        models = getattr(plant, "models", None)
        self._models = models if isinstance(models, list) else None
        self._shape = np.shape(arrays["pwm_in"])

    def _slot(self, name: str, a: Any) -> tuple[int, int, int, int]:
        """The table's row of one array: its address and shape (a copy in the kernel's layout
        for a constant of the run; the owner's own array for one updated in place)."""
        kind, ndim = self.kn.SLOT_KIND[name]
        arr = np.asarray(a)
        if arr.ndim != ndim:
            raise ValueError(f"fused tick: {name} has {arr.ndim} dimensions, not {ndim}")
        if arr.dtype != _DTYPE[kind] or not arr.flags.c_contiguous:
            if name in self.kn.SLOT_IN_PLACE:
                raise ValueError(f"fused tick: {name} is not a C-contiguous {_DTYPE[kind]} array")
            arr = np.ascontiguousarray(arr, dtype=_DTYPE[kind])
        self._keep.append(arr)  # alive while the table holds its address
        shape = (*arr.shape, 1, 1, 1)[:3]
        return int(arr.ctypes.data), int(shape[0]), int(shape[1]), int(shape[2])

    # ------------------------------------------------------------------ building
    @classmethod
    def build(cls, loop: Any) -> FusedTick | None:
        """The fused tick of ``loop`` (a :class:`twin.loop.ClosedLoop` just reset), or None
        where none of its ticks can be fused (many twins, a drive fault, a supervisor whose
        instant reads what the compiled one does not, two supervisors)."""
        plant = loop.plant
        fn = getattr(plant, "fused_stepping", None)
        stepping = fn() if fn is not None else None
        if stepping is None or _mujoco_functions() is None:
            return None
        ops: dict[int, int] = {}
        sup = delay = instant = None
        kn = _kernel()
        for st in loop.stages:
            if callable(getattr(st, "fused_instant", None)):
                inst = st.fused_instant()
                if inst is None or sup is not None:
                    continue  # its instants stay Python's (the ticks with them)
                sup, instant = st, inst
                ops[id(st)] = kn.OP_INSTANT
            elif callable(getattr(st, "fused_command", None)) and delay is None:
                delay = st
                ops[id(st)] = kn.OP_DELAY_LATCH
        return cls(plant, stepping, ops, sup, delay, instant, nstep=loop.nstep, Ts=loop.Ts)

    def program(
        self, marks: Sequence[tuple[int, Sequence[TickStage]]], latch: int, loop_latches: bool
    ) -> Program | None:
        """The tick's marks as the kernel's operations, or None where a mark has a stage it
        does not compile (the loop caches it per distinct tick, :meth:`ClosedLoop._segments`)."""
        rows = []
        for j, due in marks:
            ops = [self.kn.OP_LOOP_LATCH] if (loop_latches and j == latch) else []
            for st in due:
                op = self.ops.get(id(st))
                if op is None:
                    return None
                ops.append(op)
            if len(ops) > 3:
                return None
            rows.append([j, *ops, *[0] * (3 - len(ops))])
        out = np.array(rows, dtype=np.int64)
        out.setflags(write=False)
        parts = {}
        for lo, hi in ((0, 1), (1, len(rows))):
            part = out[lo:hi, 1:]
            latches = (part == self.kn.OP_LOOP_LATCH) | (part == self.kn.OP_DELAY_LATCH)
            per_mark = latches.any(axis=1).tolist()
            parts[lo] = (
                int((part == self.kn.OP_INSTANT).sum()),
                bool((part == self.kn.OP_DELAY_LATCH).any()),
                per_mark,
                lo > 0 or any(per_mark),
            )
        return Program(out, parts)

    # ------------------------------------------------------------------ running
    def run(
        self,
        k: int,
        prog: Program,
        marks: Sequence[tuple[int, Sequence[TickStage]]],
        lo: int,
        hi: int,
        final: bool,
        u: Any,
    ) -> int:
        """Marks ``lo`` .. ``hi - 1`` of tick ``k`` (and the steps to its end if ``final``;
        else ``mj_forward`` after them, the read-outs' forward pass) compiled where it can;
        returns the first mark left to the Python way (``lo``: none done; ``hi``: all marks;
        ``hi + 1``: all, with the final steps)."""
        kn, plant, ip = self.kn, self.plant, self.ip
        if not plant.healthy:  # type: ignore[attr-defined]
            return lo
        n_inst, has_delay, latches, touched_all = prog.parts[lo]
        sup = self.supervisor
        u_delay = u_loop = u if self._fits(u) else self._rows(u)
        if has_delay:
            held = self.delay.fused_command(k)
            if held is None:
                return lo
            u_delay = held if self._fits(held) else self._rows(held)
        if self._models is not None and self._models[0] is not self._model:
            self._model = self._models[0]
            ip[self._i_model] = self._model._address
        ip[self._i_fwd] = plant.forward_done  # type: ignore[attr-defined]
        ip[self._i_k] = k
        ip[self._i_inst] = 0
        self.fp[0] = k * self.Ts  # FP_T0
        code = self._run(self.tab, self.fp, ip, prog.ops, lo, hi, final, u_loop, u_delay)
        m, status = divmod(int(code), 8)
        if status == kn.NOT_READY:  # a twin not armed, or the noise to draw: Python's to say
            if not sup.fused_ready(n_inst):
                return lo
            code = self._run(self.tab, self.fp, ip, prog.ops, lo, hi, final, u_loop, u_delay)
            m, status = divmod(int(code), 8)
        if status == kn.DONE:  # stepped or latched; without the final steps mj_forward ran last
            plant.fused_stepped(not touched_all, not final)  # type: ignore[attr-defined]
            if n_inst:
                sup.fused_done(n_inst)
            if final:
                self.compiled_ticks += 1
                return hi + 1
            return hi
        touched = lo > 0 or any(latches[: m - lo + 1])
        plant.fused_stepped(not touched, False)  # type: ignore[attr-defined]
        if n_inst:
            sup.fused_done(int(ip[self._i_inst]))
        if status == kn.BAD_STATE:
            plant.check_state()  # type: ignore[attr-defined]
            raise RuntimeError("fused tick: a bad state the plant's check does not see")
        if status == kn.BAD_COMMAND:
            raise ValueError(f"PWM command must be finite, got {u_loop}, {u_delay}")
        # a trip at mark m's instant: its reaction, then the stages after it at that mark
        j, due = marks[m]
        t = k * self.Ts + j * plant.timestep
        sup.react(t, sup.tripping_now(), plant)
        after = list(due)
        for st in after[after.index(sup) + 1 :]:
            st.on_interrupt(k, j, plant)
        return m + 1

    def _fits(self, u: Any) -> bool:
        """Whether ``u`` is already the kernel's ``(nsim, n_joints)`` float64 C array."""
        return (
            type(u) is np.ndarray
            and u.shape == self._shape
            and u.dtype == np.float64
            and u.flags.c_contiguous
        )

    def _rows(self, u: Any) -> NDArray[np.float64]:
        a = np.asarray(u, dtype=np.float64)
        if a.shape != self._shape or not a.flags.c_contiguous:
            a = np.ascontiguousarray(np.broadcast_to(a, self._shape))
        return a
