"""``rehabtwin compare``: coupled vs decoupled — one controller, one reference, three plants.

See DESCRIPTION below (printed by ``rehabtwin compare --help``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments.cli import (
    CONTROLLER_TABLE,
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    HelpFormatter,
    add_reference_args,
    add_twin_args,
)
from experiments.outputs import declare

PLANTS: tuple[str, ...] = ("ts", "bench", "coupled")
#: The files a comparison writes (besides records/ and figures/).
COMPARE_FILES: tuple[str, ...] = (
    "compare.md",
    "compare.json",
    "summary.md",
    "summary.csv",
    "sweep.json",
    "status.json",
    "results.jsonl",
    "decomposition.md",
    "decomposition.json",
)
#: What a comparison folder written before manifests existed holds as its own.
COMPARE_LEGACY: tuple[str, ...] = (*COMPARE_FILES, "figures/*.png")

DESCRIPTION = f"""\
Coupled vs decoupled.  The article validated its controller only decoupled: each joint's
reference (the ellipse of Eq. 40 through inverse kinematics) tracked by one actuator alone, on
its TS model.  This command runs the same controller and the same joint references on

  ts       the TS fuzzy model of one actuator (what the article simulated), each joint alone;
  bench    the single-actuator bench twin (motor, gearbox, crank), each joint alone;
  coupled  the closed-chain twin: both motors together, the parallelogram, the payload,

