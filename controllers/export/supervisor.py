"""The safety supervisor (:class:`twin.supervisor.Supervisor`) as its own C99 unit.

:func:`export_supervisor` writes ``rehab_supervisor.h`` / ``rehab_supervisor.c`` (and a README and
a manifest) from a :class:`twin.supervisor.SupervisorConfig` (the spec's ``supervisor`` section),
the calibration twin it is told (motor constants, driver characteristic, encoder and mounting
signs, the encoder's resolution) and the control period.  The API is the controllers': C99,
float32, no heap, no static state (the caller's ``rehab_supervisor_state``), every input checked.

Two entry points, as a firmware runs a supervisor:

* ``rehab_supervisor_command(s, now_us, beat, u_ctrl, u_out)`` at every control tick, as the
  controller's command arrives (the heartbeat, the command it lets through);
* ``rehab_supervisor_instant(s, now_us, in, out)`` at every one of its own instants (its
  period), with its own signals (encoder counts, its current sensing, the bus voltage, the
  references, the grip's force sensor, and its own encoder's counts when it has one): the checks
  of :data:`twin.supervisor.CHECKS` in their priority order (``encoder_disagreement`` only with
  its own encoder, ``own_encoder_counts`` > 0: then every check reads that encoder and the
  controller's is compared with it, as in the twin), the escalation set, stop categories 0 / 1,
  ``reaction = "cause"`` (:mod:`twin.supervision.cause`), the I²t integral, the heartbeat
  counter.

The settings are compile-time constants of the source (the firmware's settings are fixed when it
is flashed; a changed setting is a re-export, its SHA-256 in the manifest).  Times are a
free-running ``uint32`` microsecond timer, differenced modulo 2^32; thresholds in time become
whole microseconds, persistence and window lengths whole instants (``round(x / period)``, as the
Python supervisor rounds them).  What the C unit does not compute: the per-check margins
(``supervisor_worst``, a twin diagnostic) and the current sensing's offset and noise (that is the
sensor, whose reading the unit takes as its input).
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from controllers.export.build import measure_object
from controllers.export.check import cppcheck_source
from controllers.export.common import FORMAT, MANIFEST, ExportError, ExportResult
from controllers.export.literals import c_array, c_define, c_float, c_scalar
from controllers.export.supervisor_readme import supervisor_readme
from controllers.export.targets import TARGET_NAMES, build_target, require
from twin.config import TwinConfig
from twin.driver import DRIVE_OPEN, DRIVE_SHORT
from twin.errors import ConfigError
from twin.kinematics import DEFAULT_GEOMETRY
from twin.record import atomic_write_bytes, atomic_write_text
from twin.supervision.cause import CAUSE_BY_CHECK, CAUSES
from twin.supervisor import CHECKS, ESCALATING_CHECKS, SupervisorConfig, schedule

__all__ = ["PREFIX", "SUPERVISOR_KIND", "export_supervisor", "supervisor_constants"]

#: The C prefix of the supervisor unit.
PREFIX = "rehab_supervisor"
#: The manifest's ``kind`` of a supervisor export.
SUPERVISOR_KIND = "supervisor"
#: The checks the C unit implements without its own encoder, in their priority order (their
#: reason codes are the twin's): every check but ``encoder_disagreement``, the last of
#: :data:`twin.supervisor.CHECKS`, which needs a second encoder (:func:`unit_checks`).
C_CHECKS: tuple[str, ...] = tuple(c for c in CHECKS if c != "encoder_disagreement")


def unit_checks(config: SupervisorConfig) -> tuple[str, ...]:
    """The checks a unit of these settings implements: :data:`C_CHECKS`, and
    ``encoder_disagreement`` with the supervisor's own encoder (its reason code, the last, is the
    twin's)."""
    return CHECKS if config.own_encoder_counts > 0 else C_CHECKS


