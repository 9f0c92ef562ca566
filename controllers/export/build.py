"""Compile an export (host gcc), and read its sizes and stack (``size -A``, ``-fstack-usage``)."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from controllers.export.common import GCC_STRICT, ExportError


def _gcc() -> str:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise ExportError("no C compiler (gcc / cc) on PATH")
    return gcc


def compile_object(
    source: str | Path,
    obj: str | Path,
    *,
    flags: Sequence[str] = ("-O2",),
    extra: Sequence[str] = (),
) -> subprocess.CompletedProcess[str]:
    """Compile one C file to an object with the strict flags (:data:`GCC_STRICT`) plus ``flags``.

    Raises
    ------
    ExportError
        If the compiler fails (its messages in the error).
    """
    cmd = [_gcc(), *GCC_STRICT, *flags, *extra, "-c", str(source), "-o", str(obj)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise ExportError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")
    return proc


def object_sizes(obj: str | Path) -> dict[str, int]:
    """Section sizes (bytes) of an object file: code ``.text``, constants ``.rodata*``,
    ``.data``, ``.bss`` (from ``size -A``)."""
    proc = subprocess.run(["size", "-A", str(obj)], capture_output=True, text=True, timeout=30)
    if proc.returncode != 0:
        raise ExportError(f"size -A {obj} failed: {proc.stderr.strip()}")
    out = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        sec, n = parts[0], int(parts[1])
        if sec.startswith(".text"):
            out["text"] += n
        elif sec.startswith(".rodata"):
            out["rodata"] += n
        elif sec.startswith(".data"):
            out["data"] += n
        elif sec.startswith(".bss"):
            out["bss"] += n
    return out


def stack_usage(su_file: str | Path) -> dict[str, int]:
    """Per-function stack bytes from gcc's ``-fstack-usage`` file (``name: bytes``)."""
    out = {}
    for line in Path(su_file).read_text().splitlines():
        parts = line.split("\t")
        if len(parts) >= 2 and parts[1].strip().isdigit():
            out[parts[0].rsplit(":", 1)[-1]] = int(parts[1])
    return out


def worst_stack(ci_file: str | Path, root: str) -> int:
    """Worst-case stack (bytes) from ``root`` down gcc's ``-fcallgraph-info=su`` call graph.

    Each node carries its frame (``N bytes``); the worst path is the largest sum of frames along
    the calls (the graph of a generated controller has no recursion; a cycle raises).
    Functions outside the file (``expf``) count 0: their own stack is libm's.
    """
    text = Path(ci_file).read_text()
    frames: dict[str, int] = {}
    edges: dict[str, list[str]] = {}
    for m in re.finditer(r'node:\s*\{\s*title:\s*"([^"]+)"\s*label:\s*"([^"]*)"', text):
        title, label = m.group(1), m.group(2)
        size = re.search(r"(\d+) bytes", label)
        frames[title] = int(size.group(1)) if size else 0
    for m in re.finditer(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"', text):
        edges.setdefault(m.group(1), []).append(m.group(2))

    def depth(node: str, seen: tuple[str, ...]) -> int:
        if node in seen:
            raise ExportError(f"recursion through {node} in {ci_file}")
        kids = edges.get(node, [])
        return frames.get(node, 0) + max((depth(k, (*seen, node)) for k in kids), default=0)

    roots = [t for t in frames if t == root or t.endswith(":" + root) or t.split(":")[-1] == root]
    if not roots:
        raise ExportError(f"no function {root!r} in {ci_file}")
    return depth(roots[0], ())


def measure_object(
    header: str, source: str, prefix: str, *, entry: str | None = None
) -> dict[str, Any] | None:
    """Compile on the host (strict flags, -O2 and -Os): sizes and worst-case stack of ``entry``
    (default ``<prefix>_step``)."""
    if shutil.which("gcc") is None or shutil.which("size") is None:
        return None
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="rehab_export_") as tmp:
        d = Path(tmp)
        (d / f"{prefix}.h").write_text(header)
        (d / f"{prefix}.c").write_text(source)
        for opt in ("-O2", "-Os"):
            obj = d / f"{prefix}{opt}.o"
            compile_object(
                d / f"{prefix}.c", obj, flags=(opt,), extra=("-fstack-usage", "-fcallgraph-info=su")
            )
            su = stack_usage(obj.with_suffix(".su"))
            ci = obj.with_suffix(".ci")
            top = entry or f"{prefix}_step"
            out[opt] = object_sizes(obj) | {
                "stack_step_bytes": worst_stack(ci, top) if ci.exists() else None,
                "stack_frames": su,
            }
        version = subprocess.run([_gcc(), "--version"], capture_output=True, text=True)
        out["compiler"] = version.stdout.splitlines()[0] if version.stdout else "gcc"
        out["flags"] = " ".join(GCC_STRICT)
    return out
