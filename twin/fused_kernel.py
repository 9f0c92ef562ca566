"""One twin's tick in one compiled call: the physics steps, the latches and the supervisor's
instants between them (:func:`run`), for :class:`twin.fused.FusedTick`.

The loop (:class:`twin.loop.ClosedLoop`) steps a tick in segments: ``mj_step`` up to the next
mark, the stages due there (a delayed latch, a supervisor instant), the next segment.  Called from
Python, each segment and each instant costs a dispatch (2-14 us), more than the supervisor's
arithmetic: :func:`run` does the same sequence in compiled code, calling MuJoCo's C functions
(``mj_step``, and ``mj_checkPos`` / ``mj_checkVel`` / ``mj_checkAcc`` and the integrator for a
first step whose forward pass the read-outs already ran, as
:meth:`twin.batch.BatchedPlant.advance` does) by their addresses in ``libmujoco``, the
functions the Python bindings call, on the same ``mjModel`` and ``mjData``.  The latches are
:func:`twin.step_kernel.latch`, the supervisor's readings the formulas of
:meth:`twin.supervisor.Supervisor.on_interrupt` (the plant's encoder count, its current
sensing's offset and noise, the bus, its own encoder) in the same order of operations and its
checks :func:`twin.supervisor_kernel.instant` and :func:`~twin.supervisor_kernel.disagreement`:
the same bits (``tests/test_fused.py`` compares whole runs).  A trip stops the call right after
the instant's checks: the reaction (Python) follows, and the tick goes on the Python way.

The arrays are passed as one table of addresses and shapes (:data:`N_SLOTS` rows ``(address,
d0, d1, d2)``): a numba call of 40 arrays costs about 4 us to unbox, of two 0.5 us.  The owners
(plant, supervisor, sensing) keep the arrays alive and never re-bind them while a
:class:`twin.fused.FusedTick` holds their addresses.
"""

from __future__ import annotations

import math
from typing import Any

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from twin.step_kernel import latch, state_check
from twin.supervisor_kernel import N_CHECKS, disagreement, instant

__all__ = [
    "IP",
    "N_SLOTS",
    "OP_DELAY_LATCH",
    "OP_INSTANT",
    "OP_LOOP_LATCH",
    "SLOT",
    "SLOT_IN_PLACE",
    "SLOT_KIND",
    "run",
]

# The table's rows: name, element type (f float64, i int64, b bool, w int32), rank, and "w"
# where the kernel writes it or its owner updates it after the table is made (then the owner's
# own array, never a copy; the others are constants of the run and may be copied to the layout).
_LAYOUT = """
# the plant: state views, the encoder, the driver law, the warning counters
qpos f 2 w
qvel f 2 w
act f 2 w
ctrl f 2 w
pwm_in f 2 w
pwm f 2 w
warnings w 2 w   # mjData.warning as int32 (n_warnings, 2): lastinfo, number
seen i 1 w
qadr i 1 -
enc_dir f 2 -
resolution f 1 -
actuators i 1 -
drv_dir f 2 -
supply f 2 w
nominal f 1 -
pwm_max f 1 -
deadzone f 1 -
# the supervisor: its current sensing, its checks' state, its own encoder
cur_idx i 1 -
cur_off f 2 -
cur_noise f 3 w
cur_next i 1 w
par f 1 -
ipar i 1 w
pj f 2 -
hist f 3 w
fj f 3 w
ij i 3 w
ft f 2 w
it i 2 w
worst f 2 w
flags b 2 w
state i 1 w
u_sup f 2 w
q_ref f 2 -
q_cmd f 2 w
force f 2 -
y_last f 2 w
own_off f 2 -
own_noise f 3 w
own_next i 1 w
sup_enc_dir f 1 -
disagree_n i 1 w
cur_filled i 1 w
own_filled i 1 w
scratch f 3 w   # (4, nsim, n_joints): the encoders' angles (plant, own), currents, bus
# the supervisor's record channels (Supervisor.recorded) and their sources
reason i 1 w
trip_t f 1 w
cause i 1 w
rec_state i 2 w
rec_reason i 2 w
rec_trip_t f 2 w
rec_worst f 3 w
rec_cause i 2 w
row_k i 1 w
"""
_LAYOUT_ROWS = [r for r in (ln.split("#")[0].split() for ln in _LAYOUT.splitlines()) if r]
#: The table's rows (arrays), by name.
SLOT = {r[0]: i for i, r in enumerate(_LAYOUT_ROWS)}
#: Each slot's element type (``f`` float64, ``i`` int64, ``b`` bool, ``w`` int32) and rank.
SLOT_KIND = {r[0]: (r[1], int(r[2])) for r in _LAYOUT_ROWS}
#: The slots written in place (the owner's own arrays).
SLOT_IN_PLACE = frozenset(r[0] for r in _LAYOUT_ROWS if r[3] == "w")
N_SLOTS = len(SLOT)

