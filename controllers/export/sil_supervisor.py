"""Software in the loop for the exported supervisor: the compiled C unit beside (or instead of)
the Python one.

* :class:`SupervisorLibrary`: the export built on the host (the controllers' SIL build and cache,
  :func:`controllers.export.sil.build_library`) and called through :mod:`ctypes`.
* :class:`RecordingSupervisor`: the Python supervisor (:class:`twin.supervisor.Supervisor`)
  recording, per tick and per instant, what it read and what it decided: the event list
  :func:`replay` feeds to the C unit (open loop: the same inputs, the outputs compared).
* :class:`CSupervisor`: the C unit as the twin's supervisor stage (closed loop): it reads the
  plant as the Python supervisor does (the same faulty encoder, its own current sensing with the
  same seeded offset and noise, the bus, the grip sensor) and acts through the same drive calls.

Times go to the unit as microseconds, ``round(t * 1e6)`` modulo 2^32; encoder angles as counts,
``round(theta / (2 pi / cpr))`` (the twin's encoder reports whole counts).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.export.common import ExportError
from controllers.export.sil import build_library, read_manifest
from twin.plant import DRIVE_NORMAL
from twin.supervisor import SAFE, Supervisor

__all__ = ["CSupervisor", "Event", "RecordingSupervisor", "SupervisorLibrary", "replay"]

_SHIM = """\
#include "rehab_supervisor.h"
#include <stddef.h>
#include <stdint.h>

size_t sv_state_size(void) { return sizeof(rehab_supervisor_state); }
int sv_n_joints(void) { return REHAB_SUPERVISOR_NJ; }
uint32_t sv_faults(const void *s) { return ((const rehab_supervisor_state *)s)->faults; }
void sv_init(void *s, uint32_t now) { rehab_supervisor_init((rehab_supervisor_state *)s, now); }
void sv_command(void *s, uint32_t now, uint8_t beat, const float *u, float *u_out)
{
    rehab_supervisor_command((rehab_supervisor_state *)s, now, beat, u, u_out);
}
/* codes: state, reason, cause, drive, drive_changed, override, fault */
void sv_instant(void *s, uint32_t now, const int32_t *enc, const int32_t *enc_own,
                const float *cur, const float *bus, const float *qref, const float *qcmd,
                const float *force, uint8_t force_valid, float *u_out, uint8_t *codes,
                uint32_t *trip_us)
{
    rehab_supervisor_inputs in;
    rehab_supervisor_output out;
    int j;
    for (j = 0; j < REHAB_SUPERVISOR_NJ; ++j) {
        in.enc[j] = enc[j];
        in.enc_own[j] = enc_own[j];
        in.current[j] = cur[j];
        in.bus[j] = bus[j];
        in.q_ref[j] = qref[j];
        in.q_cmd[j] = qcmd[j];
    }
    in.force[0] = force[0];
    in.force[1] = force[1];
    in.force_valid = force_valid;
    rehab_supervisor_instant((rehab_supervisor_state *)s, now, &in, &out);
    for (j = 0; j < REHAB_SUPERVISOR_NJ; ++j) {
        u_out[j] = out.u[j];
    }
    codes[0] = out.state;
    codes[1] = out.reason;
    codes[2] = out.cause;
    codes[3] = out.drive;
    codes[4] = out.drive_changed;
    codes[5] = out.override;
    codes[6] = out.fault;
    *trip_us = out.trip_us;
}
"""

#: The instant's output codes, in the shim's order.
CODES: tuple[str, ...] = ("state", "reason", "cause", "drive", "drive_changed", "override", "fault")


def now_us(t: float) -> int:
    """The unit's timestamp of twin time ``t`` (s): whole microseconds modulo 2^32."""
    return round(t * 1e6) % 2**32


