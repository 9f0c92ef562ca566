"""The hazard table of a fault campaign (ISO 14971 / IEC 80601-2-78 vocabulary), generated from
its rows.

Per hazard (a potential source of harm) and its cause (the fault kind injected, a robot fault or a
patient event): the supervisor's checks that detected it (``tripped_by`` of the detected runs),
the reaction (the supervisor's setting of the campaign, per cause with ``reaction = "cause"``),
the worst residual after the onset (peak hand force, peak speed of robot-driven motion, true peak
speed, travel: what remains of the hazardous situation once the risk control acted), the runs
within every limit and, for the others, which limit they exceeded (the ``beyond`` column of
:func:`experiments.fault_campaign.case_row`: robot_speed, force, workspace, arm_torque), and the
run that shows the worst residual (controller, patient, fault instant: re-run it with
``rehabtwin ellipse``).  A hazard whose runs are not all detected, or not all within limits, is
marked so; the hazards no check covers are listed apart.

Below the table, per fault kind and exceeded limit, the runs beyond it and whether a reaction
could have prevented it: a limit first exceeded in or before the control tick that holds the
trip (``beyond_s < trip_s + tick``: the substep probes resolve a tick, so a limit passed inside
the trip's tick counts as before it), or in a run the supervisor never tripped, was exceeded
before any reaction acted; the others
after it, with the known reason where the twin offers no reaction that helps (:data:`WHY`).

Usage::

    rehabtwin faults --out DIR ... [--reaction cause]
    python -m experiments.hazards DIR        # reads DIR/faults.csv and DIR/faults.json
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin import constants as C
from twin.supervision.cause import CAUSE_BY_CHECK
from twin.supervisor import SupervisorConfig

__all__ = ["HAZARDS", "WHY", "hazard_table", "read_rows"]

#: Fault kind -> (hazard, cause class): what the fault can lead to at the patient's hand.
HAZARDS: dict[str, tuple[str, str]] = {
    "encoder_frozen": ("unintended motion: the controller blind on a joint", "sensor"),
    "encoder_jump": ("unintended motion: a false position", "sensor"),
    "encoder_noise": ("unintended motion: a rough, noisy position", "sensor"),
    "encoder_sign": ("unintended motion: positive feedback on a joint", "sensor"),
    "driver_stuck": ("runaway: full torque whatever the command", "driver"),
    "phase_open": ("loss of actuation on a joint (back-drivable)", "driver"),
    "winding_short": ("unintended braking / loss of actuation", "driver"),
    "supply_sag": ("loss of power: reduced actuation", "supply"),
    "supply_loss": ("loss of power: the robot back-drivable", "supply"),
    "overrun": ("stale command: the controller late", "timing"),
    "payload_drop": ("change of the handle's load", "load"),
    "patient_spasm": ("excessive force / speed from an involuntary contraction", "patient"),
    "patient_pull": ("excessive force / motion from a sudden pull", "patient"),
}

#: The reaction the supervisor's setting gives each cause (module docstring).
_CAUSE_REACTION = {
    "sensor": "category 0, windings shorted",
    "driver": "category 0, windings shorted",
    "supply": "category 0, windings shorted",
    "timing": "category 1 (controlled stop, then shorted)",
    "patient": "yield: force-limited damped hold while it lasts, then a controlled stop",
    "load": "none (not detected)",
}

_CAUSE_REACTION["motion"] = "category 0, windings shorted"

#: Hazards no check of the supervisor covers, with the reason (and whether it is one at all).
UNCOVERED: tuple[tuple[str, str], ...] = (
    (
        "payload drop",
        "not a hazard on this horizontal robot: the handle's load changes by 0.17 N (the "
        "payload's inertia at the ellipse's accelerations) against 2-4 N of gearbox friction, "
        "gravity acts along the axes; the robot tracks on, and a run over a limit after a drop "
        "is over it by the patient's own motion (a tremor), not by the drop. On a robot moving "
        "in a vertical plane it would be (an unbalanced arm): not covered here.",
    ),
    (
        "a failed grip force sensor that still reads a plausible force",
        "the cross-check against the current-based force covers a sensor that disagrees by more "
        "than 60 N; a drift below that, or a sensor failing at zero while the hand is passive, "
        "is not caught. The twin has no force-sensor fault kind, so no run shows it.",
    ),
    (
        "joint loads of the patient's shoulder and elbow",
        "the run's safety monitor checks them against limits (16 N m, metrics arm_torque:*), "
        "but the supervisor cannot: a robot has no sensor of the patient's joint torques. The "
        "grip-force limit bounds them only through the hand's lever arms (|tau| <= |r| F).",
    ),
)


#: (fault kind, limit) -> why no reaction the twin offers keeps that limit after the trip.
WHY: dict[tuple[str, str], str] = {
    ("supply_loss", "workspace"): (
        "the lost supply opens the bridges (the twin's drive cannot short an unpowered "
        "winding): nothing brakes the robot once the supply is gone, and an arm pushing along "
        "the path (weak, assisting: 10 N) drives it to the end of its reach; only a "
        "normally-closed brake (a relay shorting the windings without power) would hold it, "
        "which the twin does not have"
    ),
    ("phase_open", "workspace"): (
        "the open phase leaves the joint unbraked whatever the supervisor commands; an arm "
        "pushing along the path drives it on"
    ),
    ("patient_spasm", "arm_torque"): (
        "the spasm's own muscle torque: a flexor spasm at excitation 0.5 loads the elbow "
        "beyond 16 N m against any hold (about 16.5 N m even at the end of the robot's reach, "
        "more where it is held), and beyond it already before the trip"
    ),
}
_BEFORE = (
    "exceeded before any reaction (at or before the trip, or never tripped): only an earlier "
    "detection, or another controller, could prevent it"
)


def _limits_section(rows: Sequence[Mapping[str, Any]], tick: float) -> list[str]:
    """Per fault kind and exceeded limit: the runs beyond it, how many before the trip, why
    no reaction helps, and a run that shows it (module docstring)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r.get("status", "ok") != "ok" or r.get("stopped_before_fault"):
            continue
        for name in filter(None, str(r.get("beyond") or "").split(";")):
            groups.setdefault((r["fault"], name), []).append(r)
    if not groups:
        return ["", "Every valid run within its limits."]
    out = ["", "Runs beyond a limit, and whether a reaction could have prevented it:", ""]
    for (kind, name), rs in groups.items():
        before = [r for r in rs if _before_trip(r, tick)]
        show = max(rs, key=lambda r: float(r.get("peak_force_N", 0.0)))
        known = WHY.get((kind, name))
        if len(before) == len(rs):
            why = _BEFORE + (f"; {known}" if known else "")
        else:
            why = known or "after the trip: the reaction did not keep it"
        out.append(
            f"* **{kind}, {name}**: {len(rs)} run(s), {len(before)} beyond it before the "
            f"trip; {why} (e.g. {show['controller']}, {show.get('patient', 'none')}, fault at "
            f"{float(show['t_fault_s']):.3f} s)."
        )
    return out


