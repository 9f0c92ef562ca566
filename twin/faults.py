"""Timed faults as config, injected as a tick stage at the layer where each one happens.

A fault event is a mapping ``{"kind", "joint", "start" (s), "duration" (s, or None: permanent),
...parameters}`` (:data:`FAULT_KINDS` lists the kinds, their layer and parameters with their
defaults); :func:`parse_faults` validates a sequence of events and returns them normalised
(every key filled, numbers as floats), so a run spec's ``faults`` round-trips through JSON and
hashes alike.  Errors name the section (``faults[i]``), the key and the valid values.

Layers (:mod:`twin.stages`)
---------------------------
``measure``
    What the encoder reports: ``encoder_frozen`` (the count holds its value at the onset while
    the shaft moves), ``encoder_jump`` (the count jumps by ``counts`` and stays offset),
    ``encoder_noise`` (a burst of Gaussian count noise, std ``counts``, seeded) and
    ``encoder_sign`` (the counter's direction inverts at the onset, e.g. swapped A/B lines:
    the reported angle moves opposite to the shaft from the onset value on).  Applied in
    :meth:`FaultInjector.measure` (what the controller sees) and in :meth:`FaultInjector.sense`
    (what a supervisor reading the same encoder at its own instants sees).
``command``
    ``overrun``: the control task overruns its period; on every ``miss_every``-th tick of the
    window (1: every tick, a hung controller) no new command reaches the driver (the last one
    is held) and the controller's heartbeat is missing (:meth:`FaultInjector.heartbeat`).
``plant``
    Acts on the plant at the physics substep its start (and end) time falls in
    (:meth:`FaultInjector.on_interrupt`), through the plant's drive state
    (:meth:`twin.batch.BatchedPlant.set_drive`):
    ``driver_stuck`` (the bridge is stuck at duty ``pwm`` whatever its input: a runaway),
    ``phase_open`` (the winding's circuit opens: no torque, no back-EMF current),
    ``winding_short`` (the winding's terminals shorted through ~0 ohm: 0 V at the motor, the
    back-EMF drives a braking current), ``supply_sag`` (the bus drops to ``fraction`` of its
    nominal voltage), ``supply_loss`` (the bus is lost: every bridge is unpowered, its switches
    off, so every winding is open) and ``payload_drop`` (the payload at the handle falls off:
    its mass goes to 0, :meth:`twin.batch.BatchedPlant.set_payload`).

``patient``
    ``patient_spasm``: the arm's ``muscles`` (flexors, extensors or all) contract involuntarily
    at excitation ``level`` (at least: the patient's own drive adds where larger), applied by
    :class:`PatientFaults`, a stage AFTER the patient's muscle drive (:mod:`twin.patient`) at its
    update instants; ``patient_pull``: a sudden voluntary pull, the hand's force on the handle
    rising to ``force`` N along ``direction`` (toward the body: from the grip to the shoulder)
    in ``rise`` s and held to the event's end, produced by the mono-articular muscles
    (:class:`PatientFaults`).  Both need a twin with the arm (``patient.profile`` not
    ``"none"``).

Not modelled: control-task jitter as a fault (the loop's command latch is one substep for
every twin of a batch).

The record channel ``fault_active`` (per tick and joint) is the bitmask ``sum(1 << i)`` of the
kinds active at ``t_k`` on that joint, ``i`` the kind's index in :data:`FAULT_KINDS`
(:func:`fault_bits`).  ``fault_peak_force`` (coupled robot) is the largest static-equivalent
handle force ``|J(q)^-T tau|`` of the motor torques at the physics substeps since the previous
tick, from the twin's first fault onset on (0 before): the control ticks alone miss a transient
shorter than a tick (a stuck bridge stopped within it).  The same probe, at every physics
substep from the onset on, gives ``fault_peak_speed`` (the largest true handle speed),
``fault_travel`` (the handle's path length since the previous tick), ``fault_peak_robot_speed``
(the largest true handle speed at the substeps where the motors deliver more than
:data:`twin.safety.ROBOT_POWER_MIN` into the linkage: robot-driven motion,
:func:`twin.safety.robot_driven_speed`) and, with the patient's arm, ``fault_peak_hand_force``
(the largest force at the grip's sensor).
"""

from __future__ import annotations

import functools
import math
import numbers
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.driver import DRIVE_NORMAL, DRIVE_OPEN, DRIVE_SHORT
from twin.errors import ConfigError
from twin.errors import ConfigError as _CE
from twin.kinematics import forward, jacobian
from twin.patient import MuscleDrive, hand_jacobian, hand_position
from twin.protocols import twin_plant
from twin.safety import robot_driven_speed
from twin.stages import LoopView, TickStage, rows, twin_axes

if TYPE_CHECKING:  # pragma: no cover
    from twin.protocols import Plant

__all__ = [
    "FAULT_KINDS",
    "PULL_DIRECTIONS",
    "DriveState",
    "FaultError",
    "FaultInjector",
    "FaultKind",
    "PatientFaults",
    "PatientSpasm",
    "fault_bits",
    "parse_faults",
    "patient_fault_stages",
    "pull_profile",
]


