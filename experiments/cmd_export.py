"""``rehabtwin export``: a controller as C99 for a microcontroller (init / step, const tables).

Writes OUT/rehab_<name>.h, OUT/rehab_<name>.c (float32, no heap, libm's expf and fabsf only; the
TS model, gains and compensations as const tables generated from the data the Python controller
reads), OUT/README.md (API, units, provenance, host sizes) and OUT/manifest.json.  Run the twin
on the compiled C code with ``rehabtwin ellipse --controller NAME --sil OUT``.
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path
from typing import Any

from experiments.cli import (
    CONTROLLER_TABLE,
    DEFAULT_TS_S,
    HelpFormatter,
    add_twin_args,
)

DESCRIPTION = f"""\
Export a controller of the registry as C99 source for the robot's microcontroller: one
init / step API that takes the encoder counts and the reference samples r(k-1), r(k), r(k+1)
(deg) and returns the integer PWM duty and the direction the H-bridge takes.  The TS model,
gains and compensations are const tables written from the controller object the twin builds
(the shipped tuning file, or --data FILE, or --param overrides).

Controllers:
{CONTROLLER_TABLE}

The compensations that scale with the twin (dead zone, Coulomb friction) are fixed at export
time from the calibration twin (defaults < --config FILE < --set KEY=VALUE), and stated in the
generated README.  Only this export's four files are written into OUT (with --target also the
PIL firmware: pil_main.c, firmware.elf and, for the M4F, its linker script; and rehabtwin's
manifest, OUT/.rehabtwin-files.json: a hand-edited file is refused, never overwritten).
Exit status: 0 ok, 2 bad input.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser(
        "export",
        help="a controller as C99 for a microcontroller (and the SIL check)",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--controller", default="pdc", help="controller registry name")
    p.add_argument(
        "--supervisor",
        nargs="?",
        const="{}",
        default=None,
        metavar="JSON",
        help="export the safety supervisor instead, as its own C unit (rehab_supervisor.c/.h), "
        "with these settings (the JSON `rehabtwin ellipse --supervisor` takes; no value: its "
        "defaults); the calibration twin from --config / --set (docs/export.md)",
    )
    p.add_argument("--out", type=Path, required=True, help="export directory")
    p.add_argument("--Ts", type=float, default=DEFAULT_TS_S, help="control period, s")
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="FILE",
        help="another tuning file (pid, pdc) instead of the shipped one",
    )
    p.add_argument(
        "--joint",
        action="append",
        default=None,
        choices=("q1", "q12"),
        help="joints the controller drives, repeatable (default: both, the coupled twin; one "
        "for a single-joint plant, ts or bench)",
    )
    p.add_argument(
        "--fixed-point",
        action="store_true",
        help="the integer-only variant (pid only): int32 state, int64 products, the reference "
        "in 1/256 encoder counts, for a microcontroller without an FPU",
    )
    p.add_argument(
        "--target",
        default="host",
        help="host (the C files), atmega2560 (avr-gcc -Os, 16 MHz, soft-float) or cortex-m4f "
        "(arm-none-eabi-gcc -O2, FPU): cross-compile, report code / const / stack, and write "
        "the processor-in-the-loop firmware (rehabtwin ellipse --pil OUT)",
    )
    p.add_argument(
        "--expf",
        choices=("libm", "table"),
        default="libm",
        help="libm's expf, or a 65-entry table (relative error < 2e-5, no libm; on the "
        "ATmega2560 it saves about 5 %% of the PDC's tick: docs/export.md)",
    )
    p.add_argument(
        "--inverse",
        action="append",
        default=[],
        metavar="KEY=N",
        help="PDC: TS-inverse iteration counts replacing the defaults (n_grid, n_bisect, "
        "n_newton, n_golden), repeatable; a cheaper law for a slow target, not the Python one",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="controller parameter (the registry's names, e.g. deadzone_width=2), repeatable",
    )
    add_twin_args(p)
    p.set_defaults(func=_main, outputs=_outputs)


