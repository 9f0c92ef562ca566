"""``rehabtwin faults``: fault campaign — every fault kind x controller x fault time along the
ellipse, with the safety supervisor: detection, latency, stop, travel, peak speed and force.

See DESCRIPTION below (printed by ``rehabtwin faults --help``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from experiments.cli import HelpFormatter, add_twin_args
from experiments.outputs import declare

DESCRIPTION = """\
Fault campaign.  Injects each fault kind (twin.faults) into the coupled twin running the
article's ellipse with the safety supervisor on (twin.supervisor, its defaults unless set here:
5 ms period, its own encoder, cause-aware reactions), for each controller, at N fault instants drawn
(seeded) along one lap of the ellipse after a settling time, the same instants for every kind
and controller; each run lasts the instant + the horizon.  Per case: detected (the supervisor
tripped at or after the onset), latency_ms, stop_ms (onset to standstill, handle < 5 mm/s),
travel_mm (handle path to standstill), peak_speed_mps, peak_force_N, within_limits (0.25 m/s,
the force limit, workspace, coupler).  Without a patient the force is the static-equivalent
handle force |J^-T tau| of the motor torques (limit 140 N); with --patient NAME [NAME ...] the
campaign runs once per profile with the patient's arm at the handle (the patient_spasm and
patient_pull kinds join the default kinds), the force is the interaction force at the hand
(the grip's force sensor) and its limits are ISO/TS 15066's hand region (280 N transient,
140 N quasi-static over 0.5 s).  The peaks of speed and force and the travel include every
physics substep (0.5 ms) from the onset on, not only the control ticks (20 ms).  A run that
is not valid (e.g. the patient's hand connection opened past 1e-5 m) is a row with status
"invalid" and no metric (nan); it is never scored.

Writes DIR/faults.csv (one row per case), DIR/faults.md (the table per fault kind and
patient, the faults the supervisor does not catch), DIR/faults.png (latency and travel per
fault kind) and DIR/faults.json (the definition and the summary); nothing else in DIR is
touched.  Runs on the batch backend by default (one batched plant per controller and
instant); --backend dask --scheduler tcp://HOST:PORT runs them on a Dask cluster.
Exit status: 0 every run ok, 1 some run failed or is invalid, 2 bad input.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``faults`` subcommand."""
    from experiments.fault_campaign import CONTROLLERS, FAULTS
    from twin.patient import PROFILES

    p = sub.add_parser(
        "faults",
        help="fault campaign: every fault kind x controller x fault time, with the supervisor",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--controller",
        action="append",
        default=None,
        choices=CONTROLLERS,
        help=f"controller, repeatable (default: {', '.join(CONTROLLERS)})",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=None,
        choices=tuple(FAULTS),
        help="fault kind, repeatable (default: every kind; patient_* only with a patient)",
    )
    p.add_argument("--n", type=int, default=4, help="fault instants (Monte-Carlo along a lap)")
    p.add_argument("--seed", type=int, default=2026, help="seed of the fault instants")
    p.add_argument("--settle", type=float, default=0.5, help="time before a fault may come, s")
    p.add_argument("--horizon", type=float, default=1.0, help="run length after the fault, s")
    _supervisor_args(p)
    p.add_argument("--backend", default="batch", choices=("inline", "batch", "processes", "dask"))
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (dask backend)")
    p.add_argument(
        "--payload",
        type=float,
        default=1.5,
        metavar="KG",
        help="handle payload, kg (the main job's 1.5 kg; payload_drop drops it)",
    )
    add_twin_args(p)
    profiles = [n for n in PROFILES if n != "none"]
    p.add_argument(
        "--patients",
        nargs="+",
        default=None,
        metavar="NAME",
        help="patient profiles, one campaign each with the arm at the handle "
        f"({', '.join(profiles)}); --patient NAME adds one more",
    )
    p.set_defaults(func=_main, outputs=declare(*OUTPUTS, command="faults"))


#: The files ``faults`` writes in its ``--out`` (experiments.store.writing).
OUTPUTS: tuple[str, ...] = ("faults.csv", "faults.md", "faults.png", "faults.json")


def _supervisor_args(p: argparse.ArgumentParser) -> None:
    """The supervisor's options (each left out: the supervisor's default, twin.supervisor)."""
    p.add_argument(
        "--stop-category",
        type=int,
        default=None,
        choices=(0, 1),
        help="the stop of every trip with --reaction category (IEC 60204-1; default 0)",
    )
    p.add_argument(
        "--stop0",
        default=None,
        choices=("open", "short"),
        help="a category-0 stop with --reaction category: open the windings (driver off, the "
        "default) or short them (braking)",
    )
    p.add_argument(
        "--reaction",
        default=None,
        choices=("category", "cause"),
        help="the supervisor's reaction (supervisor.reaction; default cause): per cause (a robot "
        "fault stops shorted, category 1 for a late controller, a patient event yields: a "
        "force-limited damped hold while it lasts, then a controlled stop), or the stop of "
        "--stop-category / --stop0 for every trip (category)",
    )
    p.add_argument(
        "--own-encoder",
        type=float,
        default=None,
        metavar="COUNTS",
        help="the supervisor's own joint-side encoder, COUNTS counts per revolution "
        "(supervisor.own_encoder_counts; default 16384; 0: none, it reads the controller's "
        "encoder)",
    )
    p.add_argument(
        "--runaway-persist",
        type=float,
        default=None,
        metavar="S",
        help="pwm_runaway's own persistence, s (supervisor.runaway_persist; default 0.005, one "
        "supervisor period: a single reading above the bound trips; 0.015 = persist)",
    )


def _f(v: float, digits: int = 0) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def markdown(summary: list[dict[str, Any]], rows: list[dict[str, Any]], command: str) -> str:
    """The campaign's summary page."""
    lines = [
        "# Fault campaign",
        "",
        f"`{command}`",
        "",
        "Per fault kind, over the cases whose robot was running at the fault (a pre-fault trip "
        "is counted apart). Latency: onset to the supervisor's trip; stop: onset to standstill "
        "(handle < 5 mm/s); travel: handle path from the onset to standstill (to the end of the "
        "run when it never stops); peaks from the onset on, at every physics substep (speed: "
        "robot-driven, where the motors deliver > 0.1 W into the linkage, and the true handle "
        "speed, the patient's motion included; force: "
        "static-equivalent handle force of the motors without a patient, the interaction "
        "force at the hand with one). Invalid runs (a physics-validity bound, e.g. the hand "
        "connection opened) are counted apart and never scored.",
        "",
    ]
    with_patient = any(s.get("patient", "none") != "none" for s in summary)
    lines.append(_summary_table(summary, with_patient))
    lines += _not_caught(summary, with_patient)
    lines += _stopped_before(rows)
    if with_patient:
        lines += ["", "## Worst case per fault kind and patient profile", "", profile_matrix(rows)]
    lines += _not_scored(summary, with_patient)
    return "\n".join(lines) + "\n"


def _summary_table(summary: list[dict[str, Any]], with_patient: bool) -> str:
    """The table per fault kind (and patient): detection, latency (ms), stop (ms), travel
    (mm), peak speed (m/s) and force (N), limits kept, the checks that tripped."""
    from experiments.reports import markdown_table

    table = [
        [
            s["fault"],
            *([s["patient"]] if with_patient else []),
            f"{s['detected']}/{s['cases']}",
            f"{_f(s['latency_median_ms'])} / {_f(s['latency_max_ms'])}",
            _f(s["stop_max_ms"]) + (f" ({s['never_stopped']} never)" if s["never_stopped"] else ""),
            _f(s["travel_max_mm"], 1),
            _f(s["peak_robot_speed_max_mps"], 3),
            _f(s["peak_speed_max_mps"], 3),
            _f(s["peak_force_max_N"], 1),
            f"{s['within_limits']}/{s['cases']}",
            ", ".join(s["tripped_by"]) or "–",
            *([str(s["invalid"] + s["failed"])] if with_patient else []),
        ]
        for s in summary
    ]
    return markdown_table(
        [
            "fault",
            *(["patient"] if with_patient else []),
            "detected",
            "latency median / max (ms)",
            "stop max (ms)",
            "travel max (mm)",
            "robot-driven speed max (m/s)",
            "true peak speed max (m/s)",
            "peak force max (N)",
            "within limits",
            "tripped by",
            *(["invalid"] if with_patient else []),
        ],
        table,
    )


def _not_caught(summary: list[dict[str, Any]], with_patient: bool) -> list[str]:
    """The section "Not caught": each fault kind with cases the supervisor did not detect."""
    missed = [s for s in summary if s["detected"] < s["cases"]]
    lines = ["## Not caught", ""]
    if not missed:
        lines.append("The supervisor caught every fault of every case.")
    for s in missed:
        who = f" ({s['patient']})" if with_patient else ""
        lines.append(
            f"- **{s['fault']}**{who}: {s['cases'] - s['detected']} of {s['cases']} case(s) not "
            f"detected (controllers: {', '.join(s['undetected_by'])}); worst travel "
            f"{_f(s['travel_max_mm'], 1)} mm, robot-driven / true peak speed "
            f"{_f(s['peak_robot_speed_max_mps'], 3)} / {_f(s['peak_speed_max_mps'], 3)} m/s, "
            f"peak force {_f(s['peak_force_max_N'], 1)} N, "
            f"{s['within_limits']}/{s['cases']} within limits."
        )
    return lines


def _stopped_before(rows: list[dict[str, Any]]) -> list[str]:
    """The section "Stopped before the fault" (none when no case tripped before its onset)."""
    pre: dict[tuple[str, str], list[str]] = {}
    for r in rows:
        if r["pre_fault_trip"]:
            pre.setdefault((r["controller"], r.get("patient", "none")), []).append(
                str(r.get("reason"))
            )
    if not pre:
        return []
    lines = ["", "## Stopped before the fault", ""]
    for (ctrl, patient), reasons in pre.items():
        who = f" with the {patient} patient" if patient != "none" else ""
        why = ", ".join(f"{n} {k}" for k, n in sorted(Counter(reasons).items()))
        lines.append(
            f"- **{ctrl}**{who}: {len(reasons)} case(s): the supervisor had tripped before "
            f"the onset ({why}; see faults.csv; these rows have detected = false)."
        )
    return lines


def _not_scored(summary: list[dict[str, Any]], with_patient: bool) -> list[str]:
    """The section "Invalid or failed runs (not scored)" (none when every run was ok)."""
    bad = [s for s in summary if s.get("invalid", 0) or s.get("failed", 0)]
    if not bad:
        return []
    lines = ["", "## Invalid or failed runs (not scored)", ""]
    for s in bad:
        who = f" ({s['patient']})" if with_patient else ""
        lines.append(
            f"- **{s['fault']}**{who}: {s['invalid']} invalid, {s['failed']} failed "
            "(faults.csv status; no metric)."
        )
    return lines


def profile_matrix(rows: list[dict[str, Any]]) -> str:
    """Fault kind x patient profile: per cell the worst valid case (largest travel mm,
    robot-driven / true peak speed m/s, peak hand force N over its cases), ``missed`` if one
    was not detected, ``✗`` if one was beyond its limits; cells without a scored case say why
    (invalid / failed runs, stopped before the fault)."""
    from experiments.reports import markdown_table

    kinds = list(dict.fromkeys(r["fault"] for r in rows))
    pats = list(dict.fromkeys(r["patient"] for r in rows))
    body = []
    for kind in kinds:
        line = [kind]
        for pat in pats:
            rs = [r for r in rows if r["fault"] == kind and r["patient"] == pat]
            live = [r for r in rs if r["status"] == "ok" and not r["pre_fault_trip"]]
            if not live:
                why = [f"{sum(r['status'] == st for r in rs)} {st}" for st in ("invalid", "failed")]
                why = [w for w in why if not w.startswith("0 ")]
                pre = sum(r["status"] == "ok" and r["pre_fault_trip"] for r in rs)
                line.append(", ".join(why + ([f"{pre} stopped before"] if pre else [])) or "–")
                continue

            def worst(key: str, rs: list = live) -> float:
                vals = [r[key] for r in rs if not math.isnan(r[key])]
                return max(vals) if vals else float("nan")

            cell = (
                f"{_f(worst('travel_mm'))} mm, {_f(worst('peak_robot_speed_mps'), 2)} / "
                f"{_f(worst('peak_speed_mps'), 2)} m/s, {_f(worst('peak_force_N'))} N"
            )
            if not all(r["detected"] for r in live):
                cell += ", missed"
            if not all(r["within_limits"] for r in live):
                cell += " ✗"
            line.append(cell)
        body.append(line)
    return markdown_table(["fault", *pats], body)


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Latency and travel per fault kind, one colour per controller (per controller and
    patient profile when the campaign has several profiles); only valid runs that met their
    fault (no invalid row, no pre-fault trip)."""
    import numpy as np
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    from experiments.plots import controller_color
    from experiments.reports import save_png

    kinds = list(dict.fromkeys(r["fault"] for r in rows))
    keys = list(dict.fromkeys((r["controller"], r.get("patient", "none")) for r in rows))
    several = len({p for _, p in keys}) > 1
    tab = colormaps["tab10"]
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    live = [r for r in rows if r.get("status", "ok") == "ok" and not r["pre_fault_trip"]]
    lat_max = max([r["latency_ms"] for r in live if r["detected"]] or [1.0])
    width = 0.8 / max(len(keys), 1)
    for ci, (ctrl, patient) in enumerate(keys):
        off = (ci - (len(keys) - 1) / 2) * min(width, 0.22)
        rs = [r for r in live if r["controller"] == ctrl and r.get("patient", "none") == patient]
        x = np.array([kinds.index(r["fault"]) + off for r in rs])
        det = np.array([r["detected"] for r in rs], dtype=bool)
        lat = np.array([r["latency_ms"] for r in rs], dtype=float)
        col = tab(ci % 10) if several else controller_color(ctrl)
        name = f"{ctrl} · {patient}" if several else ctrl
        label = name if rs else f"{name} (stopped before every fault)"
        ax1.scatter(x[det], lat[det], color=col, s=18, label=label)
        ax1.scatter(x[~det], np.full((~det).sum(), lat_max * 1.6), color=col, marker="x", s=30)
        ax2.scatter(x, [r["travel_mm"] for r in rs], color=col, s=18)
    ax1.set_yscale("log")
    ax1.axhline(lat_max * 1.6, color="0.6", lw=0.6, ls=":")
    ax1.set_ylabel("detection latency (ms)\n(x: not detected)")
    handles, labels = ax1.get_legend_handles_labels()
    ax2.legend(handles, labels, loc="upper center", fontsize=8, ncol=min(len(keys), 4))
    ax2.set_ylabel("handle travel after the fault (mm)")
    ax2.set_xticks(range(len(kinds)), kinds, rotation=30, ha="right")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    what = "coupled twin, ellipse" + (", patient profiles" if several else "")
    fig.suptitle(f"fault campaign: latency and travel per fault kind ({what})")
    save_png(fig, path, dpi=110)


def _main(args: argparse.Namespace) -> int:
    from experiments.cli import twin_from_args
    from experiments.fault_campaign import (
        PATIENT_FAULTS,
        Campaign,
        campaign_specs,
    )
    from twin.errors import ConfigError

    if args.backend == "dask" and not args.scheduler:
        raise ConfigError("--backend dask needs --scheduler tcp://HOST:PORT")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0 (numpy's SeedSequence), got {args.seed}")
    patients = tuple(
        dict.fromkeys([*([args.patient] if args.patient else []), *(args.patients or [])])
    )
    args.patient = None  # a campaign's profiles, not one twin override
    twin = twin_from_args(args, **{"payload.mass": args.payload})
    kinds = Campaign().faults + (PATIENT_FAULTS if patients else ())
    campaign = Campaign(
        controllers=tuple(dict.fromkeys(args.controller or ("pdc", "pid", "pdc-article"))),
        faults=tuple(dict.fromkeys(args.fault)) if args.fault else kinds,
        patients=patients,
        n_times=args.n,
        seed=args.seed,
        settle=args.settle,
        horizon=args.horizon,
        twin=twin,
        supervisor={
            key: value
            for key, value in (
                ("stop_category", args.stop_category),
                ("stop0", args.stop0),
                ("reaction", args.reaction),
                ("own_encoder_counts", args.own_encoder),
                ("runaway_persist", args.runaway_persist),
            )
            if value is not None  # not given: the supervisor's default
        },
    )
    specs = campaign_specs(campaign)  # refuses bad input before anything is written
    from experiments.store import writing

    with writing(args.outputs(args)):
        return _write(args, campaign, specs, twin)


def _write(args: argparse.Namespace, campaign: Any, specs: list[Any], twin: dict[str, Any]) -> int:
    from experiments.fault_campaign import FAULTS, csv_text, run_campaign, summary_rows
    from experiments.reports import write_json
    from twin.record import atomic_write_text

    out: Path = args.out
    t0 = time.perf_counter()
    rows = run_campaign(campaign, backend=args.backend, scheduler=args.scheduler)
    wall = time.perf_counter() - t0
    summary = summary_rows(rows)
    argv = sys.argv[1:]
    command = (
        " ".join(["rehabtwin", *argv])
        if argv[:1] == ["faults"]
        else f"rehabtwin faults --out {out}"  # called as a function (e.g. from a test)
    )
    atomic_write_text(out / "faults.csv", csv_text(rows))
    atomic_write_text(out / "faults.md", markdown(summary, rows, command))
    figure(rows, out / "faults.png")
    write_json(
        out / "faults.json",
        {
            "command": command,
            "cases": len(specs),
            "wall_s": wall,
            "backend": args.backend,
            "campaign": {
                "controllers": list(campaign.controllers),
                "faults": {k: dict(FAULTS[k]) for k in campaign.faults},
                "n_times": campaign.n_times,
                "seed": campaign.seed,
                "settle_s": campaign.settle,
                "horizon_s": campaign.horizon,
                "twin": twin,
                "supervisor": dict(campaign.supervisor),
                "patients": list(campaign.patients),
            },
            "summary": summary,
        },
    )
    print((out / "faults.md").read_text(encoding="utf-8"), end="")
    print(f"{len(rows)} cases in {wall:.1f} s ({args.backend} backend)")
    failed = [r for r in rows if r["status"] != "ok"]
    return 1 if failed else 0
