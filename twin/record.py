"""Run records: arrays over control ticks plus metadata, saved to and loaded from NPZ.

Sample ``k`` of every channel refers to tick time ``t[k] = k * Ts``: states are the values measured
at ``t[k]`` and commands are the values computed at ``t[k]`` and held over ``[t[k], t[k] + Ts)``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import socket
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from twin.errors import RehabTwinError
from twin.patient import PATIENT_CHANNELS

#: Known channels, their units and meaning.  Per-joint channels have shape (n, n_joints).
CHANNELS: dict[str, str] = {
    "q_ref": "rad, reference joint angle",
    "q_meas": "rad, measured joint angle (encoder)",
    "q": "rad, true joint angle",
    "qd": "rad/s, true joint velocity",
    "pwm": "counts, PWM command after the controller (held over the tick)",
    "voltage": "V, motor terminal voltage from the driver",
    "current": "A, armature current",
    "temperature": "degC, winding temperature",
    "motor_torque": "N m, motor torque at the gearbox output",
    "coupling_torque": (
        "N m, torque beyond what the joint's own bench would need (d_jj qacc - actuator - "
        "passive, d_jj the coupled robot's diagonal inertia with its payload and counterweight, "
        "which the bench carries): the cross-coupling alone, -(d12 qacc_other + velocity "
        "products) (twin.metrics.coupling_parts); zero on the bench"
    ),
    "handle_xy": "m, handle position in the base frame",
    "handle_ref_xy": "m, reference handle position",
    "loop_gap": "m, distance between the two halves of the loop-closure pin",
    "saturated": "bool, PWM command at or beyond the driver full scale (|u| >= pwm_max)",
    "u_ctrl": "counts, the controller's own output at t[k], before the tick's stages (twin.stages)",
    "fault_active": (
        "bitmask per joint, the fault kinds active at t[k] on the joint: bit i is "
        "twin.faults.FAULT_KINDS' i-th kind (twin.faults.fault_bits)"
    ),
    "fault_peak_force": (
        "N, largest static-equivalent handle force |J^-T tau| at the physics substeps of "
        "(t[k-1], t[k]], from the first fault onset on (0 before; NaN without a handle)"
    ),
    "fault_peak_speed": (
        "m/s, largest true handle speed |J(q) qd| at the physics substeps of (t[k-1], t[k]], "
        "from the first fault onset on (0 before; NaN without a handle)"
    ),
    "fault_peak_robot_speed": (
        "m/s, largest true handle speed at the physics substeps of (t[k-1], t[k]] at which the "
        "motors deliver more than twin.safety.ROBOT_POWER_MIN W into the linkage (robot-driven "
        "motion), from the first fault onset on (0 before; NaN without a handle)"
    ),
    "fault_travel": (
        "m, true handle path length over the physics substeps of (t[k-1], t[k]], from the first "
        "fault onset on (0 before; NaN without a handle)"
    ),
    "fault_peak_hand_force": (
        "N, largest |interaction_force| (the grip's force sensor) at the physics substeps of "
        "(t[k-1], t[k]], from the first fault onset on (0 before; NaN without the patient's arm)"
    ),
    "supervisor_state": (
        "int, the safety supervisor at t[k]: 0 armed, 1 stopping (category 1 deceleration), "
        "2 stopped (driver off / windings shorted), 3 yielding (the cause-aware force-limited "
        "damped hold), latched (twin.supervisor)"
    ),
    "supervisor_reason": (
        "int, the check that tripped the supervisor (0 none; twin.supervisor.CHECKS' i-th is i + 1)"
    ),
    "supervisor_trip_t": "s, the supervisor's trip time (NaN while armed)",
    "supervisor_cause": "int, the cause the supervisor gave its trip (0 none; "
    "twin.supervision.cause.CAUSES' i-th is i + 1)",
    "supervisor_worst": "1, per check (twin.supervisor.CHECKS) the largest value / threshold "
    "so far while armed (the check's margin)",
    **PATIENT_CHANNELS,
}


class RecordError(RehabTwinError, ValueError):
    """A run record is malformed, or a file is not a run record."""


@dataclass
class RunRecord:
    """Time series of one closed-loop run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Tick times in s.
    channels : dict of str to ndarray
        Channel arrays, each with first dimension ``n``; names from :data:`CHANNELS`.
    meta : dict
        JSON-serialisable metadata (config, model hash, seed, versions, joint names, Ts).
    """

    t: NDArray[np.float64]
    channels: dict[str, NDArray[Any]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        for name, arr in self.channels.items():
            if name not in CHANNELS:
                raise RecordError(f"unknown channel {name!r}; valid channels: {sorted(CHANNELS)}")
            if len(arr) != len(self.t):
                raise RecordError(
                    f"channel {name!r} has {len(arr)} samples but t has {len(self.t)}"
                )

    def __getitem__(self, name: str) -> NDArray[Any]:
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(
                f"record has no channel {name!r}; it has {sorted(self.channels)}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.channels

    def __len__(self) -> int:
        return len(self.t)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the joints of the per-joint channels."""
        return tuple(self.meta.get("joint_names", ()))

    @property
    def Ts(self) -> float:
        """Control period in s."""
        return float(self.meta["Ts"])

    def truncated(self, n: int) -> RunRecord:
        """Return the first ``n`` samples (used for partial records of failed runs)."""
        return RunRecord(
            t=self.t[:n].copy(),
            channels={k: v[:n].copy() for k, v in self.channels.items()},
            meta=dict(self.meta),
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the record to ``path`` (NPZ) atomically and return the path.

        The file is written to a temporary name in the same folder and renamed, so a reader never
        sees a half-written file.
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise RecordError(f"run records are saved as .npz, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        arrays = {f"ch__{k}": v for k, v in self.channels.items()}
        arrays["t"] = self.t
        arrays["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        # numpy's stub lets ``**kwds`` name ``allow_pickle`` (a bool); ours are arrays
        np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RunRecord:
        """Load a record written by :meth:`save`.

        Raises
        ------
        RecordError
            If there is no file, or it is not a readable run record (not an NPZ archive, a
            damaged one, no ``t`` / ``meta``, metadata that is not JSON, channels of another
            length than ``t``): one line naming the file.
        """

        path = Path(path)
        if not path.is_file():
            raise RecordError(f"no run record at {str(path)!r}")
        with open(path, "rb") as fh:
            magic = fh.read(4)
        if magic != b"PK\x03\x04":  # every NPZ is a zip archive
            raise RecordError(
                f"{str(path)!r} is not a run record: not an NPZ archive (a record is written by "
                "rehabtwin ellipse / sweep --records / RunRecord.save)"
            )
        try:
            with np.load(path, allow_pickle=False) as z:
                if not hasattr(z, "files") or "t" not in z or "meta" not in z:
                    raise RecordError(f"{str(path)!r} is not a run record (needs 't' and 'meta')")
                channels = {k[4:]: z[k] for k in z.files if k.startswith("ch__")}
                t, meta = z["t"], json.loads(str(z["meta"]))
        except RecordError:
            raise
        except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            why = " ".join(str(exc).split())[:160] or type(exc).__name__
            raise RecordError(
                f"{str(path)!r} is not a readable run record (an NPZ written by rehabtwin): {why}"
            ) from None
        if not isinstance(meta, dict):
            raise RecordError(f"{str(path)!r} is not a run record (its meta is not a JSON object)")
        try:
            return cls(t=t, channels=channels, meta=meta)
        except RecordError as exc:
            raise RecordError(f"{str(path)!r}: {exc}") from None

    def require_finite(self, *names: str) -> None:
        """Refuse a record whose time base or channels ``names`` (those it has) hold NaN / inf.

        Raises
        ------
        RecordError
            Naming the channel and the first non-finite sample's time (s).
        """
        if not np.all(np.isfinite(self.t)):
            k = int(np.flatnonzero(~np.isfinite(self.t))[0])
            raise RecordError(f"the record's time base t is not finite at sample {k}")
        for name in names:
            if name not in self.channels:
                continue
            arr = np.asarray(self.channels[name], dtype=float).reshape(len(self.t), -1)
            bad = ~np.all(np.isfinite(arr), axis=1)
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise RecordError(
                    f"the record's channel {name!r} is not finite from t = {self.t[k]:.4g} s "
                    f"(sample {k}): the file is damaged or was not written by a run"
                )


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename
    (:func:`atomic_writer`)."""
    with atomic_writer(path) as fh:
        fh.write(data)


def usual_mode() -> int:
    """The mode ``open()`` gives a new file: 0666 less the process umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def usual_file_mode(path: str | os.PathLike[str]) -> None:
    """Give a file created through ``mkstemp`` (mode 0600) the usual mode (:func:`usual_mode`)."""
    os.chmod(path, usual_mode())


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


#: Called with the target path just before / just after :func:`atomic_writer` renames a new
#: file into place (``experiments.store`` keeps a folder's owned-files manifest through them;
#: a BEFORE hook may raise to refuse the write, which then leaves the target as it was).
BEFORE_REPLACE: list[Callable[[Path, Path], None]] = []  # (target, the temporary file)
AFTER_REPLACE: list[Callable[[Path], None]] = []


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through, atomically: the writes go to a temporary file
    beside it, renamed over ``path`` (after an fsync) when the ``with`` block ends; an exception
    in the block removes the temporary file and leaves ``path`` as it was.  A large file is
    written as it comes, never held whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, usual_mode())  # mkstemp creates 0600
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        for hook in BEFORE_REPLACE:
            hook(path, Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    for after in AFTER_REPLACE:
        after(path)


# ------------------------------------------------------------------------------ writer status
def _process_start(pid: int) -> str | None:
    """Start time of process ``pid`` in clock ticks since boot (``/proc/PID/stat`` field 22), so
    a recycled pid is told from the writer that had it; None where ``/proc`` does not say."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) is in parentheses and may hold spaces: split after it
    fields = stat.rsplit(")", 1)[-1].split()
    return fields[19] if len(fields) > 19 else None


def process_identity() -> dict[str, Any]:
    """``{"pid", "pid_start", "host"}`` of this process, written into a ``running`` status so a
    reader can tell a live writer from one that was killed (:func:`status_with_liveness`)."""

    pid = os.getpid()
    return {"pid": pid, "pid_start": _process_start(pid), "host": socket.gethostname()}


def writer_alive(status: dict[str, Any]) -> bool | None:
    """Whether the process that wrote a ``running`` status still runs: True / False, or None
    when the status does not say (no pid, or written on another host)."""

    pid = status.get("pid")
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return None
    if status.get("host") not in (None, socket.gethostname()):
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        pass
    start = status.get("pid_start")
    return not (start is not None and _process_start(pid) not in (None, start))


def status_with_liveness(status: dict[str, Any]) -> dict[str, Any]:
    """A status as it stands: a ``running`` status whose writer is gone (killed, e.g. SIGKILL,
    before it could write its final status) reads as ``interrupted``, with the reason."""
    if status.get("status") == "running" and writer_alive(status) is False:
        return dict(status) | {
            "status": "interrupted",
            "reason": f"the writer (pid {status.get('pid')}) ended without a final status "
            "(killed?); its finished work is kept",
        }
    return status


# ------------------------------------------------------------------------------ results rows
#: Keys every results row holds (``experiments.store``; the viewer reads the same rows).
ROW_KEYS: tuple[str, ...] = ("hash", "status")


@dataclass
class RowsFile:
    """The rows of a ``results.jsonl`` file, as :func:`read_rows` read them.

    Attributes
    ----------
    rows : list of dict
        Every row, in file order (a hash written twice appears twice: the later one is the
        re-run).
    tail : {"", "unterminated", "truncated"}
        The last line: ended by a newline (""), a complete row without its newline
        (``unterminated``, included in ``rows``), or cut short by a kill mid-write
        (``truncated``, ignored).
    tail_bytes : int
        Length of that last line in bytes (0 when ``tail`` is "").
    """

    rows: list[dict[str, Any]]
    tail: str = ""
    tail_bytes: int = 0


class RowsReader:
    """THE reader of a results-store rows file (one JSON object per line), a line at a time.

    Iterating yields ``(offset, row)``: the byte offset of each row's line and the row, in file
    order (a hash written twice appears twice: the later one is the re-run); one line is held
    at a time, whatever the size of the file.  After the iteration, :attr:`tail` and
    :attr:`tail_bytes` say how the file ended (as in :class:`RowsFile`).

    Only the last line may be damaged: a kill can cut the row being written, which is then
    ignored (the store cuts it off before its next append); any other line that is not a JSON
    object holding :data:`ROW_KEYS` is refused.

    Raises
    ------
    RecordError
        While iterating: a damaged line before the last, or a row without ``hash`` or
        ``status``; the message names the file and the line.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.tail = ""
        self.tail_bytes = 0

    def _check(self, n: int, row: Any) -> dict[str, Any]:
        if not isinstance(row, dict):
            raise RecordError(f"{self.path}: line {n} is not a results row (a JSON object)")
        missing = [k for k in ROW_KEYS if k not in row]
        if missing:
            raise RecordError(
                f"{self.path}: line {n} is not a results row (no {', '.join(missing)})"
            )
        return row

    def __iter__(self) -> Iterator[tuple[int, dict[str, Any]]]:
        self.tail, self.tail_bytes = "", 0
        offset = 0
        with open(self.path, "rb") as fh:
            for n, line in enumerate(fh, start=1):
                here, offset = offset, offset + len(line)
                if not line.endswith(b"\n"):  # the last piece, without its newline
                    if not line.strip():
                        return
                    try:
                        row = json.loads(line)
                    except (json.JSONDecodeError, UnicodeDecodeError):
                        self.tail, self.tail_bytes = "truncated", len(line)
                        return
                    self.tail, self.tail_bytes = "unterminated", len(line)
                    yield here, self._check(n, row)
                    return
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                    rest = fh.read()
                    if b"\n" not in rest and not rest.strip():  # the last line, cut short
                        self.tail, self.tail_bytes = "truncated", len(line)
                        return
                    raise RecordError(
                        f"{self.path}: line {n} is not a JSON row ({exc}); only the last line "
                        "may be truncated (by a kill): remove the damaged line or the file"
                    ) from None
                yield here, self._check(n, row)


def read_rows(path: str | os.PathLike[str]) -> RowsFile:
    """Every row of a results-store rows file, read by :class:`RowsReader` (the one reader).

    Raises
    ------
    RecordError
        A damaged line before the last, or a row without ``hash`` or ``status``; the message
        names the file and the line.
    """
    reader = RowsReader(path)
    rows = [row for _, row in reader]
    return RowsFile(rows, reader.tail, reader.tail_bytes)


def split_record(record: RunRecord, nsim: int) -> list[RunRecord]:
    """One record per twin from a batched record (channels with a simulation axis at 1; meta
    ``batch_index``, ``batch_size`` and the twin's ``plant_config``)."""
    out = []
    for i in range(nsim):
        channels = {}
        for name, arr in record.channels.items():
            batched = (
                arr.ndim >= 2 and arr.shape[1] == nsim and name not in ("q_ref", "handle_ref_xy")
            )
            channels[name] = arr[:, i].copy() if batched else arr.copy()
        meta: dict[str, Any] = dict(record.meta) | {"batch_index": i, "batch_size": nsim}
        if "plant_configs" in meta:
            meta["plant_config"] = meta.pop("plant_configs")[i]
        out.append(RunRecord(t=record.t.copy(), channels=channels, meta=meta))
    return out
