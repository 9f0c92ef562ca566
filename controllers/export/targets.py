"""Cross-compiled targets of an export: an ATmega2560 at 16 MHz and a Cortex-M4F.

``rehabtwin export --target atmega2560|cortex-m4f`` compiles the exported controller with the
target's GCC (Debian's ``gcc-avr`` + ``avr-libc``: ``-Os``, soft-float, ``-mmcu=atmega2560``;
``gcc-arm-none-eabi`` + ``libnewlib-arm-none-eabi``: ``-O2``, ``-mcpu=cortex-m4 -mthumb
-mfpu=fpv4-sp-d16 -mfloat-abi=hard``), with the strict flags and ``-Wconversion``, and links a
processor-in-the-loop firmware (``templates/pil_avr.c.in``, ``templates/pil_m4f.c.in``) that
:mod:`controllers.export.pil` runs in simavr / QEMU.  It measures, per target:

* the controller's object (``size -A``): code ``.text``, constants ``.rodata`` (on the AVR
  avr-gcc keeps ``.rodata`` in SRAM: the tables are copied there at reset), ``.data``, ``.bss``;
* the worst-case stack of ``step`` from ``-fstack-usage`` frames along the call graph read from
  the object's call relocations (``objdump -dr``), plus the return address per call on the AVR
  (3 bytes, 22-bit PC); libgcc's soft-float and libm's routines count 0 there (the PIL firmware
  measures the whole stack by painting it);
* the firmware ELF (flash: ``.text`` + ``.data``; RAM: ``.data`` + ``.bss``).

A missing toolchain is refused before anything is written, with the install command.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from controllers.export.build import stack_usage
from controllers.export.common import GCC_STRICT, ExportError

__all__ = ["TARGETS", "TARGET_NAMES", "Target", "build_target", "install_hint", "require"]


@dataclass(frozen=True)
class Target:
    """One microcontroller target (a cross GCC, its binutils, the emulator that runs it)."""

    name: str
    description: str
    cc: str
    size: str
    objdump: str
    cflags: tuple[str, ...]
    pil_cflags: tuple[str, ...]
    ldflags: tuple[str, ...]
    packages: tuple[str, ...]
    emulator: tuple[str, ...]  # executables (and headers) the PIL needs
    clock_hz: float
    return_address_bytes: int
    pil_template: str
    linker_script: str | None = None


_STRICT = (*GCC_STRICT, "-Wconversion")
TARGETS: dict[str, Target] = {
    "atmega2560": Target(
        name="atmega2560",
        description="ATmega2560 at 16 MHz, 8-bit AVR, no FPU (soft-float), avr-gcc -Os",
        cc="avr-gcc",
        size="avr-size",
        objdump="avr-objdump",
        # avr-gcc's double is float: -Wdouble-promotion would flag fabsf (a double macro)
        cflags=(*_STRICT, "-mmcu=atmega2560", "-DF_CPU=16000000UL", "-Os"),
        pil_cflags=("-std=c99", "-Wall", "-Wextra", "-Werror", "-mmcu=atmega2560", "-Os"),
        ldflags=("-mmcu=atmega2560", "-Wl,--gc-sections"),
        packages=("gcc-avr", "avr-libc", "simavr", "libsimavr-dev"),
        emulator=("simavr", "/usr/include/simavr/sim_avr.h"),
        clock_hz=16e6,
        return_address_bytes=3,
        pil_template="pil_avr.c.in",
    ),
    "cortex-m4f": Target(
        name="cortex-m4f",
        description="Cortex-M4F (single-precision FPU), arm-none-eabi-gcc -O2, hard float",
        cc="arm-none-eabi-gcc",
        size="arm-none-eabi-size",
        objdump="arm-none-eabi-objdump",
        cflags=(
            *_STRICT,
            "-Wdouble-promotion",
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfpu=fpv4-sp-d16",
            "-mfloat-abi=hard",
            "-O2",
        ),
        # the firmware's vector table casts the stack top to a handler: not -pedantic
        pil_cflags=(
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfpu=fpv4-sp-d16",
            "-mfloat-abi=hard",
            "-O2",
        ),
        ldflags=(
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfpu=fpv4-sp-d16",
            "-mfloat-abi=hard",
            "--specs=rdimon.specs",
            "-nostartfiles",
            "-Wl,--gc-sections",
        ),
        packages=("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm"),
        emulator=("qemu-system-arm",),
        clock_hz=72e6,
        return_address_bytes=0,
        pil_template="pil_m4f.c.in",
        linker_script="m4f_an386.ld",
    ),
}
#: What ``--target`` takes: the host (no cross build) and the microcontrollers.
TARGET_NAMES: tuple[str, ...] = ("host", *TARGETS)


def install_hint(target: Target) -> str:
    """The command that installs a target's toolchain (Debian)."""
    return f"apt-get install {' '.join(target.packages)} (or `make toolchains`)"


def _present(tool: str) -> bool:
    """An executable on PATH, or (an absolute path) a file that exists."""
    return Path(tool).exists() if tool.startswith("/") else shutil.which(tool) is not None


def require(name: str, *, pil: bool = False) -> Target:
    """The target ``name``, its toolchain (and, with ``pil``, its emulator) present.

    Raises
    ------
    ExportError
        An unknown target, or a missing tool (the install command in the message).
    """
    if name not in TARGETS:
        raise ExportError(f"unknown target {name!r}; valid: {', '.join(TARGET_NAMES)}")
    t = TARGETS[name]
    tools = [t.cc, t.size, t.objdump, *(t.emulator if pil else ())]
    missing = [x for x in tools if not _present(x)]
    if missing:
        raise ExportError(
            f"target {name}: {', '.join(missing)} not found; install with {install_hint(t)}"
        )
    return t