#: The reason code of a refused input: beyond every check of :data:`twin.supervisor.CHECKS` (also
#: the ones the C unit lacks), so that no code of the unit reads as another check.
REASON_INPUT = len(CHECKS) + 1
#: Microseconds per second (the unit's clock).
_US = 1_000_000


def _us(seconds: float, what: str) -> int:
    v = round(seconds * _US)
    if not 0 < v < 2**31:
        raise ExportError(f"supervisor.{what} = {seconds} s is not a microsecond count in 1..2^31")
    return int(v)


def _windows(
    c: SupervisorConfig, Ts: float, calibration: TwinConfig, nstep: int | None
) -> tuple[int, int, int]:
    """The settings and the calibration checked; the speed window and the speed filter
    (instants) and the heartbeat counter's window (ticks), rounded as the Python supervisor
    rounds them."""
    try:
        c.validate()
        schedule(c.period, Ts, nstep if nstep is not None else max(1, round(Ts / c.period)))
    except ConfigError as exc:
        raise ExportError(str(exc)) from None
    if int(calibration.encoder.counts_per_rev) <= 0:
        raise ExportError(
            f"encoder.counts_per_rev must be a positive count for the supervisor (it reads an "
            f"encoder), got {calibration.encoder.counts_per_rev}"
        )
    P = float(c.period)
    W = max(1, round(c.speed_window / P))
    NF = max(1, round(c.speed_filter / P))
    HB = max(1, round(c.heartbeat_window / Ts))
    for what, n in (("speed_window", W), ("speed_filter", NF), ("heartbeat_window", HB)):
        if n > 200:
            raise ExportError(
                f"supervisor.{what} is {n} instants/ticks; the unit's windows hold at most 200"
            )
    return W, NF, HB


