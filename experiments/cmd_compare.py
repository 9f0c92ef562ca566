"""``rehabtwin compare``: coupled vs decoupled — one controller, one reference, three plants.

The article validated its controller only decoupled: each joint's reference (the ellipse of
Eq. 40 through IK) tracked by one actuator alone, on its TS model.  This command runs the same
controller and the same joint references on

1. ``ts``      — the TS fuzzy model of each joint (what the article simulated), one joint at once;
2. ``bench``   — the single-actuator bench twin (motor, gearbox, crank), one joint at once;
3. ``coupled`` — the closed-chain twin: both motors together, the parallelogram, the payload,

and tabulates joint RMSE (deg, second lap) and, for the coupled twin, the handle error (mm).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from experiments.controllers_registry import CONTROLLERS, make_controller
from experiments.reports import markdown_table, metric_start, write_json
from identification.ts_plant import TSPlant
from twin.config import PayloadConfig, TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import run_closed_loop
from twin.metrics import handle_error_mm, joint_rmse_deg
from twin.plant import MujocoPlant, SimulationError
from twin.record import atomic_write_text
from twin.references import ArrayReference, EllipseReference

PLANTS: tuple[str, ...] = ("ts", "bench", "coupled")
DEFAULT_TS = ARTICLE_TS_ASSUMED_S


def _single_joint_reference(ref: EllipseReference, j: int, duration: float, Ts: float):
    t = np.arange(0.0, duration + 3 * Ts, Ts / 10)
    return ArrayReference(t=t, q=ref.joint(t)[:, j], joint_names=("q1",))


def compare(
    *,
    controllers: tuple[str, ...] = ("pid", "pdc"),
    duration: float = 4 * np.pi,
    Ts: float = DEFAULT_TS,
    payload: float = 0.0,
) -> dict[str, Any]:
    """Run every controller on every plant along the ellipse's joint references.

    Returns
    -------
    dict
        ``rows``: one dict per (controller, plant) with ``rmse_deg`` per joint (second lap),
        ``handle_rms_mm`` (coupled only) and ``failed`` (the error text of an aborted run).
    """
    ref = EllipseReference()
    start = metric_start(duration)
    rows = []
    for name in controllers:
        for plant_name in PLANTS:
            row: dict[str, Any] = {"controller": name, "plant": plant_name, "failed": None}
            try:
                if plant_name == "coupled":
                    plant = MujocoPlant.from_scene(
                        "coupled", TwinConfig(payload=PayloadConfig(mass=payload))
                    )
                    ctrl = make_controller(
                        name, Ts=Ts, joint_names=plant.joint_names, reference=ref
                    )
                    rec = run_closed_loop(plant, ctrl, ref, duration=duration, Ts=Ts)
                    row["rmse_deg"] = joint_rmse_deg(rec, start=start)
                    row["handle_rms_mm"] = handle_error_mm(rec, start=start)["rms_mm"]
                else:
                    row["rmse_deg"] = {}
                    for j, joint in enumerate(ref.joint_names):
                        single = _single_joint_reference(ref, j, duration, Ts)
                        plant = (
                            TSPlant(Ts=Ts)
                            if plant_name == "ts"
                            else MujocoPlant.from_scene("bench")
                        )
                        ctrl = make_controller(name, Ts=Ts, joint_names=(joint,), reference=single)
                        rec = run_closed_loop(plant, ctrl, single, duration=duration, Ts=Ts)
                        row["rmse_deg"][joint] = joint_rmse_deg(rec, start=start)["q1"]
            except (SimulationError, FloatingPointError) as exc:
                row["failed"] = str(exc)
            rows.append(row)
    return {"Ts_s": Ts, "duration_s": duration, "metric_from_s": start, "payload_kg": payload,
            "rows": rows}  # fmt: skip


def markdown(result: dict[str, Any]) -> str:
    """The comparison as a Markdown table."""
    header = ["controller", "plant", "RMSE q1 (deg)", "RMSE q12 (deg)", "handle RMS (mm)"]
    rows = []
    for r in result["rows"]:
        if r["failed"]:
            rows.append([r["controller"], r["plant"], "failed", "failed", "—"])
            continue
        h = f"{r['handle_rms_mm']:.2f}" if "handle_rms_mm" in r else "—"
        e = r["rmse_deg"]
        rows.append([r["controller"], r["plant"], f"{e['q1']:.4f}", f"{e['q12']:.4f}", h])
    return markdown_table(header, rows)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    p = sub.add_parser(
        "compare",
        help="coupled vs decoupled: one controller, three plants",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("reports/compare"))
    p.add_argument("--controller", action="append", choices=sorted(CONTROLLERS),
                   help="repeatable; default pid and pdc")  # fmt: skip
    p.add_argument("--duration", type=float, default=4 * np.pi, help="s (default two laps)")
    p.add_argument("--Ts", type=float, default=DEFAULT_TS)
    p.add_argument(
        "--payload", type=float, default=0.0, help="handle payload on the coupled twin, kg"
    )
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    result = compare(
        controllers=tuple(args.controller or ("pid", "pdc")),
        duration=args.duration,
        Ts=args.Ts,
        payload=args.payload,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "compare.json", result)
    table = markdown(result)
    atomic_write_text(args.out / "compare.md", table)
    print(table, end="")
    return 0