def _run(cmd: list[str], what: str) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise ExportError(f"{what}: {' '.join(cmd)} failed:\n{proc.stderr.strip()[-3000:]}")
    return proc.stdout


def _sections(size_tool: str, path: Path) -> dict[str, int]:
    out = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in _run([size_tool, "-A", str(path)], "size").splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        sec, n = parts[0], int(parts[1])
        for key in out:
            if sec.startswith("." + key):
                out[key] += n
    return out


def call_graph(objdump: str, obj: Path) -> dict[str, set[str]]:
    """Calls between functions of an object (``-ffunction-sections``), from the call / branch
    relocations of ``objdump -dr``: ``{caller: {callee, ...}}``."""
    graph: dict[str, set[str]] = {}
    current = None
    for line in _run([objdump, "-dr", str(obj)], "objdump").splitlines():
        head = re.match(r"^[0-9a-f]+ <([^>]+)>:", line)
        if head:
            current = head.group(1)
            graph.setdefault(current, set())
            continue
        rel = re.search(
            r"R_(?:AVR_CALL|AVR_13_PCREL|ARM_THM_CALL|ARM_THM_JUMP24|ARM_CALL|"
            r"ARM_JUMP24)\s+(\S+)",
            line,
        )
        if rel and current is not None:
            callee = re.sub(r"^\.text\.", "", rel.group(1)).split("+")[0]
            if callee != current and not callee.startswith(".text"):
                graph[current].add(callee)
    return graph


def worst_stack_objdump(
    graph: Mapping[str, set[str]], frames: Mapping[str, int], root: str, ret_bytes: int
) -> int:
    """Largest sum of frames (plus ``ret_bytes`` per call) from ``root`` down ``graph``;
    functions without a frame (libgcc, libm) count 0."""

    def depth(node: str, seen: tuple[str, ...]) -> int:
        if node in seen:
            raise ExportError(f"recursion through {node}")
        kids = graph.get(node, set())
        below = max((ret_bytes + depth(k, (*seen, node)) for k in kids), default=0)
        return frames.get(node, 0) + below

    return depth(root, ())


def _version(cc: str) -> str:
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    return out.splitlines()[0] if out else cc


def build_target(
    name: str,
    header: str,
    source: str,
    prefix: str,
    ref_t: str,
    tmp: Path,
    *,
    supervisor: bool = False,
) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Compile the export for target ``name`` in ``tmp``: its measurement (sizes, stack,
    compiler, flags) and the files the export directory gets (the PIL firmware's source, the
    linker script, ``firmware.elf``); ``supervisor``: the supervisor unit (its firmware
    ``templates/pil_sv_*.c.in``, the stack of ``rehab_supervisor_instant``)."""
    t = require(name)
    (tmp / f"{prefix}.h").write_text(header)
    (tmp / f"{prefix}.c").write_text(source)
    obj = tmp / f"{prefix}.o"
    _run(
        [
            t.cc,
            *t.cflags,
            "-ffunction-sections",
            "-fdata-sections",
            "-fstack-usage",
            "-c",
            str(tmp / f"{prefix}.c"),
            "-o",
            str(obj),
        ],
        f"target {name}",
    )
    frames = stack_usage(obj.with_suffix(".su"))
    graph = call_graph(t.objdump, obj)
    root = f"{prefix}_instant" if supervisor else f"{prefix}_step"
    stack = worst_stack_objdump(graph, frames, root, t.return_address_bytes)
    templates = resources.files("controllers.export").joinpath("templates")
    pil_template = t.pil_template.replace("pil_", "pil_sv_") if supervisor else t.pil_template
    pil = templates.joinpath(pil_template).read_text("utf-8")
    pil = pil.replace("@PREFIX@", prefix).replace("@PU@", prefix.upper()).replace("@REF_T@", ref_t)
    files = {"pil_main.c": pil.encode()}
    (tmp / "pil_main.c").write_text(pil)
    link = list(t.ldflags)
    if t.linker_script is not None:
        ld = templates.joinpath(t.linker_script).read_text("utf-8")
        files[t.linker_script] = ld.encode()
        (tmp / t.linker_script).write_text(ld)
        link += ["-T", str(tmp / t.linker_script)]
    pil_obj = tmp / "pil_main.o"
    _run(
        [
            t.cc,
            *t.pil_cflags,
            "-ffunction-sections",
            "-fdata-sections",
            f"-I{tmp}",
            "-c",
            str(tmp / "pil_main.c"),
            "-o",
            str(pil_obj),
        ],
        f"target {name} PIL firmware",
    )
    elf = tmp / "firmware.elf"
    _run([t.cc, *link, str(pil_obj), str(obj), "-o", str(elf), "-lm"], f"target {name} link")
    files["firmware.elf"] = elf.read_bytes()
    es = _sections(t.size, elf)
    measurement = {
        "target": name,
        "description": t.description,
        "compiler": _version(t.cc),
        "flags": " ".join(t.cflags),
        "object": _sections(t.size, obj),
        "stack_step_bytes": stack,
        "stack_frames": frames,
        "firmware": {
            "flash_bytes": es["text"] + es["data"] + es["rodata"],
            "ram_bytes": es["data"] + es["bss"],
        },
        "clock_hz": t.clock_hz,
    }
    return measurement, files
