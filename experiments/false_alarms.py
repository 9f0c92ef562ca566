"""False alarms of the safety supervisor: fault-free runs of every patient profile x controller x
stiff / compliant mode x seed, with the supervisor on; its trips and the margin of every check.

A fault-free run must never trip (a trip is a false alarm: the therapy stopped for nothing).
The margin of a check is the largest value / threshold it saw while armed
(``supervisor_worst``, :class:`twin.supervisor.Supervisor`): 1 is the threshold.

Usage (the README's table)::

    python -m experiments.false_alarms --duration 7 --seeds 3
    python -m experiments.false_alarms --duration 7 --seeds 3 \\
        --supervisor '{"own_encoder_counts": 0, "runaway_persist": null, "reaction": "category"}'

prints the markdown table: per controller and mode, the trips over the profiles' runs and the
worst margin per check with the run that shows it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from experiments.execute import execute
from experiments.spec import RunSpec
from twin.errors import ConfigError
from twin.patient import PROFILES
from twin.supervisor import CHECKS, SupervisorConfig, supervisor_summary

__all__ = ["MODES", "false_alarm_rows", "false_alarm_specs", "false_alarm_table"]

#: The therapy modes: the stiff position loop, and the compliant mode at the softest stiffness of
#: the patient campaign (``rehabtwin patient``: K = 200 N/m, B = 0.5 s x K).
MODES: dict[str, dict[str, Any] | None] = {
    "stiff": None,
    "compliant K=200": {"stiffness": 200.0, "damping": 100.0},
}
PATIENTS: tuple[str, ...] = tuple(p for p in PROFILES if p != "none")


def false_alarm_specs(
    *,
    controllers: Sequence[str] = ("pdc", "pid"),
    patients: Sequence[str] = PATIENTS,
    modes: Sequence[str] = tuple(MODES),
    seeds: Sequence[int] = (0, 1, 2),
    duration: float = 7.0,
    supervisor: dict[str, Any] | None = None,
    payload: float = 1.5,
) -> list[tuple[dict[str, Any], RunSpec]]:
    """``[(case, spec)]``: each a fault-free run with the supervisor (default settings)."""
    out = []
    for ctrl in controllers:
        for mode in modes:
            for p in patients:
                for seed in seeds:
                    spec = RunSpec(
                        controller=ctrl,
                        duration=duration,
                        twin={"payload": {"mass": payload}, "patient": {"profile": p}},
                        supervisor=dict(supervisor or {}),
                        compliance=MODES[mode],
                        seed=seed,
                    )
                    case = {"controller": ctrl, "mode": mode, "patient": p, "seed": seed}
                    out.append((case, spec))
    return out


def false_alarm_rows(
    cases: list[tuple[dict[str, Any], RunSpec]], *, backend: str = "batch"
) -> list[dict[str, Any]]:
    """Run the cases; per case: ``status``, ``tripped``, ``reason``, ``trip_s`` and ``worst``
    (check -> largest value / threshold while armed)."""

    by_hash = {spec.hash: (i, case) for i, (case, spec) in enumerate(cases)}
    rows: list[tuple[int, dict[str, Any]]] = []
    for res in execute([s for _, s in cases], backend=backend):
        i, case = by_hash[res.spec.hash]
        row: dict[str, Any] = dict(case, status=res.status)
        if res.status == "ok" and res.record is not None:
            s = supervisor_summary(res.record) or {}
            worst = np.asarray(res.record["supervisor_worst"], dtype=float)[-1]
            row |= {
                "tripped": bool(s.get("tripped")),
                "reason": s.get("reason"),
                "trip_s": s.get("trip_time_s"),
                "worst": {c: float(v) for c, v in zip(CHECKS, worst, strict=True)},
            }
        rows.append((i, row))
    return [r for _, r in sorted(rows, key=lambda x: x[0])]


def false_alarm_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per controller x mode the trips / runs (and their reasons) and the worst margin
    of each check over the profiles and seeds (with its profile)."""

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["mode"]), []).append(r)
    head = ["controller", "mode", "runs", "trips", *CHECKS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (ctrl, mode), rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        trips = [r for r in ok if r["tripped"]]
        why = ", ".join(f"{r['patient']} {r['reason']} {r['trip_s']:.3f} s" for r in trips)
        bad = "" if len(ok) == len(rs) else f" ({len(rs) - len(ok)} not ok)"
        cells = [ctrl, mode, f"{len(ok)}{bad}", f"{len(trips)}" + (f" ({why})" if why else "")]
        for c in CHECKS:
            w = max(ok, key=lambda r: r["worst"][c], default=None)
            cells.append("–" if w is None else f"{w['worst'][c]:.2f} ({w['patient']})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the false-alarm table (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m experiments.false_alarms", description=__doc__)
    ap.add_argument("--duration", type=float, default=7.0, help="run length, s (default 7)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per case (default 3)")
    ap.add_argument(
        "--supervisor",
        default="{}",
        help="the supervisor's settings as JSON (default '{}': its defaults), e.g. "
        "'{\"own_encoder_counts\": 0}' for the one-channel supervisor",
    )
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.seeds >= 1):
        print("error: --duration must be > 0 s and --seeds >= 1", file=sys.stderr)
        return 2
    try:
        settings = json.loads(args.supervisor)
        SupervisorConfig.from_dict(settings)
    except (json.JSONDecodeError, ConfigError) as exc:
        print(f"error: --supervisor: {exc}", file=sys.stderr)
        return 2
    specs = false_alarm_specs(duration=args.duration, seeds=range(args.seeds), supervisor=settings)
    rows = false_alarm_rows(specs)
    sys.stdout.write(false_alarm_table(rows))
    bad = sum(r["status"] != "ok" or r["tripped"] for r in rows)
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
