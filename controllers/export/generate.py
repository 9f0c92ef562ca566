"""Fill the templates and write one export directory (:func:`export_object`)."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from controllers.export.build import measure_object
from controllers.export.check import cppcheck_source
from controllers.export.common import ENC_LIMIT, FORMAT, MANIFEST, ExportError, ExportResult
from controllers.export.literals import c_define, c_float, c_scalar
from controllers.export.readme import readme_text
from controllers.export.tables import (
    REF_ONE,
    controller_kind,
    pdc_tables,
    pid_fixed_tables,
    pid_tables,
    reading_tables,
)
from controllers.export.targets import TARGET_NAMES, build_target, require
from twin.record import atomic_write_bytes, atomic_write_text


def _template(name: str) -> str:
    return resources.files("controllers.export").joinpath(f"templates/{name}").read_text("utf-8")


def _fill(text: str, values: Mapping[str, str]) -> str:
    def sub(m: re.Match[str]) -> str:
        key = m.group(1)
        if key not in values:
            raise KeyError(f"template placeholder @{key}@ has no value")
        return values[key]

    return re.sub(r"@([A-Z_]+)@", sub, text)


def _prefix(name: str) -> str:
    ident = re.sub(r"[^0-9a-zA-Z]+", "_", name).strip("_").lower()
    if not ident:
        raise ExportError(f"controller name {name!r} gives no C identifier")
    return f"rehab_{ident}"


def _check_args(
    controller: Any,
    *,
    target: str,
    duty_step: int,
    counts_per_rev: int,
    joint_names: Sequence[str],
    expf: str,
    inverse: Mapping[str, int] | None,
    fixed_point: bool,
) -> tuple[str, int, int]:
    """The export's arguments checked before anything is written: ``(kind, duty_step, cpr)``."""
    if target not in TARGET_NAMES:
        raise ExportError(f"unknown target {target!r}; valid: {', '.join(TARGET_NAMES)}")
    if target != "host":
        require(target, pil=False)  # a missing toolchain: refused before anything is written
    kind = controller_kind(controller)
    if isinstance(duty_step, bool) or int(duty_step) != duty_step or duty_step < 1:
        raise ExportError(
            f"driver.pwm_resolution must be a whole number of counts >= 1 for the target's duty "
            f"register (0, a continuous duty, does not exist there), got {duty_step}"
        )
    cpr = int(counts_per_rev)
    if cpr <= 0:
        raise ExportError(
            f"encoder.counts_per_rev must be a positive count for the target (it reads an "
            f"encoder), got {counts_per_rev}"
        )
    nj = int(controller.n_joints)
    if len(joint_names) != nj:
        raise ExportError(f"{len(joint_names)} joint names for a {nj}-joint controller")
    if expf not in ("libm", "table"):
        raise ExportError(f"expf must be 'libm' or 'table', got {expf!r}")
    if inverse and kind != "pdc":
        raise ExportError("inverse settings apply to a TrackingPDC export (pdc and its variants)")
    if fixed_point and expf != "libm":
        raise ExportError("the fixed-point PID has no expf (its tanh is a table already)")
    if fixed_point and kind != "pid":
        raise ExportError(
            "a fixed-point variant exists for pid only (the PDC's memberships need expf and its "
            "TS inverse float dynamic range); export the PDC in float32"
        )
    return kind, int(duty_step), cpr


def _law(
    controller: Any, kind: str, cpr: int, inverse: Mapping[str, int] | None, fixed_point: bool
) -> tuple[str, str, dict[str, Any], str, float]:
    """``(tables, state fields, facts, template body, PWM limit)`` of the controller's law."""
    if kind == "pdc":
        tables, fields, facts = pdc_tables(controller, cpr, inverse)
        body = _template("pdc.c.in")
        pwm_max = controller.pwm_limit
    elif kind == "reading":
        tables, fields, facts = reading_tables(controller, cpr)
        body = _template("reading.c.in")
        pwm_max = controller.pwm_limit
    elif fixed_point:
        tables, fields, facts = pid_fixed_tables(controller, cpr)
        body = _template("pid_fixed.c.in")
        pwm_max = controller.u_max
    else:
        tables, fields, facts = pid_tables(controller, cpr)
        body = _template("pid.c.in")
        pwm_max = controller.u_max
    if float(pwm_max) != int(pwm_max) or not 0 < pwm_max <= 65535:
        raise ExportError(f"the PWM limit must be a whole count in 1..65535, got {pwm_max}")
    return tables, fields, facts, body, pwm_max