#: ``ip``'s entries (int64): MuJoCo's pointers and functions, switches, settings.
IP = {
    name: i
    for i, name in enumerate(
        (
            "model",
            "data",
            "mj_step",
            "mj_checkPos",
            "mj_checkVel",
            "mj_checkAcc",
            "integrate",  # 0: none (a first step runs in full)
            "mj_forward",
            "forward_done",
            "nstep",
            "k",
            "cur_noise_on",
            "own",
            "own_noise_on",
            "n_persist_disagree",
            "instants",  # out: the supervisor instants done in this call
            "rows",  # write the supervisor's record row after the marks at t_k
        )
    )
}
N_IP = len(IP)
#: ``fp``'s entries (float64).
FP_T0, FP_DT, FP_OWN_RES, FP_DISAGREE_MAX, N_FP = range(5)

#: Operations at a mark (``marks[m, 1:]``, in order; 0 none): the loop's own latch of the
#: tick's command, a supervisor instant, a delayed latch of the held duty.
OP_LOOP_LATCH, OP_INSTANT, OP_DELAY_LATCH = 1, 2, 3
#: :func:`run`'s statuses (``code % 8``; the mark is ``code // 8``).
DONE, TRIPPED, BAD_STATE, BAD_COMMAND, NOT_READY = range(5)

# the table's slots as compile-time constants
(
    _QPOS,
    _QVEL,
    _ACT,
    _CTRL,
    _PWM_IN,
    _PWM,
    _WARN,
    _SEEN,
    _QADR,
    _ENC_DIR,
    _RES,
    _ACTS,
    _DRV_DIR,
    _SUPPLY,
    _NOMINAL,
    _PWM_MAX,
    _DEADZONE,
    _CUR_IDX,
    _CUR_OFF,
    _CUR_NOISE,
    _CUR_NEXT,
    _PAR,
    _IPAR,
    _PJ,
    _HIST,
    _FJ,
    _IJ,
    _FT,
    _IT,
    _WORST,
    _FLAGS,
    _STATE,
    _U_SUP,
    _Q_REF,
    _Q_CMD,
    _FORCE,
    _Y_LAST,
    _OWN_OFF,
    _OWN_NOISE,
    _OWN_NEXT,
    _SUP_ENC_DIR,
    _DIS_N,
    _CUR_FILLED,
    _OWN_FILLED,
    _SCRATCH,
    _REASON,
    _TRIP_T,
    _CAUSE,
    _REC_STATE,
    _REC_REASON,
    _REC_TRIP_T,
    _REC_WORST,
    _REC_CAUSE,
    _ROW_K,
) = range(54)
(
    _M,
    _D,
    _STEP,
    _CPOS,
    _CVEL,
    _CACC,
    _INTEG,
    _FORWARD,
    _FWD_DONE,
    _NSTEP,
    _K,
    _CUR_NOISE_ON,
    _OWN,
    _OWN_NOISE_ON,
    _N_PERSIST_DIS,
    _INSTANTS,
    _ROWS,
) = range(17)