class SupervisorLibrary:
    """The exported supervisor compiled on the host, one C state.

    Parameters
    ----------
    directory : path
        A supervisor export (``rehabtwin export --supervisor``).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        if self.manifest.get("kind") != "supervisor":
            raise ExportError(
                f"sil: {str(self.directory)!r} holds the controller "
                f"{self.manifest.get('controller')!r}, not a supervisor export; write one with "
                "`rehabtwin export --supervisor --out DIR`"
            )
        self.n_joints = len(self.manifest["joint_names"])
        self.counts_per_rev = int(self.manifest["counts_per_rev"])
        #: Its own encoder's counts per revolution (0: none, the unit reads the controller's)
        self.own_counts_per_rev = float(self.manifest["supervisor"].get("own_encoder_counts", 0))
        self.library = build_library(self.directory, shim=_SHIM)
        lib = ctypes.CDLL(str(self.library))
        p, u8, u32 = ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32
        lib.sv_state_size.restype = ctypes.c_size_t
        lib.sv_faults.restype = u32
        lib.sv_faults.argtypes = [p]
        lib.sv_init.argtypes = [p, u32]
        lib.sv_command.argtypes = [p, u32, u8, p, p]
        lib.sv_instant.argtypes = [p, u32, p, p, p, p, p, p, p, u8, p, p, p]
        if lib.sv_n_joints() != self.n_joints:
            raise ExportError("sil: the library's joint count differs from the manifest's")
        self._lib = lib
        self._state = ctypes.create_string_buffer(int(lib.sv_state_size()))
        self.init(0)

    def init(self, now: int) -> None:
        """``rehab_supervisor_init`` at timestamp ``now`` (us)."""
        self._lib.sv_init(ctypes.addressof(self._state), now % 2**32)

    @property
    def faults(self) -> int:
        """Instants with an input fault."""
        return int(self._lib.sv_faults(ctypes.addressof(self._state)))

    def counts(self, y: NDArray[np.float64]) -> NDArray[np.int32]:
        """Encoder counts of measured angles (rad); not finite or beyond int32: INT32_MAX (the
        unit refuses it with its encoder fault)."""
        return to_counts(y, self.counts_per_rev)

    def own_counts(self, y: NDArray[np.float64] | None) -> NDArray[np.int32]:
        """Its own encoder's counts of its angles (rad); zeros without one (``y`` None)."""
        return own_counts(y, self.own_counts_per_rev, self.n_joints)

    def command(self, now: int, beat: bool, u: NDArray[np.float64]) -> NDArray[np.float32]:
        """``rehab_supervisor_command``: the command let through (counts)."""
        u_in = np.ascontiguousarray(np.asarray(u, dtype=np.float32).reshape(self.n_joints))
        out = np.zeros(self.n_joints, dtype=np.float32)
        self._lib.sv_command(
            ctypes.addressof(self._state),
            now % 2**32,
            int(bool(beat)),
            u_in.ctypes.data,
            out.ctypes.data,
        )
        return out

    def instant(
        self,
        now: int,
        *,
        enc: NDArray[np.int32],
        current: NDArray[np.float64],
        bus: NDArray[np.float64],
        q_ref: NDArray[np.float64],
        q_cmd: NDArray[np.float64],
        force: NDArray[np.float64] | None,
        enc_own: NDArray[np.int32] | None = None,
    ) -> dict[str, Any]:
        """``rehab_supervisor_instant``: ``{"u", "trip_us", *CODES}`` (``enc_own``: its own
        encoder's counts, zeros when None)."""
        nj = self.n_joints
        e, eo, cur, vb, qr, qc, fv = instant_inputs(
            nj, enc, current, bus, q_ref, q_cmd, force, enc_own
        )
        u = np.zeros(nj, dtype=np.float32)
        codes = np.zeros(len(CODES), dtype=np.uint8)
        trip = ctypes.c_uint32(0)
        self._lib.sv_instant(
            ctypes.addressof(self._state),
            now % 2**32,
            e.ctypes.data,
            eo.ctypes.data,
            cur.ctypes.data,
            vb.ctypes.data,
            qr.ctypes.data,
            qc.ctypes.data,
            fv.ctypes.data,
            int(force is not None),
            u.ctypes.data,
            codes.ctypes.data,
            ctypes.byref(trip),
        )
        out: dict[str, Any] = {name: int(v) for name, v in zip(CODES, codes, strict=True)}
        out["u"] = u
        out["trip_us"] = int(trip.value)
        return out


#: One float32 input array of an instant.
F32 = NDArray[np.float32]
#: One int32 input array of an instant.
I32 = NDArray[np.int32]


