"""Software in the loop: the compiled C export as the twin's controller.

:class:`SILController` loads an export directory (:func:`experiments.exporting.export_controller`),
builds its C source with the system compiler into a shared library (cached under
:func:`cache_dir`, keyed by the SHA-256 of the source, the shim, the flags and the compiler's
version) and calls ``step`` through :mod:`ctypes` once per tick.  What runs is the target's
float32 and integer arithmetic and its PWM quantisation: the loop receives ``dir · pwm``, whole
counts.

Per tick the controller turns the measurement (rad, what the loop's sensing hands the
controller) into encoder counts, ``round(θ / (2π / cpr))`` (the twin's encoder reports whole
counts times the resolution, so this recovers the count), and hands the reference samples
``r(k−1), r(k), r(k+1)`` in degrees (float32) from the run's reference, as a firmware reads its
trajectory table.  A batched plant (measurement ``(nsim, n_joints)``) gets one C state per twin.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.export.common import MANIFEST, ExportError, check_fit

__all__ = ["SIL_FLAGS", "SILController", "build_library", "cache_dir", "read_manifest"]

#: Compiler flags of the SIL build: the strict set, optimised, no contraction into FMA (the
#: same float32 operations in the same order as written).
SIL_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-O2",
    "-ffp-contract=off",
    "-fPIC",
    "-shared",
)

_SHIM = """\
#include "@PREFIX@.h"
#include <stddef.h>
#include <stdint.h>

size_t sil_state_size(void) { return sizeof(@PREFIX@_state); }
int sil_n_joints(void) { return @PU@_NJ; }
void sil_init(void *s) { @PREFIX@_init((@PREFIX@_state *)s); }
uint32_t sil_fallback(const void *s) { return ((const @PREFIX@_state *)s)->fallback; }
uint32_t sil_faults(const void *s) { return ((const @PREFIX@_state *)s)->faults; }