def _pointer(dtype: Any) -> Any:
    """An intrinsic ``(int64 address) -> CPointer(dtype)``."""

    def typing(typingctx: Any, addr: Any) -> Any:  # pragma: no cover - compiled
        ptr = types.CPointer(dtype)
        sig = ptr(types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(ptr))

        return sig, codegen

    return intrinsic(typing)


_f64p: Any = _pointer(types.float64)
_i64p: Any = _pointer(types.int64)
_i32p: Any = _pointer(types.int32)
_boolp: Any = _pointer(types.boolean)


def _call_typing(typingctx: Any, fn: Any, m: Any, d: Any) -> Any:  # pragma: no cover - compiled
    """``fn(m, d)`` for a C function ``void fn(const mjModel*, mjData*)`` at address ``fn``."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return sig, codegen


_call: Any = intrinsic(_call_typing)


@numba.njit(cache=True, inline="always")
def _f1(tab, s):  # pragma: no cover - compiled
    return numba.carray(_f64p(tab[s, 0]), (tab[s, 1],))


@numba.njit(cache=True, inline="always")
def _f2(tab, s):  # pragma: no cover - compiled
    return numba.carray(_f64p(tab[s, 0]), (tab[s, 1], tab[s, 2]))


@numba.njit(cache=True, inline="always")
def _f3(tab, s):  # pragma: no cover - compiled
    return numba.carray(_f64p(tab[s, 0]), (tab[s, 1], tab[s, 2], tab[s, 3]))


@numba.njit(cache=True, inline="always")
def _i1(tab, s):  # pragma: no cover - compiled
    return numba.carray(_i64p(tab[s, 0]), (tab[s, 1],))


@numba.njit(cache=True, inline="always")
def _i2(tab, s):  # pragma: no cover - compiled
    return numba.carray(_i64p(tab[s, 0]), (tab[s, 1], tab[s, 2]))


@numba.njit(cache=True, inline="always")
def _i3(tab, s):  # pragma: no cover - compiled
    return numba.carray(_i64p(tab[s, 0]), (tab[s, 1], tab[s, 2], tab[s, 3]))


@numba.njit(cache=True)
def _advance(tab, ip, n, first):  # pragma: no cover - compiled
    """``n`` physics steps (the first without its forward pass when the read-outs ran it and
    ``first``); then the plant's state check (0: no new warning, a finite state)."""
    m, d = ip[_M], ip[_D]
    if first and ip[_FWD_DONE] and ip[_INTEG] != 0 and n >= 1:
        _call(ip[_CPOS], m, d)
        _call(ip[_CVEL], m, d)
        _call(ip[_CACC], m, d)
        _call(ip[_INTEG], m, d)
        n -= 1
    for _ in range(n):
        _call(ip[_STEP], m, d)
    # the plant's state check (twin.step_kernel.state_check) on mjData.warning's counters
    warn, seen = numba.carray(_i32p(tab[_WARN, 0]), (tab[_WARN, 1], 2)), _i1(tab, _SEEN)
    for i in range(seen.shape[0]):
        if warn[i, 1] != seen[i]:
            return 1
    return state_check(seen[:0], seen[:0], _f2(tab, _QPOS), _f2(tab, _QVEL))


@numba.njit(cache=True)
def _latch(tab, u):  # pragma: no cover - compiled
    """The healthy driver's latch of ``u`` (counts, (nsim, n_joints)); False if not finite."""
    return latch(
        u,
        _f2(tab, _PWM_IN),
        _f2(tab, _PWM),
        _f2(tab, _CTRL),
        _i1(tab, _ACTS),
        _f2(tab, _DRV_DIR),
        _f1(tab, _NOMINAL),
        _f1(tab, _PWM_MAX),
        _f1(tab, _DEADZONE),
    )