class FaultError(ConfigError):
    """A fault event that cannot mean a fault (the message names ``faults[i].key``)."""


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault: its layer, its parameters ``{name: (type, default)}`` and whether it
    acts on one joint (``per_joint``) or on the whole robot (``joint`` must be ``"all"``)."""

    layer: str
    params: Mapping[str, tuple[type, Any]]
    per_joint: bool
    doc: str


#: Every fault kind, in the order of their bits in ``fault_active``.
FAULT_KINDS: dict[str, FaultKind] = {
    "encoder_frozen": FaultKind("measure", {}, True, "the count holds its onset value"),
    "encoder_jump": FaultKind("measure", {"counts": (int, 600)}, True, "count offset (counts)"),
    "encoder_noise": FaultKind(
        "measure", {"counts": (float, 60.0)}, True, "Gaussian count noise, std (counts)"
    ),
    "encoder_sign": FaultKind("measure", {}, True, "counting direction inverted at the onset"),
    "driver_stuck": FaultKind("plant", {"pwm": (float, 255.0)}, True, "bridge stuck at a duty"),
    "phase_open": FaultKind("plant", {}, True, "winding circuit open (no current)"),
    "winding_short": FaultKind("plant", {}, True, "winding terminals shorted (0 V)"),
    "supply_sag": FaultKind(
        "plant", {"fraction": (float, 0.5)}, False, "bus at a fraction of nominal"
    ),
    "supply_loss": FaultKind("plant", {}, False, "bus lost: every winding open"),
    "overrun": FaultKind(
        "command", {"miss_every": (int, 1)}, False, "every n-th control tick missed (held)"
    ),
    "payload_drop": FaultKind("plant", {}, False, "the handle's payload falls off"),
    "patient_spasm": FaultKind(
        "patient",
        {"muscles": (str, "flexors"), "level": (float, 0.5)},
        False,
        "the arm's muscles contract involuntarily (needs the patient's arm)",
    ),
    "patient_pull": FaultKind(
        "patient",
        {"force": (float, 40.0), "direction": (str, "toward_body"), "rise": (float, 0.1)},
        False,
        "a sudden voluntary pull: the hand's force on the handle rises to `force` N along "
        "`direction` in `rise` s (needs the patient's arm)",
    ),
}

#: The directions a ``patient_pull`` may name: ``toward_body`` (from the grip toward the
#: shoulder: the patient pulls the handle toward the body), ``away_from_body`` (the opposite),
#: or a base-frame axis.
PULL_DIRECTIONS: tuple[str, ...] = ("toward_body", "away_from_body", "+x", "-x", "+y", "-y")

#: The muscle groups a ``patient_spasm`` may name (twin.patient.MUSCLES order).
SPASM_MUSCLES: dict[str, tuple[bool, ...]] = {
    "flexors": (True, False, True, False, True, False),
    "extensors": (False, True, False, True, False, True),
    "all": (True,) * 6,
}

#: Largest peak force (N) a ``patient_pull`` may state: ISO/TS 15066's transient limit of the
#: hand region (twin.safety), the most any campaign question needs (the arm's muscles saturate
#: well below it in most poses: the excitations clip at 1).
PULL_FORCE_MAX: float = 280.0

_COMMON = ("kind", "joint", "start", "duration")


def fault_bits(kind: str) -> int:
    """The bit of ``kind`` in the ``fault_active`` channel."""
    return 1 << list(FAULT_KINDS).index(kind)


def _num(where: str, value: Any, kind: type) -> Any:
    if kind is str:
        if not isinstance(value, str):
            raise FaultError(f"{where} must be a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        what = "an integer" if kind is int else "a finite number"
        raise FaultError(f"{where} must be {what}, got {value!r}")
    if kind is int:
        if not isinstance(value, numbers.Integral):
            raise FaultError(f"{where} must be an integer, got {value!r}")
        return int(value)
    if not math.isfinite(float(value)):
        raise FaultError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def parse_faults(
    events: Sequence[Mapping[str, Any]] | None,
    *,
    joint_names: Sequence[str] = ("q1", "q12"),
    duration: float | None = None,
    pwm_max: float = 255.0,
) -> tuple[dict[str, Any], ...]:
    """Validate fault events and return them normalised (every key, floats where floats).

    Parameters
    ----------
    events : sequence of mapping, or None
        Fault events (module docstring); None or empty: no fault.
    joint_names : sequence of str
        The robot's joints (``joint`` must be one of them or ``"all"``).
    duration : float, optional
        The run's length (s); an event starting at or after it is refused.
    pwm_max : float
        Full-scale duty (counts) a ``driver_stuck`` duty must lie within.

    Raises
    ------
    FaultError
        On an unknown kind or key, a wrong type, a value out of range; the message names
        ``faults[i].key`` and the valid values.
    """
    if events is None:
        return ()
    if isinstance(events, Mapping) or isinstance(events, str | bytes):
        raise FaultError(f"faults must be a list of fault events, got {events!r}")
    out = []
    joints = [*joint_names, "all"]
    for i, ev in enumerate(events):
        where = f"faults[{i}]"
        if not isinstance(ev, Mapping):
            raise FaultError(f"{where} must be a mapping with a 'kind', got {ev!r}")
        kind = ev.get("kind")
        if kind not in FAULT_KINDS:
            raise FaultError(
                f"{where}.kind: unknown fault kind {kind!r}; valid kinds: {list(FAULT_KINDS)}"
            )
        spec = FAULT_KINDS[kind]
        valid = [*_COMMON, *spec.params]
        unknown = sorted(set(ev) - set(valid))
        if unknown:
            raise FaultError(f"{where}: unknown key(s) {unknown} of a {kind} fault; valid: {valid}")
        joint = ev.get("joint", "all")
        if joint not in joints:
            raise FaultError(f"{where}.joint must be one of {joints}, got {joint!r}")
        if not spec.per_joint and joint != "all":
            raise FaultError(
                f"{where}.joint: a {kind} fault acts on the whole robot; joint must be 'all', "
                f"got {joint!r}"
            )
        if "start" not in ev:
            raise FaultError(f"{where}.start (s) is required")
        start = _num(f"{where}.start", ev["start"], float)
        if start < 0 or (duration is not None and start >= duration):
            bound = "" if duration is None else f" and < the run's duration {duration} s"
            raise FaultError(f"{where}.start must be >= 0 s{bound}, got {start}")
        dur = ev.get("duration")
        if dur is not None:
            dur = _num(f"{where}.duration", dur, float)
            if dur <= 0:
                raise FaultError(f"{where}.duration must be > 0 s or null (permanent), got {dur}")
        norm: dict[str, Any] = {"kind": kind, "joint": joint, "start": start, "duration": dur}
        for name, (typ, default) in spec.params.items():
            norm[name] = _num(f"{where}.{name}", ev.get(name, default), typ)
        _check_params(where, kind, norm, pwm_max)
        out.append(norm)
    return tuple(out)


def _check_params(where: str, kind: str, ev: dict[str, Any], pwm_max: float) -> None:
    if kind == "encoder_jump" and ev["counts"] == 0:
        raise FaultError(f"{where}.counts must be a non-zero number of counts, got 0")
    if kind == "encoder_noise" and ev["counts"] <= 0:
        raise FaultError(f"{where}.counts (noise std, counts) must be > 0, got {ev['counts']}")
    if kind == "driver_stuck" and not abs(ev["pwm"]) <= pwm_max:
        raise FaultError(f"{where}.pwm must lie in [-{pwm_max}, {pwm_max}] counts, got {ev['pwm']}")
    if kind == "supply_sag" and not 0.0 < ev["fraction"] < 1.0:
        raise FaultError(
            f"{where}.fraction (bus voltage / nominal) must lie in (0, 1), got {ev['fraction']} "
            "(a lost supply is the supply_loss kind)"
        )
    if kind == "patient_spasm":
        if ev["muscles"] not in SPASM_MUSCLES:
            raise FaultError(
                f"{where}.muscles must be one of {list(SPASM_MUSCLES)}, got {ev['muscles']!r}"
            )
        if not 0.0 < ev["level"] <= 1.0:
            raise FaultError(f"{where}.level (excitation) must lie in (0, 1], got {ev['level']}")
    if kind == "patient_pull":
        if ev["direction"] not in PULL_DIRECTIONS:
            raise FaultError(
                f"{where}.direction must be one of {list(PULL_DIRECTIONS)}, got {ev['direction']!r}"
            )
        if not 0.0 < ev["force"] <= PULL_FORCE_MAX:
            raise FaultError(
                f"{where}.force (peak hand force, N) must lie in (0, {PULL_FORCE_MAX}], got "
                f"{ev['force']}"
            )
        if ev["rise"] < 0.0:
            raise FaultError(f"{where}.rise (rise time, s) must be >= 0, got {ev['rise']}")
        if ev["duration"] is not None and ev["rise"] > ev["duration"]:
            raise FaultError(
                f"{where}.rise ({ev['rise']} s) must not exceed the event's duration "
                f"({ev['duration']} s)"
            )
    if kind == "overrun" and ev["miss_every"] < 1:
        raise FaultError(f"{where}.miss_every must be an integer >= 1, got {ev['miss_every']}")


# ---------------------------------------------------------------------- the drive's state
class DriveState:
    """What the faults and a supervisor's stop ask of the drive, combined, pushed to the plant.

    Per twin and joint: ``fault_mode`` / ``sup_mode`` (:data:`twin.plant.DRIVE_NORMAL`,
    ``DRIVE_OPEN``, ``DRIVE_SHORT``), ``stuck`` (NaN or a duty) and ``supply`` (bus fraction).
    The plant's mode is the fault's where a fault changes the circuit (an open or shorted
    winding stays so whatever the supervisor does), else the supervisor's.
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self.fault_mode = np.zeros(shape, dtype=np.int64)
        self.sup_mode = np.zeros(shape, dtype=np.int64)
        self.stuck = np.full(shape, np.nan)
        self.supply = np.ones(shape)

    def clear(self) -> None:
        """Healthy drive, no stop."""
        self.fault_mode[:] = DRIVE_NORMAL
        self.sup_mode[:] = DRIVE_NORMAL
        self.stuck[:] = np.nan
        self.supply[:] = 1.0

    def mode(self) -> NDArray[np.int64]:
        """The combined mode per twin and joint."""
        return np.where(self.fault_mode != DRIVE_NORMAL, self.fault_mode, self.sup_mode)

    def push(self, plant: Plant) -> None:
        """Write the combined state into the plant (:meth:`twin.batch.BatchedPlant.set_drive`)."""
        plant.set_drive(stuck=self.stuck, supply=self.supply, mode=self.mode())  # type: ignore[attr-defined]