and tabulates joint RMSE (deg) and, for the coupled twin, the handle error (mm), all over one
scoring window (the second lap).  The twin parameters (--config, --set, --payload) apply to the
bench and coupled twins; each bench joint carries the coupled robot's d11 / d22 with the same
payload and counterweight (the payload's point mass seen from its axis), so coupled − bench is
the cross-coupling alone; the TS model has none.

With a patient (--patient NAME or --set patient.*) a fourth row per controller runs the coupled
twin with the arm strapped to the handle, and the coupled row without it stays as its
reference: the arm loads both joints at once through the handle (J^T F, set by both joints'
motion), so a decoupled bench joint's share of it would be a replay of the coupled run, not a
model; the bench and TS rows stay patient-free (the table's patient column says so).  The
patient row adds the peak interaction force on the hand.

The coupled rows' commands are split into compensation / feed-forward / feedback per joint
(experiments.command_parts: RMS of each part over the RMS of the command, and its signed share of
the command's power, which sums to 1 over the parts): OUT/decomposition.md / .json.

Writes OUT/compare.md and OUT/compare.json (the table), OUT/summary.md / .csv (every case with
its safety flags), OUT/results.jsonl (one row per run), OUT/records/HASH.npz (every record),
OUT/figures/*.png and OUT/status.json.  Bad input changes nothing in OUT; a comparison first
removes the files an earlier one wrote there (OUT/.rehabtwin-files.json) and never touches
another file.  Exit status: 0 all runs ok, 1 some failed or are invalid, 2 bad input.

Valid controllers:
{CONTROLLER_TABLE}
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    p = sub.add_parser(
        "compare",
        help="coupled vs decoupled: one controller, three plants",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("reports/compare"), help="report folder")
    p.add_argument(
        "--controller",
        action="append",
        default=None,
        help="controller, repeatable (default: pid, pdc and pdc-article)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        help="run length, s (default: two laps, 4 pi = 12.566 s)",
    )
    p.add_argument("--Ts", type=float, default=DEFAULT_TS_S, help="control period, s")
    p.add_argument(
        "--payload",
        type=float,
        default=None,
        metavar="KG",
        help="handle payload of the coupled twin, kg (default: the config's payload.mass, else 0)",
    )
    p.add_argument(
        "--backend",
        default="inline",
        choices=("inline", "processes", "batch"),
        help="where the runs execute",
    )
    add_twin_args(p)
    add_reference_args(p)
    p.set_defaults(
        func=_main, outputs=declare(*COMPARE_FILES, command="compare", legacy=COMPARE_LEGACY)
    )


def compare_specs(
    *,
    controllers: tuple[str, ...],
    twin: dict[str, Any],
    reference: dict[str, Any],
    Ts: float,
    duration: float,
) -> list[tuple[dict[str, Any], Any]]:
    """``(case, spec)`` for every controller x plant (x joint for the single-joint plants)."""
    from experiments.registry import JOINTS
    from experiments.spec import RunSpec
    from twin.config import TwinConfig

    defaults = TwinConfig().to_dict()
    patient = TwinConfig.from_dict(dict(twin)).patient
    # the bench carries the payload's and the counterweight's share of the inertia
    # (twin.config.PayloadConfig): coupled − bench is the cross-coupling alone; the patient's
    # arm acts at the handle: the bench (no handle) and the TS model carry none
    bench_twin = {s: dict(v) for s, v in twin.items()}
    bench_twin["patient"] = defaults["patient"]
    free_twin = {s: dict(v) for s, v in twin.items()} | {"patient": defaults["patient"]}
    out = []
    for ctrl in controllers:
        for plant in PLANTS:
            joints = JOINTS if plant != "coupled" else (None,)
            for joint in joints:
                spec = RunSpec(
                    plant=plant,
                    twin={} if plant == "ts" else bench_twin if plant == "bench" else free_twin,
                    reference=reference,
                    controller=ctrl,
                    Ts=Ts,
                    duration=duration,
                    joint=joint,
                )
                case = {"controller": ctrl, "plant": plant, "joint": joint}
                if patient.enabled:
                    case["patient"] = "none"
                out.append((case, spec))
        if patient.enabled:  # the coupled twin with the arm at the handle
            spec = RunSpec(
                plant="coupled",
                twin=twin,
                reference=reference,
                controller=ctrl,
                Ts=Ts,
                duration=duration,
            )
            case = {"controller": ctrl, "plant": "coupled", "joint": None}
            out.append((case | {"patient": patient.profile}, spec))
    return out


#: The patient column's text of a patient-free row, per plant (``compare --patient``).
NO_PATIENT: dict[str, str] = {
    "ts": "none (TS model: no twin, no arm)",
    "bench": "none (bench: no handle)",
    "coupled": "none (reference)",
}


def compare_table(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One line per (controller, plant): per-joint RMSE (deg), handle RMS (mm), failure text."""
    table: dict[tuple[str, str, str | None], dict[str, Any]] = {}
    for row in rows:
        c = row["case"]
        first = {"controller": c["controller"], "plant": c["plant"]}
        if "patient" in c:  # compare --patient: which rows carry the arm
            first["patient"] = c["patient"]
        line = table.setdefault(
            (c["controller"], c["plant"], c.get("patient")),
            first | {"failed": None, "rmse_deg": {}},
        )
        if row["status"] != "ok":
            line["failed"] = f"{row['status']}: {row['error']}"
            continue
        m = row["metrics"]
        if c["joint"] is None:
            line["rmse_deg"].update(m["joint_rmse_deg"])
            line["handle_rms_mm"] = m["handle_error_mm"]["rms_mm"]
            if c.get("patient") not in (None, "none"):
                line["peak_force_n"] = m["patient"]["peak_force_n"]
        else:
            line["rmse_deg"][c["joint"]] = m["joint_rmse_deg"][c["joint"]]
    return {"rows": list(table.values())}


def markdown(result: dict[str, Any]) -> str:
    """The comparison as a Markdown table."""
    from experiments.reports import markdown_table

    with_patient = any("patient" in r for r in result["rows"])
    header = ["controller", "plant", "RMSE q1 (deg)", "RMSE q12 (deg)", "handle RMS (mm)"]
    if with_patient:
        header[2:2] = ["patient"]
        header.append("peak force on the hand (N)")
    rows = []
    for r in result["rows"]:
        lead = [r["controller"], r["plant"]]
        if with_patient:
            p = r.get("patient", "none")
            lead.append(NO_PATIENT[r["plant"]] if p == "none" else p)
        if r["failed"]:
            rows.append([*lead, "failed", "failed", "—", *(["—"] if with_patient else [])])
            continue
        h = f"{r['handle_rms_mm']:.2f}" if "handle_rms_mm" in r else "—"
        e = r["rmse_deg"]
        line = [*lead, f"{e['q1']:.4f}", f"{e['q12']:.4f}", h]
        if with_patient:
            line.append(f"{r['peak_force_n']:.2f}" if "peak_force_n" in r else "—")
        rows.append(line)
    text = markdown_table(header, rows)
    if with_patient:
        text += (
            "\nThe patient's arm is strapped to the handle of the coupled twin only; the coupled "
            "row without it is its reference. The bench (one actuator and its crank, no handle) "
            "and the TS model (no twin) carry no arm: the arm loads both joints at once "
            "(J^T F, set by both joints' motion), so a single joint's share of it would be a "
            "replay of the coupled run, not a model.\n"
        )
    return text


def decomposition(out: Path, cases: list, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The command decomposition (:mod:`experiments.command_parts`) of every coupled,
    patient-free run that finished ok: ``{"rows": [{"controller", "window_s", "rms_ratio",
    "projection", "rms_counts"} or {"controller", "error"}]}``."""
    from experiments.command_parts import CommandPartsError, command_parts, shares
    from twin.record import RunRecord

    specs = {spec.hash: spec for _, spec in cases}
    out_rows: list[dict[str, Any]] = []
    for row in rows:
        c = row["case"]
        if c["plant"] != "coupled" or c.get("patient") not in (None, "none"):
            continue
        if row["status"] != "ok" or row["record"] is None:
            out_rows.append({"controller": c["controller"], "error": f"run {row['status']}"})
            continue
        rec = RunRecord.load(out / row["record"])
        lo, hi = row["window_s"]
        try:
            parts = command_parts(specs[row["hash"]], rec)
        except CommandPartsError as exc:
            out_rows.append({"controller": c["controller"], "error": str(exc)})
            continue
        sh = shares(parts, rec.t, tuple(rec.joint_names), start=lo, stop=hi)
        out_rows.append({"controller": c["controller"], "window_s": [lo, hi], **sh})
    return {"rows": out_rows}


def decomposition_markdown(result: dict[str, Any]) -> str:
    """The decomposition as a Markdown table: per controller and joint, each part's RMS over
    the command's RMS and (in parentheses) its signed share of the command's power."""
    from experiments.command_parts import PARTS
    from experiments.reports import markdown_table

    head = [
        "controller",
        "joint",
        "command RMS (counts)",
        "compensation",
        "feed-forward",
        "feedback",
    ]
    body = []
    for r in result["rows"]:
        if "error" in r:
            body.append([r["controller"], "—", "—", r["error"], "—", "—"])
            continue
        for j in r["rms_counts"]["command"]:
            cells = [f"{r['rms_ratio'][p][j]:.2f} ({r['projection'][p][j]:+.2f})" for p in PARTS]
            body.append([r["controller"], j, f"{r['rms_counts']['command'][j]:.1f}", *cells])
    return (
        "Command decomposition on the coupled twin over the scoring window: RMS(part) / "
        "RMS(command) and, in parentheses, mean(part · command) / mean(command²), the part's "
        "signed share of the command's power (the three sum to 1); experiments.command_parts.\n\n"
        + markdown_table(head, body)
    )


def _figures(out: Path, rows: list[dict[str, Any]], files: Any = None) -> None:
    """The comparison's figures (``files``: the folder's manifest; a figure name held by a file
    rehabtwin did not write is skipped, with a note on stderr)."""
    import sys

    from twin.record import RunRecord

    def mine(path: Path) -> bool:
        name = path.relative_to(out).as_posix()
        if files is None or not files.foreign([name]):
            if files is not None:
                files.claim(name)
            return True
        print(f"rehabtwin compare: {path} is not rehabtwin's; not overwritten", file=sys.stderr)
        return False

    import matplotlib.pyplot as plt

    from experiments import plots
    from experiments.plots import tracking_figure

    fig_dir = out / "figures"
    records: dict[str, dict[str, Any]] = {}
    for row in rows:
        if row["record"] is None:
            continue
        c = row["case"]
        level = records.setdefault(c["controller"], {})
        rec = RunRecord.load(out / row["record"])
        if c.get("patient") not in (None, "none"):  # the coupled twin with the arm: its own page
            name = f"tracking_{c['controller']}_coupled_{c['patient']}.png"
            if mine(fig_dir / name):
                title = f"coupled twin + {c['patient']} patient, {c['controller']}"
                tracking_figure(rec, fig_dir / name, title=title)
            continue
        if c["joint"] is None:
            level[c["plant"]] = rec
        else:
            level.setdefault(c["plant"], {})[c["joint"]] = rec
    for ctrl, levels in records.items():
        if "coupled" in levels and mine(fig_dir / f"tracking_{ctrl}_coupled.png"):
            tracking_figure(
                levels["coupled"],
                fig_dir / f"tracking_{ctrl}_coupled.png",
                title=f"coupled twin, ellipse, {ctrl}",
            )
        if len(levels) > 1 and mine(fig_dir / f"coupled_vs_decoupled_{ctrl}.png"):
            fig = plots.plot_coupled_vs_decoupled(
                levels,
                fig_dir / f"coupled_vs_decoupled_{ctrl}.png",
                title=f"coupled vs decoupled, {ctrl}",
            )
            plt.close(fig)


def _main(args: argparse.Namespace) -> int:
    from experiments.cli import reference_from_args, twin_from_args
    from experiments.store import FolderLock, OwnedFiles, ResultStore

    out: Path = args.out
    # bad input is refused here, before anything in OUT changes
    cases = compare_specs(
        controllers=tuple(args.controller or ("pid", "pdc", "pdc-article")),
        twin=twin_from_args(args, **{"payload.mass": args.payload}),
        reference=reference_from_args(args),
        Ts=args.Ts,
        duration=args.duration,
    )
    OwnedFiles(out, legacy=COMPARE_LEGACY).check(COMPARE_FILES, what="this comparison")
    ResultStore.check(out)  # a damaged rows file is refused before OUT changes
    _not_a_sweep(out)
    lock = FolderLock(out, command="compare").acquire()
    try:
        return _compare(args, out, cases, store_files=OwnedFiles(out, legacy=COMPARE_LEGACY))
    finally:
        lock.release()


def _not_a_sweep(out: Path) -> None:
    """Refuse a folder that holds a sweep's results (a comparison starts afresh: it would discard
    them).

    Raises
    ------
    FolderError
    """
    import json

    from experiments.store import FolderError

    if (out / "record.npz").exists() and (out / "config.json").exists():
        raise FolderError(
            f"{out} holds a run's folder (config.json, record.npz), which a comparison would "
            "replace; choose another --out"
        )
    path = out / "sweep.json"
    if not path.is_file():
        return
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        data = None
    if not (isinstance(data, dict) and data.get("command") == "compare"):
        raise FolderError(
            f"{out} holds a sweep's results (sweep.json), which a comparison would discard; "
            "choose another --out"
        )


def _compare(args: argparse.Namespace, out: Path, cases: list, store_files: Any) -> int:
    from experiments.cmd_sweep import write_summary
    from experiments.execute import execute
    from experiments.reports import write_json
    from experiments.store import ResultStore, now_iso
    from twin.record import atomic_write_text

    store_files.check(COMPARE_FILES, what="this comparison")  # again, under the lock
    store = ResultStore(out, records=True)
    store.clear()  # a comparison is computed afresh: nothing of an earlier one stays
    store_files.remove_previous()
    store_files.claim(*COMPARE_FILES)
    started = now_iso()
    by_hash = {spec.hash: case for case, spec in cases}
    write_json(
        out / "sweep.json",
        {
            "command": "compare",
            "cases": list(by_hash.values()),
            "specs": [s.to_dict() for _, s in cases],
            "hashes": list(by_hash),
        },
    )
    store.write_status("running", total=len(cases), done=0, started=started)
    try:
        for result in execute([s for _, s in cases], backend=args.backend):
            store.add(result, case=by_hash[result.spec.hash])
    except KeyboardInterrupt:
        store.write_status("interrupted", total=len(cases), done=len(store), started=started)
        raise
    rows = store.rows([s.hash for _, s in cases])
    table_data = compare_table(rows) | {
        "Ts_s": args.Ts,
        "duration_s": args.duration,
        "window_s": rows[0]["window_s"] if rows else None,
    }
    write_json(out / "compare.json", table_data)
    table = markdown(table_data)
    atomic_write_text(out / "compare.md", table)
    parts = decomposition(out, cases, rows)
    write_json(out / "decomposition.json", parts)
    atomic_write_text(out / "decomposition.md", decomposition_markdown(parts))
    write_summary(out, rows, [], files=store_files)
    _figures(out, rows, store_files)
    bad = [r for r in rows if r["status"] != "ok"]
    store.write_status(
        "ok" if not bad else "failed",
        reason=f"{len(bad)} of {len(rows)} runs failed or are invalid" if bad else None,
        total=len(rows),
        done=len(rows),
        started=started,
    )
    store_files.seal()
    print(table, end="")
    return 1 if bad else 0