@numba.njit(cache=True)
def _instant(tab, fp, ip, t):  # pragma: no cover - compiled
    """One supervisor instant at ``t`` (s): its readings (the formulas of
    ``Supervisor.on_interrupt``, in their order) and its checks; the twins tripping now."""
    qpos, qadr = _f2(tab, _QPOS), _i1(tab, _QADR)
    scratch = _f3(tab, _SCRATCH)
    y, cur, bus = scratch[0], scratch[1], scratch[2]  # scratch[3]: its own encoder's
    nsim, nj = y.shape
    enc_p, res_p = _f2(tab, _ENC_DIR), _f1(tab, _RES)
    act, cidx, coff = _f2(tab, _ACT), _i1(tab, _CUR_IDX), _f2(tab, _CUR_OFF)
    supply, nominal = _f2(tab, _SUPPLY), _f1(tab, _NOMINAL)
    cnext = _i1(tab, _CUR_NEXT)
    noise = _f3(tab, _CUR_NOISE)
    for s in range(nsim):
        r = res_p[s]
        for j in range(nj):
            # the plant's encoder (twin.step_kernel.encoder_angles, the same formula)
            a = enc_p[s, j] * qpos[s, qadr[j]]
            y[s, j] = a if r == 0.0 else math.floor(a / r + 1e-9) * r
            cur[s, j] = act[s, cidx[j]] + coff[s, j]
            if ip[_CUR_NOISE_ON]:
                cur[s, j] += noise[cnext[0], s, j]
            bus[s, j] = supply[s, j] * nominal[s]
    if ip[_CUR_NOISE_ON]:
        cnext[0] += 1
    state = _i1(tab, _STATE)
    y_used = y
    if ip[_OWN]:  # its own encoder, from the true angle (OwnEncoder.read, then the signs)
        res, off, enc = fp[FP_OWN_RES], _f2(tab, _OWN_OFF), _f1(tab, _SUP_ENC_DIR)
        onext, onoise = _i1(tab, _OWN_NEXT), _f3(tab, _OWN_NOISE)
        y_used = scratch[3]
        for s in range(nsim):
            for j in range(nj):
                x = qpos[s, qadr[j]] + off[s, j]
                if ip[_OWN_NOISE_ON]:
                    x = x + onoise[onext[0], s, j]
                y_used[s, j] = math.floor(x / res) * res * enc[j]
        if ip[_OWN_NOISE_ON]:
            onext[0] += 1
    worst = _f2(tab, _WORST)
    flags = numba.carray(_boolp(tab[_FLAGS, 0]), (tab[_FLAGS, 1], tab[_FLAGS, 2]))
    n_new = instant(
        t,
        y_used,
        cur,
        bus,
        _f2(tab, _U_SUP),
        _f2(tab, _Q_REF)[ip[_K]],
        _f2(tab, _Q_CMD),
        _f2(tab, _FORCE),
        _f1(tab, _PAR),
        _i1(tab, _IPAR),
        _f2(tab, _PJ),
        _f3(tab, _HIST),
        _f3(tab, _FJ),
        _i3(tab, _IJ),
        _f2(tab, _FT),
        _i2(tab, _IT),
        worst,
        flags,
        state,
    )
    if ip[_OWN]:
        n_new = disagreement(
            y,
            y_used,
            _f1(tab, _SUP_ENC_DIR),
            fp[FP_DISAGREE_MAX],
            ip[_N_PERSIST_DIS],
            _i1(tab, _DIS_N),
            state,
            worst,
            flags,
            N_CHECKS - 1,
        )
    _f2(tab, _Y_LAST)[:, :] = y_used
    ip[_INSTANTS] += 1
    return n_new


@numba.njit(cache=True)
def _record_row(tab, k):  # pragma: no cover - compiled
    """Row ``k`` of the supervisor's record channels (``Supervisor.readouts``' copies)."""
    _i2(tab, _REC_STATE)[k] = _i1(tab, _STATE)
    _i2(tab, _REC_REASON)[k] = _i1(tab, _REASON)
    _f2(tab, _REC_TRIP_T)[k] = _f1(tab, _TRIP_T)
    _f3(tab, _REC_WORST)[k] = _f2(tab, _WORST)
    _i2(tab, _REC_CAUSE)[k] = _i1(tab, _CAUSE)
    _i1(tab, _ROW_K)[0] = k