def supervisor_constants(
    config: SupervisorConfig,
    *,
    Ts: float,
    calibration: TwinConfig,
    joint_names: Sequence[str],
    nstep: int | None = None,
) -> dict[str, Any]:
    """The unit's compile-time constants (name -> value) from the settings and the calibration.

    Parameters
    ----------
    config : SupervisorConfig
    Ts : float
        Control period (s).
    calibration : TwinConfig
        What the supervisor knows of motor, driver and wiring.
    joint_names : sequence of str
    nstep : int, optional
        Physics steps per tick (the period's check ``Ts / m`` needs m to divide them); default:
        any m.

    Raises
    ------
    ExportError
        A period the schedule refuses, a window too long for the unit's counters, an encoder
        without counts.
    """
    c = config
    W, NF, HB = _windows(c, Ts, calibration, nstep)
    names = tuple(joint_names)
    P = float(c.period)
    cpr = int(calibration.encoder.counts_per_rev)
    drv = calibration.driver
    pm, dz = float(drv.pwm_max), float(drv.deadzone)
    enc_dir = [float(v) for v in calibration.encoder.direction(names)]
    drv_dir = [float(v) for v in drv.direction(names)]
    lo, hi = (float(v) for v in c.workspace_radii)
    joint_range = [
        (names.index(j), float(a), float(b)) for j, (a, b) in c.joint_range.items() if j in names
    ]
    has_handle = "q1" in names and "q12" in names
    own = float(c.own_encoder_counts)
    return {
        "NJ": len(names),
        "W": W,
        "NF": NF,
        "HB": HB,
        "PERIOD_US": _us(P, "period"),
        "TS_US": _us(Ts, "Ts"),
        "PERIOD": P,
        "PWM_MAX": pm,
        "DEADZONE": dz,
        "VGAIN_INV": 1.0 / (pm - dz),
        "DRV_DIR": drv_dir,
        "RAD_PER_COUNT": [d * 2.0 * math.pi / cpr for d in enc_dir],
        "OWN_ENCODER": int(own > 0),
        "OWN_RAD_PER_COUNT": [d * 2.0 * math.pi / own for d in enc_dir] if own > 0 else [],
        "DISAGREE_MAX": c.encoder_disagreement_max,
        "R_OHM": float(calibration.motor.resistance),
        "R_INV": 1.0 / float(calibration.motor.resistance),
        "KN": float(calibration.motor.output_constant),
        "KN_INV": 1.0 / float(calibration.motor.output_constant),
        "DECEL_GAIN": c.decel_gain,
        "STOP_SPEED": c.stop_speed,
        "DECEL_US": _us(c.decel_time, "decel_time"),
        "WATCHDOG_US": _us(c.watchdog_timeout, "watchdog_timeout"),
        "HEARTBEAT_MISSED_MAX": c.heartbeat_missed_max,
        "SUPPLY_MIN_V": c.supply_min * float(drv.supply_voltage),
        "FROZEN_US": _us(c.frozen_time, "frozen_time"),
        "FROZEN_CURRENT": c.frozen_current,
        "FROZEN_EMF_SPEED": c.frozen_emf_speed,
        "RUNAWAY_MARGIN": c.runaway_margin,
        "EMF_TOL": c.emf_tol,
        "N_PERSIST": max(1, round(c.persist / P)),
        "N_PERSIST_RUNAWAY": max(
            1, round((c.persist if c.runaway_persist is None else c.runaway_persist) / P)
        ),
        "CURRENT_MAX": c.current_max,
        "I2T_CURRENT_SQ": c.i2t_current**2,
        "I2T_BUDGET": c.i2t_budget,
        "FOLLOWING_ERROR_MAX": c.following_error_max,
        "SPEED_MAX": c.speed_max,
        "R_LO": lo + c.workspace_margin,
        "R_HI": hi - c.workspace_margin,
        "COUPLER_MAX": c.coupler_max,
        "FORCE_MAX": c.force_max,
        "FORCE_CROSSCHECK_TOL": c.force_crosscheck_tol,
        "PATIENT_FORCE": c.patient_force,
        "YIELD_GAIN": c.yield_gain,
        "YIELD_STIFFNESS": c.yield_stiffness,
        "YIELD_FORCE": c.yield_force,
        "YIELD_US": _us(c.yield_time, "yield_time"),
        "SAFE_MODE": DRIVE_OPEN if c.stop0 == "open" else DRIVE_SHORT,
        "STOP_CATEGORY": int(c.stop_category),
        "REACTION_CAUSE": int(c.reaction == "cause"),
        "HAS_HANDLE": int(has_handle),
        "JA": names.index("q1") if has_handle else 0,
        "JB": names.index("q12") if has_handle else 0,
        "L1": float(DEFAULT_GEOMETRY.l1),
        "REACH": float(DEFAULT_GEOMETRY.reach),
        "JOINT_RANGE": joint_range,
    }


#: Integer constants (``#define N``), the rest are float32 (``#define N (x.f)``) or tables.
_INTS = ("PERIOD_US", "TS_US", "DECEL_US", "WATCHDOG_US", "FROZEN_US", "YIELD_US")
_PP = (
    "SAFE_MODE",
    "STOP_CATEGORY",
    "REACTION_CAUSE",
    "HAS_HANDLE",
    "JA",
    "JB",
    "N_PERSIST",
    "N_PERSIST_RUNAWAY",
)
_SKIP = (
    "NJ",
    "W",
    "NF",
    "HB",
    "PERIOD_US",
    "TS_US",
    "DRV_DIR",
    "RAD_PER_COUNT",
    "JOINT_RANGE",
    "OWN_ENCODER",
    "OWN_RAD_PER_COUNT",
)


