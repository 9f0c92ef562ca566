"""``rehabtwin patient``: a patient's arm at the handle, controllers x profiles, stiff or compliant.

See DESCRIPTION below (printed by ``rehabtwin patient --help``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from experiments.cli import (
    CONTROLLER_NAMES,
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    HelpFormatter,
    add_reference_args,
    add_twin_args,
)
from experiments.outputs import declare

#: Patient profiles of the default campaign (every profile but "none").
DEFAULT_PROFILES: tuple[str, ...] = (
    "relaxed",
    "spastic",
    "rigid",
    "weak",
    "assist",
    "resist",
    "tremor",
)
#: Admittance stiffnesses (N/m) of the default campaign (besides the stiff position loop).
DEFAULT_STIFFNESS: tuple[float, ...] = (2000.0, 600.0, 200.0)

DESCRIPTION = """\
A patient's arm strapped to the handle (models/arm/arm.xml: planar shoulder-elbow arm, six
muscles) along the article's ellipse: for every controller x patient profile, the stiff position
loop (the controller alone) and the compliant therapy mode (an admittance outer loop, stiffness K
per --stiffness, damping B = --damping-time x K, reading the grip's force sensor or, with
--source current, an estimate from the motor currents).  Every metric and safety check over one
scoring window (the second lap).

