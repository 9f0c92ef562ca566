"""Stop strategies compared over the patient fault campaign: driver off, short brake, category 1,
cause-aware (the default), each on the supervisor's two channels, and cause-aware on one.

Each strategy is one supervisor setting (:data:`STRATEGIES`) on the same campaign
(:class:`experiments.fault_campaign.Campaign`: fault kinds x controllers x seeded instants x
patient profiles); per strategy: the valid runs, the runs within every limit (hand force, speed
of robot-driven motion, workspace, the arm's joint loads:
:func:`experiments.fault_campaign.case_row`), the worst peak hand force, robot-driven and true
peak speed and travel after the fault, and the same over the patient events alone (spasm,
pull).

Usage (the README's table)::

    python -m experiments.stop_strategies --controller pdc --controller pid --n 4 \\
        --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025

(develop with ``--n 1 --controller pid``).  Prints the markdown table; exit 1 if a run failed.
``--out DIR`` also writes each strategy's rows, ``DIR/<strategy>.csv`` (the campaign's columns,
:func:`experiments.fault_campaign.csv_text`; ``python -m experiments.hazards`` reads one renamed
``faults.csv``); ``--table-from DIR`` prints the table of the CSVs found there (strategies run
apart, e.g. one ``--strategy`` per process), in :data:`STRATEGIES` order.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.cli import twin_from_args
from experiments.fault_campaign import PATIENT_FAULTS, Campaign, csv_text, run_campaign
from experiments.hazards import read_rows
from experiments.outputs import FolderError, Outputs
from experiments.store import preflight, writing
from twin.errors import ConfigError
from twin.record import atomic_write_text

__all__ = ["STRATEGIES", "strategy_rows", "strategy_table"]

#: Strategy -> the supervisor's settings (over its defaults: its own encoder, pwm_runaway on
#: one instant); the last row is the one-channel supervisor (the controller's encoder,
#: pwm_runaway over ``persist``), cause-aware.
STRATEGIES: dict[str, dict[str, Any]] = {
    "driver off (category 0)": {"reaction": "category", "stop_category": 0, "stop0": "open"},
    "short brake (category 0)": {"reaction": "category", "stop_category": 0, "stop0": "short"},
    "category 1": {"reaction": "category", "stop_category": 1, "stop0": "open"},
    "cause-aware": {"reaction": "cause"},  # the default
    "cause-aware, one channel": {
        "reaction": "cause",
        "own_encoder_counts": 0.0,
        "runaway_persist": None,
    },
}
_PATIENT_EVENTS = ("patient_spasm", "patient_pull")


def strategy_rows(
    *,
    controllers: Sequence[str],
    patients: Sequence[str],
    n_times: int,
    twin: Mapping[str, Any],
    strategies: Sequence[str] = tuple(STRATEGIES),
    backend: str = "batch",
) -> dict[str, list[dict[str, Any]]]:
    """Per strategy, the campaign's rows (:func:`experiments.fault_campaign.run_campaign`)."""

    out = {}
    for name in strategies:
        c = Campaign(
            controllers=tuple(controllers),
            faults=Campaign().faults + PATIENT_FAULTS,
            patients=tuple(patients),
            n_times=n_times,
            twin=dict(twin),
            supervisor=dict(STRATEGIES[name]),
        )
        out[name] = run_campaign(c, backend=backend)
    return out


def csv_name(strategy: str) -> str:
    """The file name of a strategy's rows: ``driver off (category 0)`` ->
    ``driver_off_category_0.csv``."""
    return re.sub(r"[^a-z0-9]+", "_", strategy.lower()).strip("_") + ".csv"


def rows_from(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """The strategies' rows from the CSVs ``--out`` wrote in ``folder`` (those present)."""
    out = {}
    for name in STRATEGIES:
        path = folder / csv_name(name)
        if path.is_file():
            out[name] = read_rows(path)
    return out


def _worst(rows: Sequence[Mapping[str, Any]], key: str) -> str:
    v = [float(r[key]) for r in rows if r["status"] == "ok" and np.isfinite(r[key])]
    return f"{max(v):.3g}" if v else "–"


def strategy_table(by_strategy: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """Markdown: per strategy, runs within limits (all / patient events / robot faults) and the
    worst peak hand force, robot-driven and true peak speed and travel (all runs, and the
    patient events)."""
    head = [
        "strategy",
        "within limits (all valid)",
        "robot faults",
        "patient events",
        "peak force max (N)",
        "robot-driven speed max (m/s)",
        "true peak speed max (m/s)",
        "travel max (mm)",
        "patient events: peak force / robot-driven speed / true peak speed / travel max",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, rows in by_strategy.items():
        ok = [r for r in rows if r["status"] == "ok"]
        pat = [r for r in ok if r["fault"] in _PATIENT_EVENTS]
        rob = [r for r in ok if r["fault"] not in _PATIENT_EVENTS]

        def frac(rs: Sequence[Mapping[str, Any]]) -> str:
            return f"{sum(bool(r['within_limits']) for r in rs)}/{len(rs)}"

        invalid = len(rows) - len(ok)
        cells = [
            name,
            frac(ok) + (f" ({invalid} invalid)" if invalid else ""),
            frac(rob),
            frac(pat),
            _worst(ok, "peak_force_N"),
            _worst(ok, "peak_robot_speed_mps"),
            _worst(ok, "peak_speed_mps"),
            _worst(ok, "travel_mm"),
            " / ".join(
                _worst(pat, k)
                for k in ("peak_force_N", "peak_robot_speed_mps", "peak_speed_mps", "travel_mm")
            ),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the strategies and print the table (module docstring)."""

    ap = argparse.ArgumentParser(
        prog="python -m experiments.stop_strategies",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--controller", action="append", default=None, choices=("pdc", "pid"))
    ap.add_argument("--n", type=int, default=1, help="fault instants per kind")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--strategy", action="append", default=None, choices=tuple(STRATEGIES))
    ap.add_argument("--out", type=Path, default=None, help="write DIR/<strategy>.csv")
    ap.add_argument("--table-from", type=Path, default=None, help="print the table of DIR's CSVs")
    ap.add_argument("--patients", nargs="+", default=None)
    args = ap.parse_args(argv)
    args.config = args.patient = None
    if args.table_from is not None:
        found = rows_from(args.table_from)
        if not found:
            print(f"error: no strategy CSV in {args.table_from}", file=sys.stderr)
            return 2
        sys.stdout.write(strategy_table(found))
        return 0
    if not args.patients:
        ap.error("--patients is required")
    strategies = args.strategy or tuple(STRATEGIES)
    outputs = (
        None
        if args.out is None
        else Outputs(
            args.out,
            tuple(csv_name(n) for n in strategies),
            command="stop_strategies",
            clean=False,
        )
    )
    try:
        preflight(outputs)  # a user's file of a strategy's name: refused before any run
        twin = twin_from_args(args, **{"payload.mass": 1.5})
        by = strategy_rows(
            controllers=args.controller or ("pid",),
            patients=args.patients,
            n_times=args.n,
            twin=twin,
            strategies=strategies,
        )
    except (ConfigError, FolderError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if outputs is not None:
        with writing(outputs):
            for name, rows in by.items():
                atomic_write_text(args.out / csv_name(name), csv_text(rows))
    sys.stdout.write(strategy_table(by))
    return 1 if any(r["status"] == "failed" for rows in by.values() for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