def _tables(k: Mapping[str, Any], checks: Sequence[str]) -> str:
    """The constants block of the source (``checks``: the unit's, :func:`unit_checks`)."""
    out = []
    for name, v in k.items():
        if name in _SKIP:
            continue
        if name in _INTS:
            out.append(c_define(name, f"{int(v)}u"))
        elif name in _PP:
            unsigned = name in ("N_PERSIST", "N_PERSIST_RUNAWAY")
            out.append(c_define(name, str(int(v)) + ("u" if unsigned else "")))
        else:
            out.append(c_scalar(name, float(v)))
    out.append(c_array("DRV_DIR", "float", k["DRV_DIR"], comment="motor mountings (+1 / -1)"))
    out.append(
        c_array(
            "RAD_PER_COUNT",
            "float",
            k["RAD_PER_COUNT"],
            comment="rad per encoder count, the encoder's sign included",
        )
    )
    if k["OWN_ENCODER"]:
        out.append(
            c_array(
                "OWN_RAD_PER_COUNT",
                "float",
                k["OWN_RAD_PER_COUNT"],
                comment="rad per count of its own encoder, the encoder's sign included",
            )
        )
    if k["REACTION_CAUSE"]:
        codes = {name: i + 1 for i, name in enumerate(CAUSES)}
        of = [codes[CAUSE_BY_CHECK[c]] if c in CAUSE_BY_CHECK else 0 for c in checks]
        out.append(c_array("CAUSE_OF", "uint8_t", of, comment="cause per check (0: by motion)"))
    elif k["STOP_CATEGORY"] == 1:
        esc = [int(c in ESCALATING_CHECKS) for c in checks]
        out.append(c_array("ESCALATE", "uint8_t", esc, comment="1: a category-1 stop escalates"))
    return "".join(out)


def _joint_range_code(k: Mapping[str, Any]) -> str:
    lines = []
    for jx, lo, hi in k["JOINT_RANGE"]:
        lines.append(
            f"    if ((q[{jx}] < {c_float(lo)}) || (q[{jx}] > {c_float(hi)})) {{\n"
            "        t |= TRIP(9);\n    }\n"
        )
    return "".join(lines).rstrip("\n") or "    /* no joint_range */"


def _template(name: str) -> str:
    return resources.files("controllers.export").joinpath(f"templates/{name}").read_text("utf-8")


def _fill(text: str, values: Mapping[str, str]) -> str:
    for key, v in values.items():
        text = text.replace(f"@{key}@", v)
    if "@" in text.replace("@brief", ""):
        left = text[text.index("@") :][:40]
        raise KeyError(f"template placeholder left unfilled: {left!r}")
    return text


def supervisor_sources(
    config: SupervisorConfig,
    *,
    Ts: float,
    calibration: TwinConfig,
    joint_names: Sequence[str],
    command: str = "",
    nstep: int | None = None,
) -> tuple[str, str, dict[str, Any]]:
    """``(header, source, constants)`` of the unit (nothing written)."""
    k = supervisor_constants(
        config, Ts=Ts, calibration=calibration, joint_names=joint_names, nstep=nstep
    )
    checks = unit_checks(config)
    reasons = "".join(
        f"#define REHAB_SUPERVISOR_R_{name.upper()} {i + 1}u\n" for i, name in enumerate(checks)
    ).rstrip("\n")
    causes = "".join(
        f"#define REHAB_SUPERVISOR_C_{name.upper()} {i + 1}u\n" for i, name in enumerate(CAUSES)
    ).rstrip("\n")
    settings = config.to_dict()
    values = {
        "GENERATOR": "controllers/export",
        "COMMAND": command or "rehabtwin export --supervisor",
        "NJ": str(k["NJ"]),
        "JOINTS": ", ".join(joint_names),
        "PERIOD": f"{config.period:g}",
        "TS": f"{Ts:g}",
        "PERIOD_US": str(k["PERIOD_US"]),
        "TS_US": str(k["TS_US"]),
        "W": str(k["W"]),
        "NF": str(k["NF"]),
        "HB": str(k["HB"]),
        "OWN_ENCODER": str(k["OWN_ENCODER"]),
        "REASONS": reasons,
        "R_INPUT": f"{REASON_INPUT}u",
        "CAUSES": causes,
        "TABLES": _tables(k, checks),
        "JOINT_RANGE": _joint_range_code(k),
        "SETTINGS_LINE": (
            f"reaction {settings['reaction']}, stop_category {settings['stop_category']}, "
            f"stop0 {settings['stop0']}, period {config.period:g} s"
        ),
    }
    header = _fill(_template("supervisor.h.in"), values)
    source = _fill(_template("supervisor.c.in"), values)
    return header, source, k