@numba.njit(cache=True)
def _ready(tab, ip, marks, lo, hi):  # pragma: no cover - compiled
    """Whether marks ``lo`` .. ``hi - 1`` can run compiled: with instants among them, every
    twin armed and their noise readings drawn (``Supervisor.fused_ready`` otherwise)."""
    n = 0
    for mk in range(lo, hi):
        for c in range(1, 4):
            if marks[mk, c] == OP_INSTANT:
                n += 1
    if n == 0:
        return True
    state = _i1(tab, _STATE)
    for s in range(state.shape[0]):
        if state[s] != 0:
            return False
    if ip[_CUR_NOISE_ON] and _i1(tab, _CUR_FILLED)[0] - _i1(tab, _CUR_NEXT)[0] < n:
        return False
    if ip[_OWN_NOISE_ON] and _i1(tab, _OWN_FILLED)[0] - _i1(tab, _OWN_NEXT)[0] < n:
        return False
    return True


@numba.njit(cache=True)
def run(tab, fp, ip, marks, lo, hi, final, u_loop, u_delay):  # pragma: no cover - compiled
    """Marks ``lo`` .. ``hi - 1`` of one tick, each after the physics steps up to it (none
    before mark 0), then the steps to the tick's end if ``final``, else ``mj_forward`` at the
    state and command the marks leave (the read-outs' forward pass, :meth:`twin.batch.
    BatchedPlant.readouts`).

    Parameters
    ----------
    tab : ndarray
        ``(N_SLOTS, 4)`` int64: each array's address and shape (:data:`SLOT`).
    fp, ip : ndarray
        The float and integer scalars (``FP_*``, :data:`IP`); ``ip["instants"]`` counts the
        supervisor instants done.
    marks : ndarray
        ``(n_marks, 4)`` int64: the substep of each mark and its operations in order
        (``OP_*``, 0 none).
    lo, hi : int
        The first mark to do and the one after the last.
    final : bool
        Step from the last mark to the tick's end (``ip["nstep"]``; with ``hi`` the number of
        marks).
    u_loop, u_delay : ndarray
        ``(nsim, n_joints)``: the commands the loop and the delayed latch latch (counts).

    Returns
    -------
    int
        ``8 m + status``: ``NOT_READY`` (nothing done, m = ``lo``: a twin not armed, or too
        few noise readings drawn for the instants), ``DONE`` (m = ``hi``), ``TRIPPED`` (a twin
        tripped at mark m's instant; its later operations not done), ``BAD_STATE`` (a new
        warning or a non-finite state after the steps up to mark m; m = n_marks: to the tick's
        end), ``BAD_COMMAND`` (a latch of a non-finite command at mark m, nothing latched).
    """
    n_marks = marks.shape[0]
    if not _ready(tab, ip, marks, lo, hi):
        return 8 * lo + NOT_READY
    first = True
    for mk in range(lo, hi):
        if mk > 0:
            if _advance(tab, ip, marks[mk, 0] - marks[mk - 1, 0], first) != 0:
                return 8 * mk + BAD_STATE
            first = False
        for c in range(1, 4):
            op = marks[mk, c]
            if op == OP_LOOP_LATCH or op == OP_DELAY_LATCH:
                if not _latch(tab, u_loop if op == OP_LOOP_LATCH else u_delay):
                    return 8 * mk + BAD_COMMAND
            elif op == OP_INSTANT:
                t = fp[FP_T0] + marks[mk, 0] * fp[FP_DT]
                if _instant(tab, fp, ip, t) != 0:
                    return 8 * mk + TRIPPED
    if final:
        if _advance(tab, ip, ip[_NSTEP] - marks[n_marks - 1, 0], first) != 0:
            return 8 * n_marks + BAD_STATE
    else:
        if ip[_ROWS]:
            _record_row(tab, ip[_K])
        _call(ip[_FORWARD], ip[_M], ip[_D])
    return 8 * hi + DONE