Writes OUT/patient.md (the controller x profile table of the stiff loop: joint RMSE, handle
error, peak and RMS interaction force, work done on the patient, safety flags; and the
trade-off table), OUT/patient.csv and OUT/patient.json (every case), OUT/tradeoff.png (handle
error vs peak interaction force per controller x profile x stiffness) and OUT/status.json.  Only
these files are written (atomically); nothing else in OUT is touched.  Exit status: 0 all runs
ok, 1 some failed or are invalid, 2 bad input.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``patient`` subcommand."""
    p = sub.add_parser(
        "patient",
        help="a patient's arm at the handle: controllers x profiles, stiff and compliant",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("reports/patient"), help="report folder")
    p.add_argument(
        "--controller",
        action="append",
        default=None,
        help=f"controller, repeatable (default: {', '.join(CONTROLLER_NAMES)})",
    )
    p.add_argument(
        "--profile",
        action="append",
        default=None,
        help=f"patient profile, repeatable (default: {', '.join(DEFAULT_PROFILES)})",
    )
    p.add_argument(
        "--stiffness",
        action="append",
        type=float,
        default=None,
        metavar="N_PER_M",
        help="admittance stiffness, N/m, repeatable (default: 2000, 600, 200); the stiff loop "
        "always runs too",
    )
    p.add_argument(
        "--damping-time",
        type=float,
        default=0.5,
        metavar="S",
        help="admittance damping B = this x K, s (default: 0.5)",
    )
    p.add_argument(
        "--source",
        default="sensor",
        choices=("sensor", "current"),
        help="what the compliant mode reads: the grip's force sensor or the motor-current estimate",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        help="run length, s (default: two laps, 4 pi = 12.566 s)",
    )
    p.add_argument("--Ts", type=float, default=DEFAULT_TS_S, help="control period, s")
    p.add_argument(
        "--backend",
        default="batch",
        choices=("inline", "processes", "batch"),
        help="where the runs execute (batch: the profiles of one controller and stiffness as "
        "the twins of one batched plant)",
    )
    add_twin_args(p)
    add_reference_args(p)
    p.set_defaults(func=_main, outputs=declare(*OUTPUTS, command="patient"))


#: The files ``patient`` writes in its ``--out`` (experiments.store.writing).
OUTPUTS: tuple[str, ...] = (
    "patient.md",
    "patient.csv",
    "patient.json",
    "tradeoff.png",
    "status.json",
)


def campaign_specs(args: argparse.Namespace) -> list[tuple[dict[str, Any], Any]]:
    """``[(case, spec)]`` of the campaign: controller x profile x (stiff + each stiffness)."""
    from experiments.cli import apply_overrides, reference_from_args, twin_from_args
    from experiments.spec import RunSpec, SpecError

    controllers = args.controller or list(CONTROLLER_NAMES)
    profiles = args.profile or list(DEFAULT_PROFILES)
    stiffness = args.stiffness if args.stiffness is not None else list(DEFAULT_STIFFNESS)
    if "none" in profiles:
        raise SpecError("--profile none has no arm at the handle; name a patient profile")
    if getattr(args, "patient", None) is not None:
        raise SpecError(
            f"--patient {args.patient} is --profile {args.patient} here (the campaign runs each "
            "--profile in turn)"
        )
    if not (math.isfinite(args.damping_time) and args.damping_time >= 0):
        raise SpecError(f"--damping-time must be a finite number >= 0 s, got {args.damping_time}")
    base = twin_from_args(args)
    out = []
    for controller in controllers:
        for profile in profiles:
            twin = apply_overrides(base, {"patient.profile": profile})
            for k in [None, *stiffness]:
                comp = (
                    None
                    if k is None
                    else {"stiffness": k, "damping": args.damping_time * k, "source": args.source}
                )
                spec = RunSpec(
                    plant="coupled",
                    twin=twin,
                    reference=reference_from_args(args),
                    controller=controller,
                    Ts=args.Ts,
                    duration=args.duration,
                    compliance=comp,
                )
                case = {
                    "controller": controller,
                    "profile": profile,
                    "stiffness_n_per_m": None if k is None else float(k),  # None: stiff loop
                }
                out.append((case, spec))
    return out


def _flags(result: Any) -> list[str]:
    if result.safety is None:
        return []
    return sorted({v["name"] for v in result.safety.get("violations", [])})


def case_row(case: dict[str, Any], result: Any) -> dict[str, Any]:
    """One campaign row: the case, the status, the metrics the tables show, the flags."""
    row: dict[str, Any] = dict(case) | {"status": result.status, "error": result.reason}
    m = result.metrics
    if m is not None:
        p = m["patient"]
        row |= {
            "rmse_q1_deg": m["joint_rmse_deg"]["q1"],
            "rmse_q12_deg": m["joint_rmse_deg"]["q12"],
            "handle_rms_mm": m["handle_error_mm"]["rms_mm"],
            "handle_max_mm": m["handle_error_mm"]["max_mm"],
            "peak_force_n": p["peak_force_n"],
            "rms_force_n": p["rms_force_n"],
            "peak_force_direction_deg": p["peak_force_direction_deg"],
            "work_on_patient_j": p["work_on_patient_j"],
            "max_stretch_velocity_l0_s": p["max_stretch_velocity_l0_s"],
            "peak_current_a": m.get("peak_current_a"),
        }
    if result.safety is not None:
        obs = result.safety["observed"]
        row["quasi_static_force_n"] = obs.get("interaction_force_quasi_static")
    row["flags"] = _flags(result)
    return row


COLUMNS: tuple[str, ...] = (
    "controller",
    "profile",
    "stiffness_n_per_m",
    "status",
    "rmse_q1_deg",
    "rmse_q12_deg",
    "handle_rms_mm",
    "handle_max_mm",
    "peak_force_n",
    "rms_force_n",
    "quasi_static_force_n",
    "peak_force_direction_deg",
    "work_on_patient_j",
    "max_stretch_velocity_l0_s",
    "peak_current_a",
    "flags",
)


def _stiffness(r: dict[str, Any]) -> float:
    k = r["stiffness_n_per_m"]
    return math.inf if k is None else float(k)


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    if isinstance(v, list):
        return ", ".join(v) or "none"
    return str(v)


def tables(rows: list[dict[str, Any]]) -> str:
    """The Markdown report: the stiff-loop table and the trade-off table."""
    from experiments.reports import markdown_table
    from twin.safety import SafetyLimits

    lim = SafetyLimits()
    head = [
        "controller",
        "profile",
        "RMSE q1 (deg)",
        "RMSE q12 (deg)",
        "handle RMS (mm)",
        "peak force (N)",
        "RMS force (N)",
        "work on patient (J)",
        "flags",
    ]

    def line(r: dict[str, Any]) -> list[str]:
        if r["status"] != "ok":
            return [r["controller"], r["profile"], r["status"], *["–"] * 5, r["error"] or ""]
        return [
            r["controller"],
            r["profile"],
            _fmt(r["rmse_q1_deg"], 4),
            _fmt(r["rmse_q12_deg"], 4),
            _fmt(r["handle_rms_mm"], 2),
            _fmt(r["peak_force_n"], 2),
            _fmt(r["rms_force_n"], 2),
            _fmt(r["work_on_patient_j"], 2),
            _fmt(r["flags"]),
        ]

    stiff = [r for r in rows if r["stiffness_n_per_m"] is None]
    soft = [r for r in rows if r["stiffness_n_per_m"] is not None]
    text = "# A patient at the handle\n\n## Stiff position loop (the controller alone)\n\n"
    text += markdown_table(head, [line(r) for r in stiff])
    text += (
        f"\nLimits: interaction force {lim.interaction_force_quasi_static_max:g} N "
        f"quasi-static ({lim.quasi_static_window_s:g} s mean) / "
        f"{lim.interaction_force_transient_max:g} N transient (ISO/TS 15066:2016 Annex A "
        "Table A.2, hands and fingers); arm joints "
        f"{math.degrees(lim.arm_range_margin or 0):.0f} deg inside their ranges; shoulder / elbow "
        f"torque of the hand force <= {lim.shoulder_torque_max:g} / {lim.elbow_torque_max:g} N m "
        "(half a paretic arm's isometric maximum, models/arm/README.md); plus the "
        "robot's limits (twin.safety).\n"
    )
    if soft:
        head2 = [
            "controller",
            "profile",
            "K (N/m)",
            "handle RMS (mm)",
            "peak force (N)",
            "RMS force (N)",
            "flags",
        ]
        body = [
            [
                r["controller"],
                r["profile"],
                "stiff" if r["stiffness_n_per_m"] is None else _fmt(r["stiffness_n_per_m"], 0),
                _fmt(r.get("handle_rms_mm"), 2),
                _fmt(r.get("peak_force_n"), 2),
                _fmt(r.get("rms_force_n"), 2),
                _fmt(r["flags"]),
            ]
            for r in sorted(rows, key=lambda r: (r["controller"], r["profile"], -_stiffness(r)))
        ]
        text += "\n## Trade-off: stiff vs compliant (admittance)\n\n" + markdown_table(head2, body)
    return text


def tradeoff_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Handle RMS error (mm) vs peak interaction force (N): one line per controller x profile
    through its stiffnesses (stiff loop: filled marker), colour per controller."""
    from experiments.plots import controller_color, new_figure, plot_style, save_figure

    markers = dict(zip(DEFAULT_PROFILES, "osD^v<>", strict=True))
    with plot_style():
        fig = new_figure((7.5, 5.0))
        ax = fig.add_subplot()
        groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for r in rows:
            if r["status"] == "ok":
                groups.setdefault((r["controller"], r["profile"]), []).append(r)
        for (ctrl, prof), rs in groups.items():
            rs = sorted(rs, key=lambda r: -_stiffness(r))
            x = [r["peak_force_n"] for r in rs]
            y = [r["handle_rms_mm"] for r in rs]
            c = controller_color(ctrl)
            mk = markers.get(prof, "o")
            ax.plot(x, y, "-", color=c, lw=1.0, alpha=0.7)
            ax.plot(x[:1], y[:1], mk, color=c, ms=7)
            ax.plot(x[1:], y[1:], mk, color=c, ms=6, mfc="none")
        for ctrl in dict.fromkeys(k[0] for k in groups):
            ax.plot([], [], "-", color=controller_color(ctrl), label=ctrl)
        for prof in dict.fromkeys(k[1] for k in groups):
            ax.plot([], [], markers.get(prof, "o"), color="0.3", label=prof)
        ax.set_xlabel("peak interaction force on the hand (N)")
        ax.set_ylabel("handle RMS error (mm)")
        ax.set_yscale("log")
        ax.margins(0.08)
        ax.set_title("stiff (filled) → compliant (open, K decreasing): tracking vs force")
        ax.legend(fontsize=7, ncol=2)
        save_figure(fig, path)