/* n twins: states[n], enc/rp/r/rn/out[n * NJ] */
void sil_step(void *states, int n, const int32_t *enc, const @REF_T@ *rp, const @REF_T@ *r,
              const @REF_T@ *rn, int32_t *signed_pwm, float *u, uint8_t *fault)
{
    int i, j;
    @PREFIX@_command c;
    for (i = 0; i < n; ++i) {
        @PREFIX@_state *s = (@PREFIX@_state *)states + i;
        const int o = i * @PU@_NJ;
        @PREFIX@_step(s, enc + o, rp + o, r + o, rn + o, &c);
        fault[i] = c.fault;
        for (j = 0; j < @PU@_NJ; ++j) {
            signed_pwm[o + j] = (int32_t)c.dir[j] * (int32_t)c.pwm[j];
            u[o + j] = c.u[j];
        }
    }
}
"""


def cache_dir() -> Path:
    """Where SIL libraries are built: ``$REHABTWIN_SIL_CACHE``, else
    ``$XDG_CACHE_HOME/rehabtwin/sil`` (``~/.cache/rehabtwin/sil``)."""
    env = os.environ.get("REHABTWIN_SIL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rehabtwin" / "sil"


def read_manifest(directory: str | Path) -> dict[str, Any]:
    """The export's ``manifest.json``.

    Raises
    ------
    ExportError
        No export there, or one whose source no longer matches the manifest (edited by hand).
    """
    d = Path(directory)
    path = d / MANIFEST
    if not path.is_file():
        raise ExportError(
            f"sil: no exported controller in {str(d)!r} ({MANIFEST} missing); write one with "
            "`rehabtwin export --controller NAME --out DIR`"
        )
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ExportError(f"sil: {path} is not valid JSON: {exc}") from None
    for key in (
        "prefix",
        "header",
        "source",
        "source_sha256",
        "Ts",
        "joint_names",
        "counts_per_rev",
        "controller",
    ):
        if key not in m:
            raise ExportError(f"sil: {path} lacks {key!r}")
    header, source = (d / m["header"]).read_text(), (d / m["source"]).read_text()
    if hashlib.sha256((header + "\0" + source).encode()).hexdigest() != m["source_sha256"]:
        raise ExportError(
            f"sil: the C files in {str(d)!r} differ from the ones exported (source_sha256); "
            "re-export instead of editing generated code"
        )
    return m


def _compiler() -> str:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise ExportError("sil: no C compiler (gcc / cc) on PATH")
    return gcc


@functools.lru_cache(maxsize=8)
def _compiler_version(gcc: str) -> str:
    """``gcc --version`` (once per process: part of the cache key)."""
    return subprocess.run([gcc, "--version"], capture_output=True, text=True, timeout=30).stdout


def build_library(
    directory: str | Path, *, extra_flags: tuple[str, ...] = (), shim: str | None = None
) -> Path:
    """Compile the export in ``directory`` with the SIL shim (the controllers' by default, or
    ``shim``'s C text) into a cached shared library.

    The cache key is the SHA-256 of the header, the source, the shim, the flags and the
    compiler's ``--version``; an existing library of that key is reused.  Written atomically
    (a concurrent build of the same key is harmless).
    """
    d = Path(directory)
    m = read_manifest(d)
    gcc = _compiler()
    ref_t = "int32_t" if m.get("arithmetic") == "fixed" else "float"
    if shim is None:
        shim = _SHIM.replace("@PREFIX@", m["prefix"]).replace("@PU@", m["prefix"].upper())
        shim = shim.replace("@REF_T@", ref_t)
    flags = (*SIL_FLAGS, *extra_flags)
    key = hashlib.sha256(
        "\0".join(
            [
                (d / m["header"]).read_text(),
                (d / m["source"]).read_text(),
                shim,
                " ".join(flags),
                _compiler_version(gcc),
            ]
        ).encode()
    ).hexdigest()[:24]
    lib = cache_dir() / key / f"lib{m['prefix']}.so"
    if lib.is_file():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        t = Path(tmp)
        for f in (m["header"], m["source"]):
            shutil.copy(d / f, t / f)
        (t / "sil_shim.c").write_text(shim)
        out = t / lib.name
        cmd = [
            gcc,
            *flags,
            "-I",
            str(t),
            str(t / m["source"]),
            str(t / "sil_shim.c"),
            "-o",
            str(out),
            "-lm",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise ExportError(f"sil: {' '.join(cmd)} failed:\n{proc.stderr.strip()}")
        os.replace(out, lib)
    return lib


class SILController:
    """The exported C controller as a :class:`twin.protocols.Controller` (module docstring).

    Parameters
    ----------
    directory : path
        Export directory (``manifest.json``, the C files).
    reference : object with ``joint(t)`` (rad), optional
        The run's reference, for ``r(k−1)`` and ``r(k+1)``; without it ``r(k±1)`` are taken as
        ``r(k)`` (no preview: the exported law then sees a standing reference).
    Ts : float, optional
        The run's control period (s); refused unless it is the export's.
    joint_names : tuple of str, optional
        The plant's joints; refused unless they are the export's.
    extra_flags : tuple of str
        Further compiler flags (a counting build: ``("-DREHAB_PDC_COUNT_OPS",)``).
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        reference: Any = None,
        Ts: float | None = None,
        joint_names: tuple[str, ...] | None = None,
        extra_flags: tuple[str, ...] = (),
    ) -> None:
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        m = self.manifest
        self.Ts, self.joint_names = check_fit("sil", self.directory, m, Ts, joint_names)
        self.n_joints = len(self.joint_names)
        self.counts_per_rev = int(m["counts_per_rev"])
        self._res = 2.0 * np.pi / self.counts_per_rev
        self.library = build_library(self.directory, extra_flags=extra_flags)
        lib = ctypes.CDLL(str(self.library))
        lib.sil_state_size.restype = ctypes.c_size_t
        lib.sil_fallback.restype = ctypes.c_uint32
        lib.sil_fallback.argtypes = [ctypes.c_void_p]
        lib.sil_faults.restype = ctypes.c_uint32
        lib.sil_faults.argtypes = [ctypes.c_void_p]
        lib.sil_init.argtypes = [ctypes.c_void_p]
        ptr = ctypes.c_void_p
        lib.sil_step.argtypes = [ptr, ctypes.c_int, ptr, ptr, ptr, ptr, ptr, ptr, ptr]
        if lib.sil_n_joints() != self.n_joints:
            raise ExportError("sil: the library's joint count differs from the manifest's")
        self._lib = lib
        self._state_size = int(lib.sil_state_size())
        self.reference = reference
        self.prefix = str(m["prefix"])
        self.reset()

    def use_preview(self, preview: Any) -> None:
        """Hand the library ``r(k±1)`` from ``preview`` (``around(t)``, rad) instead of the
        run's reference: an outer loop that shifts the reference
        (:class:`controllers.admittance.AdmittanceController`) shifts the preview with it."""
        self._preview = preview

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the past (and any outer loop's preview): the C states are re-initialised at
        the next tick."""
        self._preview = None
        self._states: ctypes.Array[ctypes.c_char] | None = None
        self._n = 0
        self.u_float: NDArray[np.float32] | None = None
        #: Fault bits of the last tick per twin (``controllers.export.common.FAULT_BITS``).
        self.fault: NDArray[np.uint8] | None = None

    def _init_states(self, n: int) -> None:
        self._states = ctypes.create_string_buffer(self._state_size * n)
        for i in range(n):
            self._lib.sil_init(ctypes.addressof(self._states) + i * self._state_size)
        self._n = n

    @property
    def faults(self) -> int:
        """Ticks x twins the C step refused with a fault (inputs it is not defined for)."""
        if self._states is None:
            return 0
        base = ctypes.addressof(self._states)
        return sum(int(self._lib.sil_faults(base + i * self._state_size)) for i in range(self._n))

    @property
    def fallback(self) -> int:
        """Ticks x joints x twins where the C TS inverse found no root (PDC exports)."""
        if self._states is None:
            return 0
        base = ctypes.addressof(self._states)
        return sum(int(self._lib.sil_fallback(base + i * self._state_size)) for i in range(self._n))

    def ref_samples(self, deg: NDArray[np.float64]) -> NDArray[Any]:
        """Reference samples as the step function takes them: float32 deg, or (fixed-point
        export) int32 in 1/ref_one encoder counts."""
        if self.manifest.get("arithmetic") == "fixed":
            one = int(self.manifest["ref_one"])
            return np.rint(np.asarray(deg) * (self.counts_per_rev / 360.0) * one).astype(np.int32)
        return np.asarray(deg, dtype=np.float32)

    #: Counter names of a counting build (``-D<PREFIX>_COUNT_OPS``).
    OPS: tuple[str, ...] = ("expf", "div", "flop", "map")

    def op_counts(self, *, reset: bool = False) -> dict[str, int]:
        """Operations counted since the last reset (a counting build only; else ``{}``):
        ``expf`` calls, divisions, other float operations, TS-firing evaluations."""
        out = {}
        for name in self.OPS:
            try:
                var = ctypes.c_ulong.in_dll(self._lib, f"{self.prefix}_n_{name}")
            except ValueError:
                return {}
            out[name] = int(var.value)
            if reset:
                var.value = 0
        return out

    def counts(self, measurement: NDArray[np.float64]) -> NDArray[np.int32]:
        """Encoder counts of a measurement (rad): ``round(θ / (2π / cpr))``; a measurement
        that is not finite or beyond int32 becomes ``INT32_MAX`` (the C step refuses it with
        its encoder fault, instead of numpy's undefined cast)."""
        c = np.rint(np.asarray(measurement, dtype=float) / self._res)
        big = float(np.iinfo(np.int32).max)
        return np.where(np.isfinite(c) & (np.abs(c) <= big), c, big).astype(np.int32)

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Signed PWM (whole counts), shape of ``measurement`` ``(..., n_joints)``.

        Parameters
        ----------
        t : float
            Tick time (s).
        measurement : ndarray
            Measured angles (rad).
        reference : ndarray
            Reference ``r(k)`` (rad).
        """
        y = np.asarray(measurement, dtype=float)
        if y.shape[-1] != self.n_joints:
            raise ValueError(f"measurement must end with {self.n_joints} joints, got {y.shape}")
        lead = y.shape[:-1]
        n = int(np.prod(lead)) if lead else 1
        if self._states is None or self._n != n:
            self._init_states(n)
        deg = 180.0 / np.pi
        r = np.broadcast_to(np.asarray(reference, dtype=float) * deg, y.shape)
        if self._preview is not None:  # an outer loop's shifted preview (use_preview)
            rp, rn = (
                np.broadcast_to(np.asarray(a, dtype=float) * deg, y.shape)
                for a in self._preview.around(t)
            )
        elif self.reference is not None:
            q = np.asarray(self.reference.joint(np.array([t - self.Ts, t + self.Ts])), float)
            rp, rn = (np.broadcast_to(q[i] * deg, y.shape) for i in (0, 1))
        else:
            rp = rn = r
        enc = np.ascontiguousarray(self.counts(y).reshape(n, self.n_joints))
        f32 = [
            np.ascontiguousarray(self.ref_samples(a).reshape(n, self.n_joints)) for a in (rp, r, rn)
        ]
        out = np.empty((n, self.n_joints), dtype=np.int32)
        u = np.empty((n, self.n_joints), dtype=np.float32)
        fault = np.zeros(n, dtype=np.uint8)
        assert self._states is not None
        self._lib.sil_step(
            ctypes.addressof(self._states),
            n,
            enc.ctypes.data,
            f32[0].ctypes.data,
            f32[1].ctypes.data,
            f32[2].ctypes.data,
            out.ctypes.data,
            u.ctypes.data,
            fault.ctypes.data,
        )
        self.u_float = u.reshape(y.shape)
        self.fault = fault.reshape(lead) if lead else fault.reshape(())
        return out.reshape(y.shape).astype(float)