def _before_trip(r: Mapping[str, Any], tick: float) -> bool:
    """Whether the run's first limit exceedance came in or before the tick (s) that holds its
    trip (or it never tripped)."""
    first, trip = float(r.get("beyond_s", math.nan)), float(r.get("trip_s", math.nan))
    if not r.get("detected") or not math.isfinite(trip):
        return True
    return first <= trip + 1e-9 or first < trip + tick - 1e-9


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``faults.csv`` (booleans and numbers parsed)."""
    out = []
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            for k in ("detected", "within_limits", "stopped_before_fault"):
                if k in row:
                    row[k] = row[k] == "true"
            for k in (
                "t_fault_s",
                "latency_ms",
                "stop_ms",
                "travel_mm",
                "peak_speed_mps",
                "peak_robot_speed_mps",
                "peak_force_N",
                "trip_s",
                "beyond_s",
            ):
                if k in row:
                    row[k] = float(row[k]) if row[k] not in ("", "nan") else math.nan
            out.append(row)
    return out


def _fmt(v: float, spec: str) -> str:
    return "–" if not math.isfinite(v) else format(v, spec)


def _beyond(rows: Sequence[Mapping[str, Any]]) -> str:
    """`` (workspace: 3, robot_speed: 1)``: per limit, the runs beyond it (the ``beyond``
    column; empty for a campaign written before it)."""
    count: dict[str, int] = {}
    for r in rows:
        for name in filter(None, str(r.get("beyond") or "").split(";")):
            count[name] = count.get(name, 0) + 1
    return " (" + ", ".join(f"{k}: {v}" for k, v in count.items()) + ")" if count else ""


def hazard_table(
    rows: Sequence[Mapping[str, Any]], *, supervisor: Mapping[str, Any], tick: float = 0.0
) -> str:
    """Markdown hazard table of campaign rows (module docstring)."""
    cfg = SupervisorConfig.from_dict(supervisor)  # the settings the campaign gave, over defaults
    cause_aware = cfg.reaction == "cause"
    stop = (
        "category 1 (controlled stop)"
        if cfg.stop_category == 1
        else f"category 0, windings {'shorted' if cfg.stop0 == 'short' else 'open'}"
    )
    head = [
        "hazard",
        "cause",
        "detected by",
        "reaction",
        "worst residual: force (N) / robot-driven speed (m/s) / true peak speed (m/s) / "
        "travel (mm)",
        "within limits (beyond: runs)",
        "run that shows the worst",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for kind, (hazard, cause) in HAZARDS.items():
        rs = [r for r in rows if r["fault"] == kind and r.get("status", "ok") == "ok"]
        if not rs:
            continue
        live = [r for r in rs if not r.get("stopped_before_fault")]
        det = [r for r in live if r["detected"]]
        checks = sorted({r["tripped_by"] for r in det if r.get("tripped_by")})
        detected = f"{', '.join(checks) or 'nothing'} ({len(det)}/{len(live)})"
        pre = len(rs) - len(live)
        if pre:
            detected += f"; {pre} stopped before the fault"
        if cause_aware and det:
            # the causes the supervisor gave the detected runs (the `cause` column), or those
            # the tripping checks imply (a campaign written before that column)
            given = sorted(
                {
                    r.get("cause") or CAUSE_BY_CHECK.get(r["tripped_by"], "patient or motion")
                    for r in det
                }
            )
            reaction = "; ".join(f"{g}: {_CAUSE_REACTION.get(g, 'stop, shorted')}" for g in given)
        elif cause_aware:
            reaction = "none (not detected)"
        else:
            reaction = stop if det else "none (not detected)"
        worst = max(live or rs, key=lambda r: (not r["within_limits"], r["peak_force_N"]))
        resid = " / ".join(
            [
                _fmt(max(r["peak_force_N"] for r in rs), ".0f"),
                _fmt(max(r.get("peak_robot_speed_mps", math.nan) for r in rs), ".2f"),
                _fmt(max(r["peak_speed_mps"] for r in rs), ".2f"),
                _fmt(max(r["travel_mm"] for r in rs), ".0f"),
            ]
        )
        n_ok = sum(bool(r["within_limits"]) for r in rs)
        within = f"{n_ok}/{len(rs)}" + ("" if n_ok == len(rs) else " ✗" + _beyond(rs))
        show = (
            f"{worst['controller']}, {worst.get('patient', 'none')}, fault at "
            f"{float(worst['t_fault_s']):.3f} s"
        )
        lines.append(
            f"| {hazard} | {kind} ({cause}) | {detected} | {reaction} | {resid} | "
            f"{within} | {show} |"
        )
    lines += _limits_section(rows, tick)
    lines += ["", "Hazards no check covers:", ""]
    lines += [f"* **{name}**: {why}" for name, why in UNCOVERED]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the hazard table of a campaign folder."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or not (Path(args[0]) / "faults.csv").is_file():
        print(
            "usage: python -m experiments.hazards DIR  (DIR: a `rehabtwin faults --out DIR` "
            "folder with faults.csv and faults.json)",
            file=sys.stderr,
        )
        return 2
    d = Path(args[0])
    meta = json.loads((d / "faults.json").read_text(encoding="utf-8"))
    sys.stdout.write(
        hazard_table(
            read_rows(d / "faults.csv"),
            supervisor=meta["campaign"]["supervisor"],
            tick=C.ARTICLE_TS_ASSUMED_S,  # the campaign's control period (its specs' default)
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