def to_counts(y: ArrayLike, counts_per_rev: float) -> NDArray[np.int32]:
    """Encoder counts of angles ``y`` (rad) at ``counts_per_rev``; not finite or beyond int32:
    INT32_MAX (the unit refuses it with its encoder fault)."""
    c = np.rint(np.asarray(y, dtype=float) / (2.0 * np.pi / counts_per_rev))
    big = float(np.iinfo(np.int32).max)
    return np.where(np.isfinite(c) & (np.abs(c) <= big), c, big).astype(np.int32)


def own_counts(y: ArrayLike | None, counts_per_rev: float, n_joints: int) -> NDArray[np.int32]:
    """The supervisor's own encoder's counts of its angles ``y`` (rad) at ``counts_per_rev``;
    zeros when it has none (``y`` None; the unit then does not read them).

    Raises
    ------
    ExportError
        Angles of an own encoder for a unit exported without one, or the reverse.
    """
    if (y is None) != (counts_per_rev <= 0):
        have = "has no" if counts_per_rev <= 0 else "has"
        raise ExportError(
            f"the supervisor unit {have} own encoder (own_encoder_counts = {counts_per_rev:g}) "
            f"and was given {'no ' if y is None else ''}own-encoder angles; re-export it with the "
            "run's supervisor settings"
        )
    if y is None:
        return np.zeros(n_joints, dtype=np.int32)
    return to_counts(y, counts_per_rev)


def instant_inputs(
    n_joints: int,
    enc: ArrayLike,
    current: ArrayLike,
    bus: ArrayLike,
    q_ref: ArrayLike,
    q_cmd: ArrayLike,
    force: ArrayLike | None,
    enc_own: ArrayLike | None = None,
) -> tuple[I32, I32, F32, F32, F32, F32, F32]:
    """An instant's inputs as ``rehab_supervisor_instant`` takes them, host or target.

    Returns contiguous little-endian arrays: the encoder counts and its own encoder's (int32,
    one per joint; zeros without one), then
    current (A), bus voltage (V), reference and commanded angles (rad), one float32 per joint,
    and the grip force (N, two float32; zeros when the spec has no force sensor).
    """
    nj = n_joints

    def f32(a: ArrayLike, n: int = nj) -> NDArray[np.float32]:
        return np.ascontiguousarray(np.asarray(a, dtype="<f4").reshape(n))

    e = np.ascontiguousarray(np.asarray(enc, dtype="<i4").reshape(nj))
    own = np.zeros(nj) if enc_own is None else enc_own
    eo = np.ascontiguousarray(np.asarray(own, dtype="<i4").reshape(nj))
    fv = f32(np.zeros(2) if force is None else force, 2)
    return e, eo, f32(current), f32(bus), f32(q_ref), f32(q_cmd), fv


@dataclass
class Event:
    """One supervisor call of a run: a tick's command (``kind="tick"``) or an instant.

    ``inputs`` what the supervisor read, ``outputs`` what the Python supervisor decided."""

    kind: str
    t: float
    inputs: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)