def _sources(
    values: Mapping[str, str], prefix: str, *, fixed_point: bool, expf: str, body: str
) -> tuple[str, str]:
    """The header and the source, filled from the templates."""
    header = _fill(_template("common.h.in"), values)
    prelude = "prelude_fixed.c.in" if fixed_point else "prelude.c.in"
    source = _fill(_template(prelude), values) + _fill(body, values)
    if expf == "table":
        table = _fill(_template("expf_table.c.in"), values)
        source = source.replace("#include <math.h>\n", "#include <math.h>\n" + table, 1)
        source = source.replace("#define EXPF(x) expf(x)", "#define EXPF(x) exp_neg(x)")
        source = source.replace(
            "(++@P_n_expf, expf(x))".replace("@P", prefix), f"(++{prefix}_n_expf, exp_neg(x))"
        )
    return header, source


def _values(
    controller: Any,
    *,
    name: str,
    kind: str,
    nj: int,
    joint_names: Sequence[str],
    pwm_max: float,
    command: str,
    provenance: Sequence[Mapping[str, Any]],
    fields: str,
    tables: str,
    duty_step: int,
    fixed_point: bool,
    cpr: int,
) -> dict[str, str]:
    """The templates' placeholders."""
    prefix = _prefix(name)
    prov_line = "; ".join(f"{Path(p['file']).name} sha256 {p['sha256'][:16]}" for p in provenance)
    values = {
        "PREFIX": prefix,
        "PU": prefix.upper(),
        "NAME": name,
        "KIND": {"pdc": "TrackingPDC", "pid": "PID", "reading": "ReadingPDC"}[kind],
        "NJ": str(nj),
        "JOINTS": ", ".join(joint_names),
        "TS": f"{controller.Ts:g}",
        "TS_F": c_float(controller.Ts),
        "PWM_MAX": str(int(pwm_max)),
        "GENERATOR": "controllers/export",
        "COMMAND": command or f"rehabtwin export --controller {name}",
        "PROVENANCE": prov_line or "(none recorded)",
        "STATE_FIELDS": fields.replace("NJ_", f"{prefix.upper()}_NJ"),
        "TABLES": (
            c_define("DUTY_STEP", f"{duty_step}LL", comment="counts per duty step")
            if fixed_point
            else c_define("DUTY_STEP", f"{duty_step}u", comment="counts per duty step")
            + c_scalar("DUTY_STEP_INV", 1.0 / duty_step)
            + c_scalar(
                "DUTY_STEPS_MAX",
                float(int(pwm_max) // duty_step),
                comment="whole duty steps at full scale",
            )
        )
        + tables,
        "REF_T": "int32_t" if fixed_point else "float",
        "REF_UNIT": f"1/{REF_ONE} encoder count" if fixed_point else "deg",
        "REF_LIMIT": c_float(ENC_LIMIT * 360.0 / cpr),
        "ARITH": "integer arithmetic only (int32 state, int64 products)"
        if fixed_point
        else "float32, the only libm calls are expf and fabsf",
    }
    return values


def _write(
    out: Path,
    prefix: str,
    header: str,
    source: str,
    manifest: dict[str, Any],
    pil_files: Mapping[str, bytes],
    digest: str,
) -> ExportResult:
    """Write the export's files (atomically; the manifest last)."""
    readme = readme_text(manifest)

    paths = {
        k: out / f
        for k, f in (
            ("header", f"{prefix}.h"),
            ("source", f"{prefix}.c"),
            ("readme", "README.md"),
            ("manifest", MANIFEST),
        )
    }
    atomic_write_text(paths["header"], header)
    atomic_write_text(paths["source"], source)
    atomic_write_text(paths["readme"], readme)

    for fname, data in pil_files.items():
        atomic_write_bytes(out / fname, data)
    atomic_write_text(paths["manifest"], json.dumps(manifest, indent=2) + "\n")
    return ExportResult(directory=out, prefix=prefix, source_sha256=digest, **paths)


# ------------------------------------------------------------------------------ export
def export_object(
    controller: Any,
    out: str | Path,
    *,
    name: str,
    counts_per_rev: int,
    joint_names: Sequence[str],
    provenance: Sequence[Mapping[str, Any]] = (),
    calibration: Mapping[str, Any] | None = None,
    command: str = "",
    measure: bool = True,
    duty_step: int = 1,
    fixed_point: bool = False,
    target: str = "host",
    inverse: Mapping[str, int] | None = None,
    expf: str = "libm",
) -> ExportResult:
    """Write the C export of an already built controller object (see the module docstring).

    Parameters
    ----------
    controller : TrackingPDC or PID
        Built for one robot (per-joint parameters, no twin axis).
    out : path
        Directory (created; only this export's four files are written there).
    name : str
        Controller name (registry name; the C prefix is ``rehab_<name>``).
    counts_per_rev : int
        Encoder counts per output revolution (after quadrature) the step function takes.
    joint_names : sequence of str
    provenance : sequence of mapping
        Data files (path, SHA-256, commit) for the README and the manifest.
    calibration : mapping, optional
        The calibration twin's facts (dead zone, Coulomb friction) for the README.
    command : str
        The command that regenerates the export (written into the files).
    measure : bool
        Compile the source on the host (gcc, strict flags) and record object sizes and stack.
    duty_step : int
        Counts per duty step of the H-bridge (the twin's ``driver.pwm_resolution``); the duty
        is rounded to whole steps, ties to even.
    fixed_point : bool
        The integer-only variant (PID only: int32 state, int64 products, Q32 / Q16
        coefficients, a tanh table; the reference in 1/256 encoder counts).
    inverse : mapping, optional
        PDC only: grid / bisection / Newton / golden-section counts replacing
        ``invert_input``'s defaults (``n_grid``, ``n_bisect``, ``n_newton``, ``n_golden``): a
        cheaper inverse for a slow target, which is then not the Python law.
    expf : str
        ``libm`` (the C library's ``expf``) or ``table`` (float PDC / PID / reading: ``e^x``
        for ``x <= 0`` from a 65-entry table of ``2^-f`` with linear interpolation and the
        exponent set from the bits, relative error below 2e-5: no libm at all; on the
        ATmega2560 it saves about 500 of avr-libc's 2 600 cycles a call).
    target : str
        ``host`` (the C files only), or a microcontroller of
        :data:`controllers.export.targets.TARGETS` (``atmega2560``, ``cortex-m4f``): the
        export is cross-compiled, its sizes and stack measured, and a processor-in-the-loop
        firmware (``pil_main.c``, ``firmware.elf``) written beside it.
    """

    kind, duty_step, cpr = _check_args(
        controller,
        target=target,
        duty_step=duty_step,
        counts_per_rev=counts_per_rev,
        joint_names=joint_names,
        expf=expf,
        inverse=inverse,
        fixed_point=fixed_point,
    )
    nj = int(controller.n_joints)
    tables, fields, facts, body, pwm_max = _law(controller, kind, cpr, inverse, fixed_point)
    prefix = _prefix(name)
    values = _values(
        controller,
        name=name,
        kind=kind,
        nj=nj,
        joint_names=joint_names,
        pwm_max=pwm_max,
        command=command,
        provenance=provenance,
        fields=fields,
        tables=tables,
        duty_step=duty_step,
        fixed_point=fixed_point,
        cpr=cpr,
    )
    header, source = _sources(values, prefix, fixed_point=fixed_point, expf=expf, body=body)
    digest = hashlib.sha256((header + "\0" + source).encode()).hexdigest()
    measured: dict[str, Any] | None = None
    if measure:
        measured = measure_object(header, source, prefix)

        if measured is not None and shutil.which("cppcheck") is not None:
            measured["cppcheck"] = cppcheck_source(header, source, prefix, misra=True)
    manifest = {
        "format": FORMAT,
        "controller": name,
        "kind": kind,
        "prefix": prefix,
        "header": f"{prefix}.h",
        "source": f"{prefix}.c",
        "source_sha256": digest,
        "Ts": float(controller.Ts),
        "joint_names": list(joint_names),
        "counts_per_rev": cpr,
        "pwm_max": int(pwm_max),
        "duty_step": duty_step,
        "arithmetic": "fixed" if fixed_point else "float32",
        "expf": expf,
        "ref_one": REF_ONE if fixed_point else None,
        "parameters": facts,
        "calibration_twin": dict(calibration or {}),
        "provenance": list(provenance),
        "command": values["COMMAND"],
        "host_measurement": measured,
    }
    pil_files: dict[str, bytes] = {}
    if target != "host":
        with tempfile.TemporaryDirectory(prefix="rehab_target_") as tmp:
            tm, pil_files = build_target(target, header, source, prefix, values["REF_T"], Path(tmp))
        manifest["target_measurement"] = tm
    manifest["target"] = target
    manifest["pil_files"] = {k: hashlib.sha256(v).hexdigest() for k, v in pil_files.items()}
    return _write(Path(out), prefix, header, source, manifest, pil_files, digest)