def export_supervisor(
    config: SupervisorConfig,
    out: str | Path,
    *,
    Ts: float,
    calibration: TwinConfig | None = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    command: str = "",
    measure: bool = True,
    target: str = "host",
    nstep: int | None = None,
) -> ExportResult:
    """Write the supervisor's C export into ``out`` (see the module docstring).

    Parameters
    ----------
    config : SupervisorConfig
        Its settings (the spec's ``supervisor`` section).
    out : path
        Directory (created; only this export's files are written there).
    Ts : float
        Control period (s).
    calibration : TwinConfig, optional
        What it knows of motor, driver and wiring (default the nominal twin).
    joint_names : sequence of str
    command : str
        The command that regenerates the export.
    measure : bool
        Compile on the host (strict flags), record sizes, stack and cppcheck's findings.
    target : str
        ``host``, or a microcontroller (``atmega2560``, ``cortex-m4f``): cross-compiled and a
        processor-in-the-loop firmware written beside it.
    nstep : int, optional
        Physics steps per tick (see :func:`supervisor_constants`).
    """
    if target not in TARGET_NAMES:
        raise ExportError(f"unknown target {target!r}; valid: {', '.join(TARGET_NAMES)}")
    if target != "host":
        require(target, pil=False)
    cal = calibration if calibration is not None else TwinConfig()
    header, source, k = supervisor_sources(
        config, Ts=Ts, calibration=cal, joint_names=joint_names, command=command, nstep=nstep
    )
    digest = hashlib.sha256((header + "\0" + source).encode()).hexdigest()
    measured: dict[str, Any] | None = None
    if measure:
        measured = measure_object(header, source, PREFIX, entry=f"{PREFIX}_instant")
        if measured is not None and shutil.which("cppcheck") is not None:
            measured["cppcheck"] = cppcheck_source(header, source, PREFIX, misra=True)
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "controller": SUPERVISOR_KIND,
        "kind": SUPERVISOR_KIND,
        "prefix": PREFIX,
        "header": f"{PREFIX}.h",
        "source": f"{PREFIX}.c",
        "source_sha256": digest,
        "Ts": float(Ts),
        "joint_names": list(joint_names),
        "counts_per_rev": int(cal.encoder.counts_per_rev),
        "supervisor": config.to_dict(),
        "constants": {n: v for n, v in k.items() if n != "JOINT_RANGE"},
        "checks": [*CHECKS, "input"],  # the reason codes (encoder_disagreement: own encoder only)
        "causes": list(CAUSES),
        "command": command or "rehabtwin export --supervisor",
        "host_measurement": measured,
    }
    pil_files: dict[str, bytes] = {}
    if target != "host":
        with tempfile.TemporaryDirectory(prefix="rehab_target_") as tmp:
            tm, pil_files = build_target(
                target, header, source, PREFIX, "float", Path(tmp), supervisor=True
            )
        manifest["target_measurement"] = tm
    manifest["target"] = target
    manifest["pil_files"] = {n: hashlib.sha256(v).hexdigest() for n, v in pil_files.items()}
    out = Path(out)
    paths = {
        n: out / f
        for n, f in (
            ("header", f"{PREFIX}.h"),
            ("source", f"{PREFIX}.c"),
            ("readme", "README.md"),
            ("manifest", MANIFEST),
        )
    }
    atomic_write_text(paths["header"], header)
    atomic_write_text(paths["source"], source)
    atomic_write_text(paths["readme"], supervisor_readme(manifest))
    for fname, data in pil_files.items():
        atomic_write_bytes(out / fname, data)
    atomic_write_text(paths["manifest"], json.dumps(manifest, indent=2) + "\n")
    return ExportResult(directory=out, prefix=PREFIX, source_sha256=digest, **paths)