def _outputs(args: argparse.Namespace) -> Any:
    """What ``export`` writes in its ``--out``: the controller's header and source, README.md and
    manifest.json (experiments.store.writing)."""
    from experiments.store import Outputs

    name = "supervisor" if getattr(args, "supervisor", None) is not None else args.controller
    stem = "rehab_" + re.sub(r"[^0-9a-zA-Z]+", "_", str(name)).strip("_").lower()
    names = [f"{stem}.h", f"{stem}.c", "README.md", "manifest.json"]
    target = getattr(args, "target", "host")
    if target != "host":  # the processor-in-the-loop firmware beside the C files
        names += ["pil_main.c", "firmware.elf"] + (["m4f_an386.ld"] * (target == "cortex-m4f"))
    return Outputs(args.out, tuple(names), command="export")


def _params(items: list[str]) -> dict[str, object]:
    from experiments.spec import SpecError
    from experiments.sweep_def import parse_value

    out: dict[str, object] = {}
    for text in items:
        key, sep, raw = text.partition("=")
        if not sep or not key.strip():
            raise SpecError(f"--param is KEY=VALUE, got {text!r}")
        values = [parse_value(v) for v in raw.split(",")]
        out[key.strip()] = values[0] if len(values) == 1 else values
    return out


def _main(args: argparse.Namespace) -> int:
    from experiments.cli import twin_from_args
    from experiments.exporting import export_controller
    from twin.config import TwinConfig

    if getattr(args, "patient", None) is not None:
        from twin.errors import ConfigError

        raise ConfigError(
            "--patient does not apply to an export: the C code's compensations are fixed from "
            "the calibration twin (--config / --set), which a patient's arm does not change"
        )
    cfg = TwinConfig.from_dict(twin_from_args(args))
    cfg.validate()
    if args.supervisor is not None:
        return _main_supervisor(args, cfg)
    inverse = _inverse_counts(args.inverse)
    if args.target != "host":  # an unknown target or a missing toolchain: before OUT exists
        from controllers.export.targets import TARGET_NAMES, require

        if args.target not in TARGET_NAMES:
            from controllers.export import ExportError

            raise ExportError(f"unknown target {args.target!r}; valid: {', '.join(TARGET_NAMES)}")
        require(args.target)
    command = _command_line(args)
    from experiments.store import writing

    params = _params(args.param)
    if args.data is not None and not args.data.is_file():
        from twin.errors import ConfigError

        raise ConfigError(f"--data {args.data}: no such file (a tuning file, e.g. tuned_pid.json)")
    with writing(args.outputs(args)):
        res = export_controller(
            args.controller,
            args.out,
            Ts=args.Ts,
            twin_config=cfg,
            params=params,
            data_file=args.data,
            command=command,
            joint_names=tuple(args.joint) if args.joint else ("q1", "q12"),
            fixed_point=args.fixed_point,
            target=args.target,
            inverse=inverse or None,
            expf=args.expf,
        )
    if args.target != "host":
        import json

        tm = json.loads(res.manifest.read_text())["target_measurement"]
        o = tm["object"]
        print(
            f"export ({args.controller}) for {args.target}: code {o['text']} B, const "
            f"{o['rodata']} B, stack of step {tm['stack_step_bytes']} B; firmware "
            f"{tm['firmware']['flash_bytes']} B flash; run it with `rehabtwin ellipse --pil "
            f"{res.directory}`"
        )
        return 0
    print(
        f"export ({args.controller}): {res.header.name}, {res.source.name}, README.md, "
        f"manifest.json in {res.directory}/ (source sha256 {res.source_sha256[:16]}); run it in "
        f"the loop with `rehabtwin ellipse --controller {args.controller} --sil {res.directory}`"
    )
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The command that regenerates this export, as its README and manifest record it."""
    parts = [
        "rehabtwin export",
        f"--controller {args.controller}",
        f"--out {args.out}",
        f"--Ts {args.Ts:g}",
    ]
    if args.data is not None:
        parts.append(f"--data {args.data}")
    parts += [f"--joint {j}" for j in args.joint or ()]
    if args.fixed_point:
        parts.append("--fixed-point")
    if args.config is not None:
        parts.append(f"--config {args.config}")
    parts += [f"--set {s}" for s in args.overrides] + [f"--param {s}" for s in args.param]
    if args.target != "host":
        parts.append(f"--target {args.target}")
    if args.expf != "libm":
        parts.append(f"--expf {args.expf}")
    parts += [f"--inverse {s}" for s in args.inverse]
    return " ".join(shlex.quote(p) if " " in p and not p.startswith("-") else p for p in parts)


def _inverse_counts(items: list[str]) -> dict[str, int]:
    """``--inverse KEY=N`` items as a mapping (N a whole count), refused otherwise."""
    inverse: dict[str, int] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not raw.strip().isdigit():
            from controllers.export import ExportError

            raise ExportError(f"--inverse is KEY=N (a whole count), got {item!r}")
        inverse[key.strip()] = int(raw)
    return inverse


def _main_supervisor(args: argparse.Namespace, cfg: Any) -> int:
    """``export --supervisor``: the safety supervisor as its own C unit (every input checked
    before OUT is touched: an unknown setting, an unknown target, a missing toolchain)."""
    import dataclasses
    import json

    from controllers.export import ExportError
    from controllers.export.supervisor import export_supervisor
    from controllers.export.targets import TARGET_NAMES, require
    from experiments.store import writing
    from twin.config import TwinConfig
    from twin.errors import ConfigError
    from twin.supervisor import SupervisorConfig

    try:
        settings = json.loads(args.supervisor)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--supervisor must be JSON ({exc.msg} at char {exc.pos}): {args.supervisor!r}"
        ) from None
    sv = SupervisorConfig.from_dict(settings)  # unknown keys / values: ConfigError, exit 2
    for flag, given in (
        ("--data", args.data is not None),
        ("--fixed-point", args.fixed_point),
        ("--param", bool(args.param)),
        ("--inverse", bool(args.inverse)),
        ("--expf", args.expf != "libm"),
    ):
        if given:
            raise ConfigError(f"{flag} applies to a controller's export, not --supervisor")
    if args.target not in TARGET_NAMES:
        raise ExportError(f"unknown target {args.target!r}; valid: {', '.join(TARGET_NAMES)}")
    if args.target != "host":
        require(args.target)
    # what the supervisor knows: the nominal motor and driver, the robot's wiring and encoder
    # (as experiments.assemble gives the twin's supervisor)
    nominal = TwinConfig()
    signs = {f"direction_{j}": getattr(cfg.encoder, f"direction_{j}") for j in ("q1", "q12")}
    mounts = {f"direction_{j}": getattr(cfg.driver, f"direction_{j}") for j in ("q1", "q12")}
    calibration = dataclasses.replace(
        nominal,
        encoder=dataclasses.replace(
            nominal.encoder, counts_per_rev=cfg.encoder.counts_per_rev, **signs
        ),
        driver=dataclasses.replace(nominal.driver, **mounts),
    )
    parts = [
        "rehabtwin export",
        f"--supervisor '{json.dumps(settings, sort_keys=True)}'",
        f"--out {args.out}",
        f"--Ts {args.Ts:g}",
    ]
    parts += [f"--joint {j}" for j in args.joint or ()]
    if args.config is not None:
        parts.append(f"--config {args.config}")
    parts += [f"--set {s}" for s in args.overrides]
    if args.target != "host":
        parts.append(f"--target {args.target}")
    joints = tuple(args.joint) if args.joint else ("q1", "q12")
    with writing(args.outputs(args)):
        res = export_supervisor(
            sv,
            args.out,
            Ts=args.Ts,
            calibration=calibration,
            joint_names=joints,
            command=" ".join(parts),
            target=args.target,
        )
    m = json.loads(res.manifest.read_text())
    tm = m.get("target_measurement")
    where = f" for {args.target}: code {tm['object']['text']} B" if tm else ""
    print(
        f"export (supervisor){where}: {res.header.name}, {res.source.name}, README.md, "
        f"manifest.json in {res.directory}/ (source sha256 {res.source_sha256[:16]})"
    )
    return 0
