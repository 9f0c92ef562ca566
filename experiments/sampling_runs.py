"""``rehabtwin identify ts``: the evidence for the article's sampling period, as one report.

Evidence A and B come from :func:`identification.sampling.estimate_ts`.  Evidence D lives here
because it needs the controllers: the article's printed GWO costs (Table 5 ``RMS1_GWO`` = 0.7546
to 0.8117 deg; Table 7 ``RMS1_GWO`` / ``RMS2_GWO`` = 2.51-2.78 / 2.53-2.62 deg) against the same
quantities computed on the article's TS model with the article's own poles (Table 6 for E1,
Table 8 for E2) at candidate periods, each horizon fixed in seconds (one sine period = 200 s for
E1, two ellipse laps = 4 pi s for E2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from experiments.reports import markdown_table
from identification.reconstruction import load_printed
from identification.sampling import estimate_ts
from identification.ts_model import TSModel
from twin import constants as C
from twin.constants import PHYSICS_TIMESTEP
from twin.record import atomic_write_text

__all__ = ["TABLE_GRID", "run_ts_report", "table_evidence"]

#: Candidate periods (s) for the printed-table evidence.
TABLE_GRID: tuple[float, ...] = (0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05)


def table_evidence(
    grid: tuple[float, ...] = TABLE_GRID,
    *,
    e1_duration: float = 200.0,
    e2_duration: float = 4 * math.pi,
) -> list[dict[str, Any]]:
    """RMS_GWO of the article's poles on its TS model at each candidate Ts (both PDC laws).

    Horizons in seconds (``e1_duration``: one sine period, ``e2_duration``: two ellipse laps);
    :class:`experiments.tuning.TuningProtocol` derives the ticks at each Ts.

    Returns
    -------
    list of dict
        Per Ts and law: ``Ts``, ``law``, ``e1`` (Table 6 poles, sine), ``e2_q1`` and ``e2_q12``
        (Table 8 poles, ellipse), in deg.
    """
    from experiments.tuning import TuningProtocol, e1_cost, e2_cost

    printed = load_printed()
    p6 = np.asarray(printed["poles"]["table6"], dtype=float).reshape(1, -1)
    p8 = np.concatenate(
        [np.ravel(printed["poles"]["table8_q1"]), np.ravel(printed["poles"]["table8_q2"])]
    )[None]
    model = TSModel.article()
    rows = []
    for Ts in grid:
        for law in ("article", "feedforward"):
            proto = TuningProtocol(Ts=Ts, e1_duration=e1_duration, e2_duration=e2_duration, law=law)
            e1 = float(e1_cost(model, proto)(p6)[0])
            e2 = e2_cost(model, proto, per_joint=True)(p8)[0]
            rows.append(
                {"Ts": Ts, "law": law, "e1": e1, "e2_q1": float(e2[0]), "e2_q12": float(e2[1])}
            )
    return rows


def run_ts_report(
    out: Path | None,
    *,
    tables: bool = True,
    log: Any = print,
    grid: tuple[float, ...] = TABLE_GRID,
    e1_duration: float = 200.0,
    e2_duration: float = 4 * math.pi,
) -> dict[str, Any]:
    """Compute the evidence, print it and (with ``out``) write ``sampling_period.{md,json}``.

    ``grid``, ``e1_duration``, ``e2_duration``: the printed-table evidence (defaults: the
    article's horizons at :data:`TABLE_GRID`; shorter ones for tests)."""
    est = estimate_ts()
    md = ["# The article's sampling period", "", est.markdown(), ""]
    from identification.sampling import combine_bounds

    (lo, hi), why = combine_bounds(C.ARTICLE_TS_EVIDENCE_S)
    report: dict[str, Any] = {
        "Ts": est.Ts,
        "interval": list(est.interval),  # evidence A's spread, the rating's tolerance included
        "interval_evidence": [lo, hi],  # every bound combined (combine_bounds)
        "interval_rule": why,
        "assumed_Ts": C.ARTICLE_TS_ASSUMED_S,
        "assumed_inside_interval": bool(lo <= C.ARTICLE_TS_ASSUMED_S <= hi),
        "physics_timestep": PHYSICS_TIMESTEP,
        "evidence": est.evidence,
        "rated_speed": est.detail["rated_speed"],
        "free_run": est.detail["free_run"],
        "time_constant": {k: v for k, v in est.detail.items() if k.startswith("time_constant")},
    }
    if tables:
        rows = table_evidence(grid, e1_duration=e1_duration, e2_duration=e2_duration)
        report["tables"] = rows
        md += [
            "Printed GWO costs (Table 5 RMS1_GWO 0.7546-0.8117; Table 7 RMS1/RMS2_GWO "
            "2.51-2.78 / 2.53-2.62 deg) against the article's poles on its TS model:",
            "",
            markdown_table(
                ["Ts (s)", "law", "E1 Table 6 (deg)", "E2 q1 Table 8", "E2 q12 Table 8"],
                [
                    [
                        f"{r['Ts']:.3f}",
                        r["law"],
                        f"{r['e1']:.4f}",
                        f"{r['e2_q1']:.4f}",
                        f"{r['e2_q12']:.4f}",
                    ]
                    for r in rows
                ],
            ).rstrip("\n"),
            "",
        ]
    text = "\n".join(md) + "\n"
    log(text)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "sampling_period.md", text)
        atomic_write_text(
            out / "sampling_period.json", json.dumps(report, indent=2, default=float) + "\n"
        )
    return report