def _main(args: argparse.Namespace) -> int:
    cases = campaign_specs(args)  # bad input refused before anything is written
    from experiments.store import writing

    with writing(args.outputs(args)):
        return _write(args, cases)


def _write(args: argparse.Namespace, cases: list[tuple[dict[str, Any], Any]]) -> int:
    from experiments.execute import execute
    from experiments.reports import csv_table, write_json
    from experiments.store import now_iso
    from twin.record import atomic_write_text

    out: Path = args.out
    started = now_iso()
    write_json(out / "status.json", {"status": "running", "started": started, "n": len(cases)})
    results = {res.spec.hash: res for res in execute([s for _, s in cases], backend=args.backend)}
    rows = [case_row(case, results[spec.hash]) for case, spec in cases]
    write_json(out / "patient.json", rows)
    atomic_write_text(
        out / "patient.csv",
        csv_table(list(COLUMNS), [[_fmt(r.get(c), 6) for c in COLUMNS] for r in rows]),
    )
    atomic_write_text(out / "patient.md", tables(rows))
    tradeoff_figure(rows, out / "tradeoff.png")
    bad = [r for r in rows if r["status"] != "ok"]
    write_json(
        out / "status.json",
        {
            "status": "ok" if not bad else "failed",
            "started": started,
            "finished": now_iso(),
            "n": len(rows),
            "failed": len(bad),
        },
    )
    print(tables([r for r in rows if r["stiffness_n_per_m"] is None]).split("\nLimits")[0])
    print(f"rehabtwin patient: {len(rows)} runs, {len(bad)} not ok; report in {out}/")
    return 0 if not bad else 1