class _PlantProbe:
    """A plant seen through the supervisor's eyes: its reads recorded, its writes counted."""

    def __init__(self, plant: Any) -> None:
        self._plant = plant
        self.reads: dict[str, Any] = {}
        self.applied: list[NDArray[np.float64]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def measure(self) -> Any:
        y = self._plant.measure()
        self.reads["measure"] = np.array(y, dtype=float)
        return y

    def drive_signals(self) -> Any:
        sig = self._plant.drive_signals()
        self.reads["bus"] = np.array(sig["supply_voltage"], dtype=float)
        return sig

    def interaction_force_sensor(self) -> Any:
        f = self._plant.interaction_force_sensor()
        self.reads["force"] = np.array(f, dtype=float)
        return f

    def apply(self, pwm: Any) -> None:
        self.applied.append(np.array(pwm, dtype=float))
        self._plant.apply(pwm)


class RecordingSupervisor(Supervisor):
    """The Python supervisor, recording every call's inputs and decisions (:attr:`events`).

    One twin only (no batch)."""

    @classmethod
    def like(cls, sup: Supervisor) -> RecordingSupervisor:
        """A recording supervisor built as ``sup`` was (settings, calibration, sensor,
        heartbeat, seeds): to replace it in a run's stages."""
        return cls(
            sup.config,
            calibration=sup.cal,
            sensor=sup.sensor,
            heartbeat=sup.heartbeat_fn,
            seeds=sup.seeds,
        )

    def fused_instant(self) -> None:
        """None: the recording's instants run the Python way, every call recorded (a compiled
        instant, :mod:`twin.fused`, would skip :meth:`on_interrupt`)."""
        return None

    def reset(self, loop: Any) -> None:
        super().reset(loop)
        if self.nsim != 1:
            raise ExportError("the supervisor's recording runs one twin, not a batch")
        self.events: list[Event] = []
        self._sensed: NDArray[np.float64] | None = None
        read = self.current_sensing.read

        def reading(i: NDArray[np.float64]) -> NDArray[np.float64]:
            out = read(i)
            self._current = np.array(out, dtype=float).reshape(-1)
            return out

        self.current_sensing.read = reading  # type: ignore[method-assign]
        if self.sensor is not None:
            sensor = self.sensor

            def sensing(t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
                out = sensor(t, y)
                self._sensed = np.array(out, dtype=float).reshape(-1)
                return out

            self._sensor_fn = sensing
        if not hasattr(self, "_heartbeat0"):
            self._heartbeat0 = self.heartbeat_fn
        beat = self._heartbeat0

        def beating(k: int) -> NDArray[np.bool_]:
            b = np.ones(1, dtype=bool) if beat is None else np.asarray(beat(k), dtype=bool)
            self._beat = bool(np.asarray(b).reshape(-1)[0])
            return b

        self.heartbeat_fn = beating

    def command(self, k: int, t: float, y: Any, u: Any) -> Any:
        u_in = np.array(u, dtype=float).reshape(-1)
        out = super().command(k, t, y, u)
        self.events.append(
            Event(
                "tick",
                t,
                {"beat": self._beat, "u": u_in},
                {"u": np.array(out, dtype=float).reshape(-1)},
            )
        )
        return out

    def on_interrupt(self, k: int, j: int, plant: Any) -> None:
        probe = _PlantProbe(plant)
        saved = self.sensor
        if saved is not None:
            self.sensor = self._sensor_fn
        self._sensed = None
        try:
            changed_calls = [0]
            push = self.drive.push

            def pushing(p: Any) -> None:
                changed_calls[0] += 1
                push(p)

            self.drive.push = pushing  # type: ignore[method-assign, assignment]
            try:
                super().on_interrupt(k, j, probe)
            finally:
                self.drive.push = push  # type: ignore[method-assign]
        finally:
            self.sensor = saved
        # the controller's encoder as the supervisor read it, and its own (what the checks read)
        y = probe.reads["measure"].reshape(-1) if self._sensed is None else self._sensed
        y_own = None
        if self.own_encoder is not None and self._y is not None:
            y_own = np.array(self._y, dtype=float).reshape(-1)
        q_path = np.asarray(self.loop.q_ref[k], dtype=float).reshape(-1)
        q_cmd = q_path if self.q_cmd is None else np.asarray(self.q_cmd).reshape(-1)
        force = probe.reads.get("force")
        self.events.append(
            Event(
                "instant",
                k * self.Ts + j * self.dt,
                {
                    "y": y,
                    "y_own": y_own,
                    "current": self._current,
                    "bus": probe.reads["bus"].reshape(-1),
                    "q_ref": q_path,
                    "q_cmd": q_cmd,
                    "force": None if force is None else force.reshape(-1),
                },
                {
                    "state": int(self.state[0]),
                    "reason": int(self.reason[0]),
                    "cause": int(self.cause[0]),
                    "trip_t": float(self.trip_t[0]),
                    "u": np.array(self.u[0], dtype=float),
                    "override": bool(probe.applied),
                    "drive": int(self.drive.sup_mode.reshape(-1)[0]),
                    "drive_changed": changed_calls[0] > 0,
                },
            )
        )


def replay(events: Sequence[Event], lib: Any) -> list[dict[str, Any]]:
    """Feed a recording's inputs to the C unit (initialised at t = 0): per event its outputs
    (``tick``: ``{"u"}``; ``instant``: :meth:`SupervisorLibrary.instant`'s).  ``lib``: a
    :class:`SupervisorLibrary` or anything with its ``init`` / ``command`` / ``instant`` /
    ``counts`` (the target's firmware, :class:`controllers.export.pil_supervisor.PILSupervisor`)."""
    lib.init(0)
    out: list[dict[str, Any]] = []
    for ev in events:
        now = now_us(ev.t)
        if ev.kind == "tick":
            out.append({"u": lib.command(now, ev.inputs["beat"], ev.inputs["u"])})
        else:
            i = ev.inputs
            out.append(
                lib.instant(
                    now,
                    enc=lib.counts(i["y"]),
                    current=i["current"],
                    bus=i["bus"],
                    q_ref=i["q_ref"],
                    q_cmd=i["q_cmd"],
                    force=i["force"],
                    enc_own=lib.own_counts(i.get("y_own")),
                )
            )
    return out


class CSupervisor(Supervisor):
    """The exported C supervisor as the twin's supervisor stage (module docstring).

    Built like :class:`twin.supervisor.Supervisor` (its settings, calibration, sensor and
    heartbeat hooks, seeds: its current sensing is the Python one's, the same seeded offset and
    noise) plus the export ``directory``; the decisions are the C unit's.  One twin only.
    Readouts: state, reason, trip time and cause from the unit; ``supervisor_worst`` stays 0
    (the unit computes no margins).
    """

    def __init__(self, config: Any, *, directory: str | Path, **kw: Any) -> None:
        super().__init__(config, **kw)
        self.lib = SupervisorLibrary(directory)

    def reset(self, loop: Any) -> None:
        super().reset(loop)
        if self.nsim != 1:
            raise ExportError("the C supervisor runs one twin, not a batch")
        names = tuple(self.manifest_joints())
        if names != tuple(self.names):
            raise ExportError(
                f"sil: the supervisor in {str(self.lib.directory)!r} watches joints "
                f"{list(names)}, the plant has {list(self.names)}"
            )
        if abs(float(self.lib.manifest["Ts"]) - self.Ts) > 1e-9 * self.Ts:
            raise ExportError(
                f"sil: the supervisor in {str(self.lib.directory)!r} was exported for Ts = "
                f"{self.lib.manifest['Ts']:g} s, the run has Ts = {self.Ts:g} s; re-export"
            )
        self.lib.init(0)

    def manifest_joints(self) -> Sequence[str]:
        """The joints the export watches."""
        return [str(n) for n in self.lib.manifest["joint_names"]]

    def command(self, k: int, t: float, y: Any, u: Any) -> Any:
        self.k = k
        if self.heartbeat_fn is not None:
            beat = bool(np.asarray(self.heartbeat_fn(k), dtype=bool).reshape(-1)[0])
        else:
            beat = True
        u2 = self.lib.command(now_us(t), beat, np.asarray(u, dtype=float).reshape(-1))
        self.u = u2.astype(float)[None, :]
        return self._out(self.u)

    def on_interrupt(self, k: int, j: int, plant: Any) -> None:
        t = k * self.Ts + j * self.dt
        y = plant.measure()
        if self.sensor is not None:
            y = self.sensor(t, y)
        sig = plant.drive_signals()
        i = self.current_sensing.read(self._2d(sig["current"]))
        bus = self._2d(sig["supply_voltage"])
        force = None
        if self.has_force and self._ab is not None:
            force = self._2d(plant.interaction_force_sensor())[0]
        y_own = None
        if self.own_encoder is not None:  # its own encoder, read as the Python supervisor does
            q_true = plant.joint_state()[0]
            y_own = (self.own_encoder.read(self._2d(q_true)) * self.enc_dir)[0]
        q_path = np.asarray(self.loop.q_ref[k], dtype=float)
        q_cmd = q_path if self.q_cmd is None else np.asarray(self.q_cmd).reshape(-1)
        out = self.lib.instant(
            now_us(t),
            enc=self.lib.counts(self._2d(y)[0]),
            current=i[0],
            bus=bus[0],
            q_ref=q_path,
            q_cmd=q_cmd,
            force=force,
            enc_own=self.lib.own_counts(y_own),
        )
        if out["reason"] and not self.reason[0]:
            self.trip_t[0] = t
        self.state[0], self.reason[0], self.cause[0] = out["state"], out["reason"], out["cause"]
        self.u = out["u"].astype(float)[None, :]
        if out["override"]:
            plant.apply(self._out(self.u))
        if out["drive_changed"]:
            sup = self.drive.sup_mode.reshape(self.nsim, -1)
            sup[0] = out["drive"] if out["state"] == SAFE else DRIVE_NORMAL
            self.drive.sup_mode[:] = self._out(sup)
            self.drive.push(plant)
