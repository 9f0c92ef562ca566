"""Processor in the loop: the exported controller on an emulated microcontroller.

:class:`PILController` runs the firmware of an export built for a target (``rehabtwin export
--target atmega2560|cortex-m4f``, :mod:`controllers.export.targets`) in one persistent emulator
process and hands it one tick per exchange, exactly the encoder counts and reference samples the
SIL controller (:mod:`controllers.export.sil`) forms:

* ``atmega2560``: simavr, driven as a library by a small host harness
  (``templates/simavr_harness.c``, built once with the system gcc and ``-lsimavr`` into the SIL
  cache); frames over USART0; the step's cycles are exact, read from simavr's cycle counter at
  the firmware's two writes to ``GPIOR0`` around the call (call and return included);
* ``cortex-m4f``: ``qemu-system-arm -M mps2-an386 -icount shift=QEMU_SHIFT -semihosting``; frames
  over semihosting stdin / stdout; SysTick (core clock) read before and after the step, turned
  into instructions with a calibration loop of known length run once at start
  (:data:`QEMU_SHIFT` 6: 64 ns of virtual time per instruction, so one SysTick count of the
  board's 25 MHz clock is 0.625 instruction and a step is resolved to the instruction; at
  shift 0 a count is 40 instructions).  QEMU is not cycle-accurate: cycles are instructions
  times :data:`M4F_CPI` (stated with its interval :data:`M4F_CPI_RANGE`), and the fit is
  judged at the interval's top.

Per tick the cycles are recorded (:attr:`PILController.cycles`); :meth:`statistics` gives the
median / max, the time at the target's clock and its share of Ts, the firmware's stack
high-water mark (painted stack) and the emulator's wall time per simulated second.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import struct
import subprocess
import tempfile
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.export.common import ExportError, check_fit
from controllers.export.sil import cache_dir, read_manifest
from controllers.export.targets import TARGETS, require

__all__ = [
    "M4F_CPI",
    "M4F_CPI_RANGE",
    "QEMU_SHIFT",
    "PILController",
    "read_pil_manifest",
]

#: Cortex-M4F cycles per instruction assumed on the QEMU instruction counts: most integer and
#: single-precision FPU instructions issue in 1 cycle (VADD/VMUL/VFMA.F32, ALU), loads take 2
#: (1 when pipelined back to back), taken branches 2-4 (pipeline refill), VDIV.F32 14; with no
#: flash wait states that makes 1.0-1.5 on float code, and flash wait states on a real part
#: push it up (an accelerator hides most of them).  The central value and the interval used
#: to judge the fit (at its top, 2.0) are kept here, in one place.
M4F_CPI: float = 1.3
M4F_CPI_RANGE: tuple[float, float] = (1.0, 2.0)
#: QEMU's ``-icount shift``: 2^shift ns of virtual time per instruction.
QEMU_SHIFT: int = 6
#: Iterations of the firmware's 2-instruction calibration loop (pil_m4f.c.in, CALIB_N).
_CALIB_N = 100000


def read_pil_manifest(directory: str | Path) -> dict[str, Any]:
    """The manifest of an export built for a microcontroller, its files checked.

    Raises
    ------
    ExportError
        No export there; one exported for the host (no firmware); one whose C files or
        firmware differ from what was exported (edited by hand).
    """
    d = Path(directory)
    m = read_manifest(d)  # also refuses edited C files
    target = m.get("target", "host")
    if target == "host" or not m.get("pil_files"):
        raise ExportError(
            f"pil: {str(d)!r} holds an export for the host, with no firmware; re-export with "
            f"`rehabtwin export --controller {m['controller']} --target atmega2560|cortex-m4f "
            f"--out {d}`"
        )
    machine = {"atmega2560": 83, "cortex-m4f": 40}.get(str(target))  # ELF e_machine
    elf = d / "firmware.elf"
    head = elf.read_bytes()[:20] if elf.is_file() else b""
    if machine is None or len(head) < 20 or head[:4] != b"\x7fELF" or head[18] != machine:
        raise ExportError(
            f"pil: {str(d)!r} was exported for target {target!r} but holds no firmware.elf "
            "built for it; re-export with --target atmega2560|cortex-m4f"
        )
    for name, sha in m["pil_files"].items():
        f = d / name
        if not f.is_file() or hashlib.sha256(f.read_bytes()).hexdigest() != sha:
            raise ExportError(
                f"pil: {name} in {str(d)!r} differs from the one exported for {target} "
                "(edited by hand, or another export's); re-export instead of editing"
            )
    return m


@functools.lru_cache(maxsize=2)
def _simavr_harness() -> Path:
    """The simavr host harness, built once (system gcc, ``-lsimavr``) into the SIL cache."""
    text = resources.files("controllers.export").joinpath("templates/simavr_harness.c")
    src = text.read_text("utf-8")
    gcc = shutil.which("gcc")
    if gcc is None:
        raise ExportError("pil: no gcc on PATH for the simavr harness")
    key = hashlib.sha256(src.encode()).hexdigest()[:16]
    exe = cache_dir() / "pil" / key / "simavr_harness"
    if exe.is_file():
        return exe
    exe.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=exe.parent, prefix=".build-") as tmp:
        (Path(tmp) / "h.c").write_text(src)
        out = Path(tmp) / "h"
        proc = subprocess.run(
            [gcc, "-O2", str(Path(tmp) / "h.c"), "-o", str(out), "-lsimavr"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        if proc.returncode != 0:
            raise ExportError(
                "pil: the simavr harness does not build (apt-get install simavr libsimavr-dev):"
                f"\n{proc.stderr.strip()[-2000:]}"
            )
        os.replace(out, exe)
    return exe


class PILController:
    """The export's firmware on an emulated target as a :class:`twin.protocols.Controller`.

    Parameters
    ----------
    directory : path
        Export directory built for a target (``manifest.json``, ``firmware.elf``).
    reference : object with ``joint(t)`` (rad), optional
        The run's reference, for ``r(k−1)``, ``r(k+1)`` (as :class:`SILController`).
    Ts : float, optional
        The run's period (s); refused unless it is the export's.
    joint_names : tuple of str, optional
        The plant's joints; refused unless they are the export's.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        reference: Any = None,
        Ts: float | None = None,
        joint_names: tuple[str, ...] | None = None,
    ) -> None:

        self.directory = Path(directory)
        self.manifest = m = read_pil_manifest(self.directory)
        self.target = str(m["target"])
        self._t = require(self.target, pil=True)
        if self._t.name not in TARGETS:  # pragma: no cover - require refuses first
            raise ExportError(f"pil: unknown target {self.target!r}")
        self.Ts, self.joint_names = check_fit("pil", self.directory, m, Ts, joint_names)
        self.n_joints = nj = len(self.joint_names)
        self.counts_per_rev = int(m["counts_per_rev"])
        self._res = 2.0 * np.pi / self.counts_per_rev
        self._fixed = m.get("arithmetic") == "fixed"
        self.reference = reference
        self._reply = 1 + 2 * nj + nj + 4 * nj + 1 + 2  # the firmware's 'T' frame
        self._proc: subprocess.Popen[bytes] | None = None
        self.insn_per_count: float | None = None
        self.cycles: list[float] = []
        self.instructions: list[float] = []
        self.stack_high_water = 0
        self.faults = 0
        self.wall_s = 0.0
        self._preview: Any = None

    # ------------------------------------------------------------------ emulator
    def _start(self) -> None:
        elf = str(self.directory / "firmware.elf")
        if self.target == "atmega2560":
            cmd = [str(_simavr_harness()), elf, "atmega2560", "16000000", str(self._reply)]
        else:
            cmd = [
                "qemu-system-arm",
                "-M",
                "mps2-an386",
                "-nographic",
                "-monitor",
                "none",
                "-serial",
                "none",
                "-semihosting-config",
                "enable=on,target=native",
                "-icount",
                f"shift={QEMU_SHIFT}",
                "-kernel",
                elf,
            ]
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
        )
        if self.target == "cortex-m4f":
            if self._read(1) != b"R":
                raise ExportError("pil: the Cortex-M4F firmware did not start in QEMU")
            self._write(b"C")
            reply = self._read(5)
            counts = struct.unpack("<I", reply[1:5])[0]
            if reply[:1] != b"C" or counts == 0:
                raise ExportError("pil: the SysTick calibration failed")
            self.insn_per_count = 2.0 * _CALIB_N / counts

    def _write(self, body: bytes) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        if self.target == "atmega2560":
            body = struct.pack("<H", len(body)) + body
        self._proc.stdin.write(body)
        self._proc.stdin.flush()

    def _read(self, n: int) -> bytes:
        assert self._proc is not None and self._proc.stdout is not None
        data = b""
        while len(data) < n:
            chunk = self._proc.stdout.read(n - len(data))
            if not chunk:
                raise ExportError(
                    f"pil: the {self.target} emulator stopped (exit {self._proc.poll()})"
                )
            data += chunk
        return data

    def close(self) -> None:
        """Stop the emulator process."""
        if self._proc is not None:
            try:
                if self._proc.stdin is not None:
                    self._proc.stdin.close()
            except OSError:
                pass
            if self.target == "cortex-m4f" or self._proc.wait(timeout=5) is None:
                self._proc.kill()
            self._proc.wait(timeout=5)
            self._proc = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ protocol
    def use_preview(self, preview: Any) -> None:
        """``r(k±1)`` from an outer loop's preview (as :meth:`SILController.use_preview`)."""
        self._preview = preview

    def reset(self) -> None:
        """Restart the firmware's controller (``init``) and the per-tick records."""
        self._preview = None
        self.cycles, self.instructions = [], []
        self.stack_high_water, self.faults, self.wall_s = 0, 0, 0.0
        if self._proc is not None:
            self._write(b"I")
            n = 1 + (8 if self.target == "atmega2560" else 0)
            if self._read(n)[:1] != b"I":
                raise ExportError("pil: the firmware did not restart")

    def counts(self, measurement: NDArray[np.float64]) -> NDArray[np.int32]:
        """Encoder counts of a measurement (rad), as :meth:`SILController.counts`."""
        c = np.rint(np.asarray(measurement, dtype=float) / self._res)
        big = float(np.iinfo(np.int32).max)
        return np.where(np.isfinite(c) & (np.abs(c) <= big), c, big).astype(np.int32)

    def _samples(self, deg: NDArray[np.float64]) -> bytes:
        if self._fixed:
            one = int(self.manifest["ref_one"])
            a = np.rint(np.asarray(deg) * (self.counts_per_rev / 360.0) * one).astype("<i4")
        else:
            a = np.asarray(deg, dtype="<f4")
        return a.tobytes()

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Signed PWM (whole counts) the emulated target computes for this tick.

        Parameters
        ----------
        t : float
            Tick time (s).
        measurement : ndarray, shape (n_joints,) or (1, n_joints)
            Measured angles (rad); one robot (a batch of one; a batch of more would need one
            emulator per twin).  The command comes back in the same shape.
        reference : ndarray
            Reference ``r(k)`` (rad).
        """
        y = np.asarray(measurement, dtype=float)
        row = y.shape == (1, self.n_joints)  # a single run: a batch of one twin
        if row:
            y = y[0]
        if y.shape != (self.n_joints,):
            raise ExportError(
                f"pil: one robot per emulator: measurement of shape {y.shape}, expected "
                f"({self.n_joints},); run the cases inline (a batch would need one emulator "
                "per twin)"
            )
        if self._proc is None:
            self._start()
        deg = 180.0 / np.pi
        r = np.asarray(reference, dtype=float) * deg
        if self._preview is not None:
            rp, rn = (np.asarray(a, dtype=float) * deg for a in self._preview.around(t))
        elif self.reference is not None:
            q = np.asarray(self.reference.joint(np.array([t - self.Ts, t + self.Ts])), float)
            rp, rn = q[0] * deg, q[1] * deg
        else:
            rp = rn = r
        enc = self.counts(y).astype("<i4")
        frame = b"S" + enc.tobytes() + b"".join(self._samples(a) for a in (rp, r, rn))
        t0 = time.perf_counter()
        self._write(frame)
        tail = 8 if self.target == "atmega2560" else 4
        out = self._read(self._reply + tail)
        self.wall_s += time.perf_counter() - t0
        nj = self.n_joints
        if out[:1] != b"T":
            raise ExportError("pil: the firmware's reply is out of step")
        o = 1
        pwm = np.frombuffer(out[o : o + 2 * nj], "<u2").astype(float)
        o += 2 * nj
        direction = np.frombuffer(out[o : o + nj], "i1").astype(float)
        o += nj
        self.u_float = np.frombuffer(out[o : o + 4 * nj], "<f4").copy()
        o += 4 * nj
        fault = out[o]
        o += 1
        self.stack_high_water = max(self.stack_high_water, struct.unpack("<H", out[o : o + 2])[0])
        o += 2
        if self.target == "atmega2560":
            self.cycles.append(float(struct.unpack("<Q", out[o : o + 8])[0]))
        else:
            assert self.insn_per_count is not None
            insn = struct.unpack("<I", out[o : o + 4])[0] * self.insn_per_count
            self.instructions.append(insn)
            self.cycles.append(insn * M4F_CPI)
        self.fault = fault
        self.faults += int(fault != 0)
        return (direction * pwm)[None] if row else direction * pwm

    def probe(self, what: str) -> float:
        """Cycles of the firmware's probes: ``"loop300"`` (AVR: a loop of exactly 300
        cycles, a check of the counter) or ``"expf"`` (one ``expf`` call, the mean of 64 on
        [-16, 0); on the M4F, instructions times :data:`M4F_CPI`)."""
        if self._proc is None:
            self._start()
        code = {"loop300": b"N", "expf": b"E"}[what]
        self._write(code)
        if self.target == "atmega2560":
            out = self._read(9)
            cycles = float(struct.unpack("<Q", out[1:9])[0])
        else:
            if what != "expf":
                raise ExportError("pil: the 300-cycle loop is an AVR probe")
            out = self._read(5)
            assert self.insn_per_count is not None
            cycles = struct.unpack("<I", out[1:5])[0] * self.insn_per_count * M4F_CPI
        if out[:1] != code:
            raise ExportError("pil: the firmware's probe reply is out of step")
        return cycles / 64.0 if what == "expf" else cycles

    # ------------------------------------------------------------------ results
    def statistics(self) -> dict[str, Any]:
        """Per-tick cost over the ticks run since :meth:`reset` (module docstring)."""
        c = np.asarray(self.cycles, dtype=float)
        if c.size == 0:
            return {"target": self.target, "ticks": 0}
        clock = float(self._t.clock_hz)
        out: dict[str, Any] = {
            "target": self.target,
            "emulator": "simavr"
            if self.target == "atmega2560"
            else f"qemu -icount shift={QEMU_SHIFT}",
            "ticks": int(c.size),
            "clock_hz": clock,
            "cycles_median": float(np.median(c)),
            "cycles_max": float(np.max(c)),
            "time_median_s": float(np.median(c)) / clock,
            "time_max_s": float(np.max(c)) / clock,
            "share_of_Ts_median": float(np.median(c)) / clock / self.Ts,
            "share_of_Ts_max": float(np.max(c)) / clock / self.Ts,
            "stack_high_water_bytes": int(self.stack_high_water),
            "fault_ticks": int(self.faults),
            "emulator_wall_s": self.wall_s,
            "emulator_wall_s_per_simulated_s": self.wall_s / (c.size * self.Ts),
        }
        if self.target == "cortex-m4f":
            i = np.asarray(self.instructions)
            hi = M4F_CPI_RANGE[1]
            out |= {
                "cycles_exact": False,
                "instructions_median": float(np.median(i)),
                "instructions_max": float(np.max(i)),
                "cpi_assumed": M4F_CPI,
                "cpi_range": list(M4F_CPI_RANGE),
                "share_of_Ts_max_at_cpi_top": float(np.max(i)) * hi / clock / self.Ts,
                "instructions_per_systick_count": self.insn_per_count,
            }
            out["fits"] = out["share_of_Ts_max_at_cpi_top"] < 1.0
        else:
            out["cycles_exact"] = True
            out["fits"] = out["share_of_Ts_max"] < 1.0
        return out