#: Each loop's one :class:`DriveState`, shared by its fault injector and supervisor stages: kept
#: here (the stages' state is this module's, not an attribute put on the loop), by the loop's
#: identity (a loop need not be hashable: a dataclass view is not), gone with the loop.
_DRIVE_STATES: dict[int, tuple[weakref.ref[Any], DriveState]] = {}


def drive_state_of(loop: LoopView) -> DriveState:
    """The loop's one :class:`DriveState` (created on first use, shaped like its commands)."""
    key = id(loop)
    held = _DRIVE_STATES.get(key)
    ds = held[1] if held is not None and held[0]() is loop else None
    nj = len(loop.plant.joint_names)
    shape = (*twin_axes(loop.plant), nj)
    if ds is None or ds.shape != shape:
        ds = DriveState(shape)
        _DRIVE_STATES[key] = (weakref.ref(loop, functools.partial(_forget, key)), ds)
    return ds


def _forget(key: int, _ref: object) -> None:
    """Drop a collected loop's drive state (its weak reference's callback)."""
    _DRIVE_STATES.pop(key, None)


# ---------------------------------------------------------------------- the stage
class FaultInjector(TickStage):
    """Injects each twin's fault events at their layer (module docstring).

    Parameters
    ----------
    events : sequence of sequence of dict
        Per twin, its normalised events (:func:`parse_faults`); one sequence for a single plant.
    joint_names : sequence of str
    counts_per_rev : sequence of int
        Encoder resolution per twin (counts per output revolution).
    seeds : sequence of int
        Per twin, the seed of its noise bursts (one generator per event, seeded
        ``(seed, event index)``, so a twin draws the same noise alone or in a batch).
    encoder_signs : sequence of array_like, optional
        Per twin and joint, the encoder's sign (``encoder.direction_<joint>``; default +1).
    """

    name = "faults"

    def __init__(
        self,
        events: Sequence[Sequence[Mapping[str, Any]]],
        *,
        joint_names: Sequence[str],
        counts_per_rev: Sequence[int],
        seeds: Sequence[int],
        encoder_signs: Sequence[ArrayLike] | None = None,
    ) -> None:
        self.events = [tuple(dict(e) for e in evs) for evs in events]
        self.joint_names = tuple(joint_names)
        self.nsim = len(self.events)
        if not (len(counts_per_rev) == len(seeds) == self.nsim):
            raise ValueError("one event list, encoder resolution and seed per twin")
        self.res = np.array(
            [2 * math.pi / c if c > 0 else 0.0 for c in counts_per_rev], dtype=float
        )
        self.seeds = [int(s) for s in seeds]
        #: Per twin and joint, the encoder's sign (the probe's joint angles from the counts).
        self.signs = (
            np.ones((self.nsim, len(self.joint_names)))
            if encoder_signs is None
            else np.asarray(encoder_signs, dtype=float).reshape(self.nsim, -1)
        )
        self._flat = [
            (i, e_i, ev) for i, evs in enumerate(self.events) for e_i, ev in enumerate(evs)
        ]

    # -------------------------------------------------------------- helpers
    def _cols(self, ev: Mapping[str, Any]) -> list[int] | slice:
        return slice(None) if ev["joint"] == "all" else [self.joint_names.index(ev["joint"])]

    @staticmethod
    def _active(ev: Mapping[str, Any], t: float) -> bool:
        eps = 1e-9
        if t < ev["start"] - eps:
            return False
        return ev["duration"] is None or t < ev["start"] + ev["duration"] - eps

    def _2d(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        return rows(a, self.nsim)

    # -------------------------------------------------------------- TickStage
    def reset(self, loop: LoopView) -> None:
        """Start of a run: healthy drive, fresh noise generators, no captured encoder values."""
        (nsim,) = twin_axes(loop.plant)
        if nsim != self.nsim:
            raise ValueError(f"fault events for {self.nsim} twin(s), the plant has {nsim}")
        self.Ts, self.dt, self.nstep = loop.Ts, loop.plant.timestep, loop.nstep
        self.drive = drive_state_of(loop)
        self.drive.clear()
        self._rng = {
            (i, e): np.random.default_rng([self.seeds[i], e])
            for i, e, ev in self._flat
            if ev["kind"] == "encoder_noise"
        }
        self._held: dict[tuple[int, int], NDArray[np.float64]] = {}
        self._u_sent: NDArray[np.float64] | None = None
        self._k_start: dict[tuple[int, int], int] = {}
        self._beat = np.ones(self.nsim, dtype=bool)
        self._plant_state: tuple[Any, ...] | None = None
        self._payload_dropped = np.zeros(self.nsim, dtype=bool)
        names = self.joint_names
        self._probe = ("q1" in names and "q12" in names) and twin_plant(
            loop.plant, self.name
        ).is_coupled
        self._first = np.array(
            [min((ev["start"] for ev in evs), default=np.inf) for evs in self.events]
        )
        self._hand = self._probe and getattr(loop.plant, "patient_index", None) is not None
        self._peak = np.zeros(self.nsim)
        self._peak_v = np.zeros(self.nsim)
        self._peak_vr = np.zeros(self.nsim)
        self._travel = np.zeros(self.nsim)
        self._peak_hand = np.zeros(self.nsim)
        self._last_xy = np.full((self.nsim, 2), np.nan)

    def sense(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The encoder angles (rad) at time ``t`` with the measurement faults applied.

        ``y`` is the healthy encoder's reading (``plant.measure()``), (n_joints,) or
        (nsim, n_joints); a new array is returned.
        """
        out = np.array(self._2d(np.asarray(y, dtype=float)), dtype=float)
        healthy = out.copy()
        for i, e, ev in self._flat:
            kind = FAULT_KINDS[ev["kind"]]
            if kind.layer != "measure" or not self._active(ev, t):
                continue
            cols = self._cols(ev)
            k = ev["kind"]
            if k in ("encoder_frozen", "encoder_sign"):
                onset = self._held.setdefault((i, e), healthy[i, cols].copy())
                if k == "encoder_frozen":
                    out[i, cols] = onset
                else:
                    out[i, cols] = 2 * onset - out[i, cols]
            elif k == "encoder_jump":
                out[i, cols] += ev["counts"] * self.res[i]
            else:  # encoder_noise
                n = len(self.joint_names) if isinstance(cols, slice) else len(cols)
                draw = np.rint(self._rng[(i, e)].normal(0.0, ev["counts"], n))
                out[i, cols] += draw * self.res[i]
        return out

    def measure(self, k: int, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """What the controller sees: :meth:`sense` at ``t_k``."""
        return self.sense(t, y)

    def heartbeat(self, k: int) -> NDArray[np.bool_]:
        """Per twin: True when tick ``k``'s command reached the driver (no overrun)."""
        return self._beat.copy()

    def command(
        self, k: int, t: float, y: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Overruns: on a missed tick the last command sent is held and no heartbeat comes."""
        u2 = np.array(self._2d(np.asarray(u, dtype=float)), dtype=float)
        self._beat[:] = True
        for i, e, ev in self._flat:
            if ev["kind"] != "overrun" or not self._active(ev, t):
                continue
            k0 = self._k_start.setdefault((i, e), k)
            if (k - k0) % ev["miss_every"] == 0:
                self._beat[i] = False
                if self._u_sent is not None:
                    u2[i] = self._u_sent[i]
        self._u_sent = u2.copy()
        return u2

    def _substep(self, t_fault: float, tk: float) -> int | None:
        """The substep of the tick at ``tk`` in which time ``t_fault`` falls (None: another)."""
        j = math.ceil((t_fault - tk) / self.dt - 1e-9)
        return j if 0 <= j < self.nstep else None

    def interrupts(self, k: int, nstep: int) -> list[int]:
        """Substeps of tick ``k`` at which a plant fault of some twin starts or ends; every
        substep once a twin's first fault has begun (the peak force probe, coupled robot)."""
        tk = k * self.Ts
        if self._probe and self._first.min() < tk + self.Ts - 1e-9:
            return list(range(nstep))
        marks = set()
        for _, _, ev in self._flat:
            if FAULT_KINDS[ev["kind"]].layer != "plant":
                continue
            edges = [ev["start"]]
            if ev["duration"] is not None:
                edges.append(ev["start"] + ev["duration"])
            for edge in edges:
                j = self._substep(edge, tk)
                if j is not None:
                    marks.add(j)
        return sorted(marks)

    def _sample(self, t: float, plant: Plant) -> None:
        """Fold the handle's state now into the probes since the last tick (twins whose first
        fault has begun): the static-equivalent handle force, the handle speed, the handle's
        path, and the force sensor at the patient's grip (with the arm)."""

        on = self._first <= t + 1e-9
        if not on.any():
            return
        names = self.joint_names
        a, b = names.index("q1"), names.index("q12")
        q_true, qd_true = plant.joint_state()  # type: ignore[attr-defined]
        q, qd = (
            self._2d(np.asarray(q_true, dtype=float)),
            self._2d(np.asarray(qd_true, dtype=float)),
        )
        tau = self._2d(np.asarray(plant.drive_signals()["motor_torque"], dtype=np.float64))  # type: ignore[attr-defined]
        J = jacobian(q[:, a], q[:, b])
        rhs = np.stack([tau[:, a], tau[:, b]], axis=-1)[..., None]
        F = np.linalg.norm(np.linalg.solve(np.swapaxes(J, -1, -2), rhs)[..., 0], axis=-1)
        self._peak = np.where(on, np.maximum(self._peak, F), self._peak)
        v = np.linalg.norm(J @ np.stack([qd[:, a], qd[:, b]], axis=-1)[..., None], axis=(-2, -1))
        self._peak_v = np.where(on, np.maximum(self._peak_v, v), self._peak_v)
        vr = robot_driven_speed(v, tau, qd)
        self._peak_vr = np.where(on, np.maximum(self._peak_vr, vr), self._peak_vr)
        xy = forward(q[:, a], q[:, b])
        seen = ~np.isnan(self._last_xy[:, 0])
        d = np.linalg.norm(xy - np.where(seen[:, None], self._last_xy, xy), axis=-1)
        self._travel = np.where(on, self._travel + d, self._travel)
        self._last_xy = np.where(on[:, None], xy, self._last_xy)
        if self._hand:
            f = np.linalg.norm(self._2d(np.asarray(plant.interaction_force_sensor())), axis=-1)  # type: ignore[attr-defined]
            self._peak_hand = np.where(on, np.maximum(self._peak_hand, f), self._peak_hand)

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """Set every twin's plant faults as they are at ``t_k + j dt``; push what changed;
        sample the handle force for the peak probe (before the fault acts at this substep)."""
        t = k * self.Ts + j * self.dt
        if self._probe:
            self._sample(t, plant)
        ds = self.drive
        shape = (self.nsim, len(self.joint_names))
        mode = np.zeros(shape, dtype=np.int64)
        stuck = np.full(shape, np.nan)
        supply = np.ones(shape)
        drop = np.zeros(self.nsim, dtype=bool)
        for i, _, ev in self._flat:
            if FAULT_KINDS[ev["kind"]].layer != "plant" or not self._active(ev, t):
                continue
            cols = self._cols(ev)
            kind = ev["kind"]
            if kind == "driver_stuck":
                stuck[i, cols] = ev["pwm"]
            elif kind == "phase_open":
                mode[i, cols] = DRIVE_OPEN
            elif kind == "winding_short":
                mode[i, cols] = np.where(mode[i, cols] == DRIVE_OPEN, DRIVE_OPEN, DRIVE_SHORT)
            elif kind == "supply_sag":
                supply[i, cols] = np.minimum(supply[i, cols], ev["fraction"])
            elif kind == "supply_loss":
                supply[i, cols] = 0.0
                mode[i, cols] = DRIVE_OPEN
            elif kind == "payload_drop":
                drop[i] = True
        state = (mode.tobytes(), stuck.tobytes(), supply.tobytes())
        if state != self._plant_state:
            self._plant_state = state
            ds.fault_mode[:] = mode
            ds.stuck[:] = stuck
            ds.supply[:] = supply
            ds.push(plant)
        if (drop != self._payload_dropped).any():
            mass = np.where(drop & ~self._payload_dropped, 0.0, np.nan)
            # a payload that came back (a timed drop's end): its configured mass again
            back = ~drop & self._payload_dropped
            if back.any():
                configs = getattr(plant, "configs", None) or [plant.config]  # type: ignore[attr-defined]
                mass = np.where(back, [float(c.payload.mass) for c in configs], mass)
            self._payload_dropped = drop
            plant.set_payload(mass)  # type: ignore[attr-defined]

    def active_bits(self, t: float) -> NDArray[np.int64]:
        """``fault_active`` at time ``t``: per twin and joint, the bits of the active kinds."""
        bits = np.zeros((self.nsim, len(self.joint_names)), dtype=np.int64)
        for i, _, ev in self._flat:
            if self._active(ev, t):
                bits[i, self._cols(ev)] |= fault_bits(ev["kind"])
        return bits

    def readouts(self, k: int) -> dict[str, NDArray[Any]]:
        """``fault_active`` at ``t_k``; the substep probes since the last tick:
        ``fault_peak_force``, ``fault_peak_speed``, ``fault_peak_robot_speed``,
        ``fault_travel`` and ``fault_peak_hand_force`` (NaN where the twin has no handle / no
        arm)."""
        nan = np.full(self.nsim, np.nan)
        out = {
            "fault_peak_force": self._peak if self._probe else nan,
            "fault_peak_speed": self._peak_v if self._probe else nan,
            "fault_peak_robot_speed": self._peak_vr if self._probe else nan,
            "fault_travel": self._travel if self._probe else nan,
            "fault_peak_hand_force": self._peak_hand if self._hand else nan,
        }
        self._peak = np.zeros(self.nsim)
        self._peak_v = np.zeros(self.nsim)
        self._peak_vr = np.zeros(self.nsim)
        self._travel = np.zeros(self.nsim)
        self._peak_hand = np.zeros(self.nsim)
        return {
            "fault_active": self.active_bits(k * self.Ts),
            **{name: v.copy() for name, v in out.items()},
        }

    def meta(self) -> dict[str, Any]:
        """The events (per twin for a batch)."""
        return {"events": [list(e) for e in self.events], "kinds": list(FAULT_KINDS)}


def pull_profile(ev: Mapping[str, Any], t: float) -> float:
    """The fraction (0..1) of a ``patient_pull``'s peak force at time ``t`` (s): a half-cosine
    rise from 0 at ``start`` to 1 at ``start + rise``, held to the event's end (0 outside)."""
    if not FaultInjector._active(ev, t):
        return 0.0
    x = (t - ev["start"]) / ev["rise"] if ev["rise"] > 0 else 1.0
    return 0.5 * (1.0 - math.cos(math.pi * min(max(x, 0.0), 1.0)))


def _force_length(model: Any, acts: NDArray[np.intp], length: NDArray[np.float64]) -> NDArray:
    """Active force-length factor (1) of muscles ``acts`` at tendon lengths ``length`` (m),
    isometric (MuJoCo's own curve, ``mju_muscleGain`` at zero velocity and unit force)."""

    out = np.empty(length.shape)
    for c, a in enumerate(acts):
        prm = np.array(model.actuator_gainprm[a, :9], dtype=float)
        prm[2] = 1.0  # unit peak force: the gain is -FL(L) FV(0) = -FL(L)
        lr = np.array(model.actuator_lengthrange[a], dtype=float)
        acc0 = float(model.actuator_acc0[a])
        for i in np.ndindex(length.shape[:-1]):
            out[(*i, c)] = -mujoco.mju_muscleGain(float(length[(*i, c)]), 0.0, lr, acc0, prm)
    return out


class PatientFaults(TickStage):
    """The patient's faults: ``patient_spasm`` (the named muscles at least at ``level``) and
    ``patient_pull`` (a sudden voluntary hand force), over the patient's own drive.

    Runs after :class:`twin.patient.MuscleDrive` (it reads the drive's last excitations) at the
    drive's update instants while an event may act (for a pull, every ``drive_period`` of the
    event, whether or not the drive itself updates), and at every event's start and end
    substep.  The excitations are ``clip(max(drive + pull, spasm), 0, 1)``.

    A pull of peak ``force`` F along the unit vector ``d`` (``direction``: toward the body =
    from the grip to the shoulder) is the hand force ``f = F s(t) d`` the patient applies to the
    handle (``s``: :func:`pull_profile`): the arm's joint torques ``tau = J_hand(q)^T f`` made by
    the mono-articular muscles, ``e = |tau_j| / (F0 r FL(L))`` on the flexor (``tau_j > 0``) or
    extensor of joint ``j``, with ``F0`` the peak isometric force (strength included), ``r``
    the moment arm and ``FL`` the muscle's force-length factor at its length now.  With the
    arm held still, the robot's force on the hand changes by ``-f`` once the activation has
    followed (10 ms activation time constant); excitations clip at 1, so a pull beyond the
    arm's strength in its pose saturates (``muscle_excitation`` shows it).

    Parameters
    ----------
    events : sequence of sequence of dict
        Per twin, its normalised events (only the ``patient`` layer's are used).
    """

    name = "patient_faults"

    def __init__(self, events: Sequence[Sequence[Mapping[str, Any]]]) -> None:
        self.events = [
            tuple(dict(e) for e in evs if e["kind"] in ("patient_spasm", "patient_pull"))
            for evs in events
        ]
        self.nsim = len(self.events)

    def reset(self, loop: LoopView) -> None:
        """Find the muscle drive and the arm; nothing in spasm or pulling."""

        ix = getattr(loop.plant, "patient_index", None)
        if ix is None:
            raise _CE("faults: a patient fault needs the patient's arm (patient.profile)")
        self.ix = ix
        self.plant = twin_plant(loop.plant, self.name)
        self.drive = next((s for s in loop.stages if isinstance(s, MuscleDrive)), None)
        self.Ts, self.dt, self.nstep = loop.Ts, loop.plant.timestep, loop.nstep
        self._in_fault = np.zeros(self.nsim, dtype=bool)
        period = self.drive.period if self.drive is not None else 0.001
        every = max(1, round(period / self.dt))
        self._subs = list(range(0, self.nstep, every))
        self._pulls = any(e["kind"] == "patient_pull" for evs in self.events for e in evs)
        if self._pulls:
            self._mono = np.array([0, 1, 2, 3])  # sf, se, ef, ee (twin.patient.MUSCLES)
            model = getattr(loop.plant, "model", None)
            if model is None:
                model = loop.plant.models[0]  # type: ignore[attr-defined]
            self._model = model
            F0 = np.asarray(self.plant.muscle_peak_force(), dtype=float).reshape(self.nsim, 6)
            self._F0 = F0[:, self._mono]
            self._heading = np.array([float(c.patient.heading) for c in self._configs(loop)])

    @staticmethod
    def _configs(loop: LoopView) -> list[Any]:
        plant = loop.plant
        return list(plant.configs)  # type: ignore[attr-defined]

    def _spasm(self, t: float) -> NDArray[np.float64]:
        """Per twin and muscle, the spasm's excitation floor at ``t`` (0: none)."""
        out = np.zeros((self.nsim, 6))
        for i, evs in enumerate(self.events):
            for ev in evs:
                if ev["kind"] == "patient_spasm" and FaultInjector._active(ev, t):
                    mask = np.array(SPASM_MUSCLES[ev["muscles"]])
                    out[i] = np.maximum(out[i], np.where(mask, ev["level"], 0.0))
        return out

    def pull_force(self, t: float, q_arm: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per twin, the pulls' hand force on the handle at ``t`` (N, base frame xy), from the
        arm angles ``q_arm`` (nsim, 2) rad (the direction toward the body moves with the arm)."""

        f = np.zeros((self.nsim, 2))
        for i, evs in enumerate(self.events):
            for ev in evs:
                if ev["kind"] != "patient_pull":
                    continue
                s = pull_profile(ev, t)
                if s == 0.0:
                    continue
                name = ev["direction"]
                if name in ("toward_body", "away_from_body"):
                    r = hand_position(q_arm[i, 0], q_arm[i, 1], (0.0, 0.0), self._heading[i])
                    d = -r / np.linalg.norm(r)
                    d = d if name == "toward_body" else -d
                else:
                    d = np.zeros(2)
                    d["xy".index(name[1])] = 1.0 if name[0] == "+" else -1.0
                f[i] += ev["force"] * s * d
        return f

    def _pull(self, t: float) -> NDArray[np.float64]:
        """Per twin and muscle, the pulls' excitations at ``t`` (module docstring)."""

        out = np.zeros((self.nsim, 6))
        if not self._pulls:
            return out
        q = np.asarray(self.plant.patient_state()["q"], dtype=float).reshape(self.nsim, 2)
        f = self.pull_force(t, q)
        on = np.flatnonzero(np.any(f != 0.0, axis=1))
        if not len(on):
            return out
        J = hand_jacobian(q[on, 0], q[on, 1], self._heading[on])
        tau = np.einsum("nji,nj->ni", J, f[on])  # J^T f: (shoulder, elbow)
        length = self.ix.tendon_length(q[on])[:, self._mono]  # spatial tendons (twin.patient)
        FL = _force_length(self._model, self.ix.muscles[self._mono], length)
        # each mono-articular muscle's moment arm about its own joint at this posture (m)
        r = np.abs(self.ix.moment_arms(q[on])[:, self._mono, [0, 0, 1, 1]])
        need = np.stack(
            [
                np.maximum(tau[:, 0], 0),
                np.maximum(-tau[:, 0], 0),
                np.maximum(tau[:, 1], 0),
                np.maximum(-tau[:, 1], 0),
            ],
            axis=-1,
        )
        out[np.ix_(on, self._mono)] = need / (self._F0[on] * r * FL)
        return out

    def _live(self, k: int) -> tuple[bool, bool]:
        """Whether a spasm / a pull of some twin acts during tick ``k``."""
        tk = k * self.Ts
        spasm = pull = False
        for evs in self.events:
            for ev in evs:
                if ev["start"] < tk + self.Ts - 1e-9 and (
                    ev["duration"] is None or ev["start"] + ev["duration"] > tk + 1e-9
                ):
                    spasm |= ev["kind"] == "patient_spasm"
                    pull |= ev["kind"] == "patient_pull"
        return spasm, pull

    def interrupts(self, k: int, nstep: int) -> list[int]:
        """The events' edges; the drive's instants while a spasm may act (the drive would
        overwrite it there); every drive period while a pull acts."""
        tk = k * self.Ts
        marks: set[int] = set()
        for evs in self.events:
            for ev in evs:
                edges = [ev["start"]] + (
                    [] if ev["duration"] is None else [ev["start"] + ev["duration"]]
                )
                for edge in edges:
                    j = math.ceil((edge - tk) / self.dt - 1e-9)
                    if 0 <= j < nstep:
                        marks.add(j)
        spasm, pull = self._live(k)
        if spasm and self.drive is not None:
            marks.update(self.drive.interrupts(k, nstep))
        if pull:
            marks.update(self._subs)
        return sorted(marks)

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """Excitations = clip(max(the drive's + the pull's, the spasm's floor), 0, 1) for the
        twins with a patient fault now (and once more when one ends: the drive's again)."""
        t = k * self.Ts + j * self.dt
        level = self._spasm(t)
        pull = self._pull(t)
        now = (level.max(axis=1) > 0) | (pull.max(axis=1) > 0)
        if not (now.any() or self._in_fault.any()):
            return
        base = np.zeros((self.nsim, 6))
        if self.drive is not None:
            base[:] = np.asarray(self.drive.last_excitation, dtype=float).reshape(self.nsim, 6)
        e = np.minimum(np.maximum(base + pull, level), 1.0)
        self._in_fault = now
        plant.apply_muscles(e)  # type: ignore[attr-defined]

    def meta(self) -> dict[str, Any]:
        """The patient's fault events (per twin)."""
        return {"events": [list(e) for e in self.events]}


#: :class:`PatientFaults` under its spasm-only name (the same stage; pulls included).
PatientSpasm = PatientFaults


def patient_fault_stages(events: Sequence[Sequence[Mapping[str, Any]]]) -> list[TickStage]:
    """``[PatientFaults]`` if any twin has a ``patient_spasm`` or ``patient_pull`` event (a stage
    after the muscle drive)."""
    if any(FAULT_KINDS[e["kind"]].layer == "patient" for evs in events for e in evs):
        return [PatientFaults(events)]
    return []
