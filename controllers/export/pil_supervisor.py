"""Processor in the loop for the exported supervisor: its firmware on the emulated target.

:class:`PILSupervisor` has the host library's interface (:class:`controllers.export.sil_supervisor.
SupervisorLibrary`: ``init``, ``command``, ``instant``, ``counts``), so a recording replays through
it as through the SIL (:func:`controllers.export.sil_supervisor.replay`), and it runs the
firmware of ``rehabtwin export --supervisor --target atmega2560|cortex-m4f`` in one emulator
process exactly as :class:`controllers.export.pil.PILController` runs a controller's (simavr
with exact cycles at the firmware's ``GPIOR0`` markers; QEMU ``-icount`` instructions times
:data:`controllers.export.pil.M4F_CPI`).  The cycles of every call are recorded, the tick's
``command`` and the ``instant`` apart (:meth:`PILSupervisor.statistics`).
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.export.common import ExportError
from controllers.export.pil import M4F_CPI, M4F_CPI_RANGE, QEMU_SHIFT, PILController
from controllers.export.pil import read_pil_manifest as _read_pil_manifest
from controllers.export.sil import read_manifest
from controllers.export.sil_supervisor import CODES, instant_inputs, own_counts
from controllers.export.targets import require

__all__ = ["PILSupervisor", "read_supervisor_pil_manifest"]


def read_supervisor_pil_manifest(directory: str | Path) -> dict[str, Any]:
    """The manifest of a supervisor export built for a microcontroller, its files checked.

    Raises
    ------
    ExportError
        No export there, a controller's export, one for the host (no firmware), one whose C
        files or firmware differ from what was exported (edited by hand).
    """
    d = Path(directory)
    m = read_manifest(d)
    if m.get("kind") != "supervisor":
        raise ExportError(
            f"pil: {str(d)!r} holds the controller {m.get('controller')!r}, not a supervisor "
            "export; write one with `rehabtwin export --supervisor --target TARGET --out DIR`"
        )
    if m.get("target", "host") == "host":
        raise ExportError(
            f"pil: {str(d)!r} holds a supervisor exported for the host, with no firmware; "
            f"re-export with `rehabtwin export --supervisor --target atmega2560|cortex-m4f "
            f"--out {d}`"
        )
    return _read_pil_manifest(d)


class PILSupervisor(PILController):
    """The supervisor's firmware on its emulated target (module docstring).

    Parameters
    ----------
    directory : path
        A supervisor export built for a target.
    """

    def __init__(self, directory: str | Path) -> None:  # pylint: disable=super-init-not-called
        self.directory = Path(directory)
        self.manifest = m = read_supervisor_pil_manifest(self.directory)
        self.target = str(m["target"])
        self._t = require(self.target, pil=True)
        self.Ts = float(m["Ts"])
        self.joint_names = tuple(str(n) for n in m["joint_names"])
        self.n_joints = nj = len(self.joint_names)
        self.counts_per_rev = int(m["counts_per_rev"])
        self._res = 2.0 * np.pi / self.counts_per_rev
        self.own_counts_per_rev = float(m["supervisor"].get("own_encoder_counts", 0))
        self._fixed = False
        self.reference = None
        self._reply = 1 + 4 * nj + 4 + len(CODES) + 2  # the firmware's 'T' frame
        self._proc = None
        self.insn_per_count: float | None = None
        self.cycles: list[float] = []
        self.instructions: list[float] = []
        self.command_cycles: list[float] = []
        self.stack_high_water = 0
        self.faults = 0
        self.wall_s = 0.0
        self._preview = None

    def own_counts(self, y: NDArray[np.float64] | None) -> NDArray[np.int32]:
        """Its own encoder's counts of its angles (rad); zeros without one (as the host
        library's :meth:`~controllers.export.sil_supervisor.SupervisorLibrary.own_counts`)."""
        return own_counts(y, self.own_counts_per_rev, self.n_joints)

    def init(self, now: int) -> None:
        """``rehab_supervisor_init`` at timestamp ``now`` (us); the records restart."""
        if self._proc is None:
            self._start()
        self.cycles, self.instructions, self.command_cycles = [], [], []
        self.stack_high_water, self.faults, self.wall_s = 0, 0, 0.0
        self._write(b"I" + struct.pack("<I", now % 2**32))
        n = 1 + (8 if self.target == "atmega2560" else 0)
        if self._read(n)[:1] != b"I":
            raise ExportError("pil: the supervisor firmware did not restart")

    def _call(self, frame: bytes) -> tuple[bytes, float]:
        t0 = time.perf_counter()
        self._write(frame)
        tail = 8 if self.target == "atmega2560" else 4
        out = self._read(self._reply + tail)
        self.wall_s += time.perf_counter() - t0
        if out[:1] != b"T":
            raise ExportError("pil: the supervisor firmware's reply is out of step")
        hw = struct.unpack("<H", out[self._reply - 2 : self._reply])[0]
        self.stack_high_water = max(self.stack_high_water, hw)
        if self.target == "atmega2560":
            cycles = float(struct.unpack("<Q", out[self._reply :])[0])
        else:
            assert self.insn_per_count is not None
            cycles = struct.unpack("<I", out[self._reply :])[0] * self.insn_per_count * M4F_CPI
        return out, cycles

    def command(self, now: int, beat: bool, u: NDArray[np.float64]) -> NDArray[np.float32]:
        """``rehab_supervisor_command`` on the target: the command let through (counts)."""
        u32 = np.asarray(u, dtype="<f4").reshape(self.n_joints)
        out, cycles = self._call(
            b"SK" + struct.pack("<IB", now % 2**32, int(bool(beat))) + u32.tobytes()
        )
        self.command_cycles.append(cycles)
        return np.frombuffer(out[1 : 1 + 4 * self.n_joints], "<f4").copy()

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
        """``rehab_supervisor_instant`` on the target (as the host library's)."""
        nj = self.n_joints
        arrays = instant_inputs(nj, enc, current, bus, q_ref, q_cmd, force, enc_own)
        frame = (
            b"SV"
            + struct.pack("<I", now % 2**32)
            + b"".join(a.tobytes() for a in arrays)
            + bytes([int(force is not None)])
        )
        out, cycles = self._call(frame)
        self.cycles.append(cycles)
        if self.target == "cortex-m4f":
            self.instructions.append(cycles / M4F_CPI)
        o = 1 + 4 * nj
        res: dict[str, Any] = {"u": np.frombuffer(out[1:o], "<f4").copy()}
        res["trip_us"] = int(struct.unpack("<I", out[o : o + 4])[0])
        res |= {name: int(out[o + 4 + i]) for i, name in enumerate(CODES)}
        self.faults += int(res["fault"] != 0)
        return res

    def statistics(self) -> dict[str, Any]:
        """Cycles per instant and per tick's command (median / max), their time at the target's
        clock and their share of the period they run in (the supervisor's period for the
        instant; Ts for the command), the stack high-water mark, the wall time."""
        c = np.asarray(self.cycles, dtype=float)
        k = np.asarray(self.command_cycles, dtype=float)
        if c.size == 0:
            return {"target": self.target, "instants": 0}
        clock = float(self._t.clock_hz)
        period = float(self.manifest["constants"]["PERIOD"])
        out: dict[str, Any] = {
            "target": self.target,
            "emulator": "simavr"
            if self.target == "atmega2560"
            else f"qemu -icount shift={QEMU_SHIFT}",
            "instants": int(c.size),
            "clock_hz": clock,
            "period_s": period,
            "cycles_median": float(np.median(c)),
            "cycles_max": float(np.max(c)),
            "time_median_s": float(np.median(c)) / clock,
            "time_max_s": float(np.max(c)) / clock,
            "share_of_period_max": float(np.max(c)) / clock / period,
            "command_cycles_median": float(np.median(k)) if k.size else None,
            "command_cycles_max": float(np.max(k)) if k.size else None,
            "stack_high_water_bytes": int(self.stack_high_water),
            "fault_instants": int(self.faults),
            "emulator_wall_s": self.wall_s,
            "cycles_exact": self.target == "atmega2560",
        }
        if self.target == "cortex-m4f":
            out["cpi_assumed"] = M4F_CPI
            out["share_of_period_max_at_cpi_top"] = (
                float(np.max(c)) / M4F_CPI * M4F_CPI_RANGE[1] / clock / period
            )
        return out
