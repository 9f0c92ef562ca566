"""Monte-Carlo robustness report of a sweep: percentiles of every metric per controller, the
distribution figure, the failing draws.

:func:`write_report` is called by ``rehabtwin sweep`` for a Monte-Carlo sweep (``--mc N``) and
writes, next to ``summary.md``:

``robustness.md`` / ``robustness.json``
    Per controller (and plant): the number of draws, how many ran ``ok``, and for every numeric
    metric of the scoring window (``metrics.*`` of a row, per joint where the metric has one) the
    p50 / p95 / p99 / max over the ``ok`` draws (``numpy.percentile``, linear interpolation), then
    the failing draws: every draw that did not run ``ok`` (its status and reason) or whose safety
    monitor reported a violation (the names), with its drawn values.
``figures/mc_<plant>.png``
    The distribution of the main tracking metrics per controller (box: p25-p75 with the median,
    whiskers p1-p99, dots beyond), in the style of :mod:`experiments.plots`.

The shipped definition ``experiments/sweeps/robustness.toml`` (``rehabtwin sweep --preset
robustness``) draws the twin's uncertainty; see its comments for the intervals.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "PERCENTILES",
    "REPORT_FILES",
    "failing_draws",
    "flat_metrics",
    "percentile_table",
    "write_report",
]

#: The report's own files (a sweep folder claims them before writing).
REPORT_FILES: tuple[str, ...] = ("robustness.md", "robustness.json")

#: Percentiles reported (and ``max``).
PERCENTILES: tuple[float, ...] = (50.0, 95.0, 99.0)
#: Metrics drawn in the figure (dotted keys of :func:`flat_metrics`), when present.
FIGURE_METRICS: tuple[str, ...] = (
    "joint_rmse_deg.q1",
    "joint_rmse_deg.q12",
    "handle_error_mm.rms_mm",
    "max_abs_pwm",
)
_NOT_METRICS = ("duration_s", "start_s", "stop_s")


def flat_metrics(metrics: Mapping[str, Any] | None, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a row's ``metrics`` as dotted keys (lists indexed ``key[i]``)."""
    out: dict[str, float] = {}
    for key, value in (metrics or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flat_metrics(value, prefix=name + "."))
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                if isinstance(v, int | float) and not isinstance(v, bool):
                    out[f"{name}[{i}]"] = float(v)
        elif isinstance(value, int | float) and not isinstance(value, bool):
            if not prefix and key in _NOT_METRICS:
                continue
            out[name] = float(value)
    return out


def _group(row: Mapping[str, Any]) -> tuple[str, str]:
    case = row.get("case", {})
    plant = str(case.get("plant", "?"))
    if case.get("joint"):
        plant = f"{plant}/{case['joint']}"
    return str(case.get("controller", "?")), plant


def percentile_table(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """``{"<controller> @ <plant>": {"n", "ok", "not_told", "metrics": {key: {"p50", "p95",
    "p99", "max"}}}}``.

    Percentiles are over the ``ok`` rows (a failed or invalid run has no metric); ``n`` counts
    every draw of the group; ``not_told`` lists the rows' ``unknown`` columns (the swept values
    the controller was not told, :mod:`experiments.sweep_def`).
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(_group(r), []).append(r)
    out: dict[str, Any] = {}
    for (ctrl, plant), sel in sorted(groups.items()):
        ok = [r for r in sel if r.get("status") == "ok"]
        columns: dict[str, list[float]] = {}
        for r in ok:
            for k, v in flat_metrics(r.get("metrics")).items():
                columns.setdefault(k, []).append(v)
        stats = {}
        for k, vals in columns.items():
            a = np.asarray(vals, dtype=float)
            a = a[np.isfinite(a)]
            if a.size == 0:
                continue
            q = np.percentile(a, PERCENTILES)
            stats[k] = {f"p{p:g}": float(v) for p, v in zip(PERCENTILES, q, strict=True)}
            stats[k]["max"] = float(a.max())
        unknown = sorted({str(r.get("case", {}).get("unknown", "none")) for r in sel})
        out[f"{ctrl} @ {plant}"] = {
            "controller": ctrl,
            "plant": plant,
            "n": len(sel),
            "ok": len(ok),
            "not_told": unknown,
            "metrics": stats,
        }
    return out


def failing_draws(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[dict]:
    """Draws that did not run ``ok`` or whose safety monitor flagged a violation, in draw order."""
    out = []
    for r in rows:
        case = r.get("case", {})
        violations = [v.get("name") for v in (r.get("safety") or {}).get("violations", [])]
        if r.get("status") == "ok" and not violations:
            continue
        out.append({
            "draw": case.get("draw"),
            "controller": case.get("controller"),
            "plant": case.get("plant"),
            "status": r.get("status"),
            "reason": r.get("error"),
            "violations": violations,
            "values": {p: case.get(p) for p in parameters},
        })  # fmt: skip
    out.sort(key=lambda d: (d["draw"] if d["draw"] is not None else -1, str(d["controller"])))
    return out


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.3e}"
    return f"{v:.4g}"


def markdown(table: Mapping[str, Any], failing: Sequence[Mapping[str, Any]], *,
             max_failing: int = 200) -> str:  # fmt: skip
    """The report as Markdown (percentile table per controller, then the failing draws)."""
    from experiments.reports import markdown_table

    parts = ["# Monte-Carlo robustness\n"]
    for name, g in table.items():
        parts.append(f"\n## {name}: {g['ok']} of {g['n']} draws ok\n\n")
        told = "; ".join(g.get("not_told", []))
        parts.append(f"Not told to the controller (its belief stays the base twin): {told}.\n\n")
        rows = [[k, *(_fmt(s[c]) for c in ("p50", "p95", "p99", "max"))]
                for k, s in sorted(g["metrics"].items())]  # fmt: skip
        parts.append(markdown_table(["metric", "p50", "p95", "p99", "max"], rows))
    parts.append(f"\n## Failing draws ({len(failing)})\n\n")
    if not failing:
        parts.append("None: every draw ran ok without a safety violation.\n")
    else:
        shown = list(failing[:max_failing])
        params = sorted({p for d in shown for p in d["values"]})
        rows = [
            [d["draw"], d["controller"], d["status"],
             ", ".join(n for n in d["violations"] if n) or (d["reason"] or "")[:80],
             *(_fmt(float(d["values"][p])) if isinstance(d["values"].get(p), int | float)
               else d["values"].get(p) for p in params)]
            for d in shown
        ]  # fmt: skip
        parts.append(markdown_table(["draw", "controller", "status", "why", *params], rows))
        if len(failing) > max_failing:
            parts.append(f"\n… and {len(failing) - max_failing} more (robustness.json)\n")
    return "".join(parts)


def plot_distributions(
    rows: Sequence[Mapping[str, Any]],
    *,
    path: str | Path,
    metrics: Sequence[str] = FIGURE_METRICS,
    title: str | None = None,
) -> Any:
    """Box plots of ``metrics`` per controller over the ``ok`` rows (whiskers p1-p99), PNG.

    Returns the matplotlib Figure (saved atomically to ``path``).
    """
    from experiments import plots

    by_ctrl: dict[str, list[dict[str, float]]] = {}
    for r in rows:
        if r.get("status") == "ok":
            by_ctrl.setdefault(_group(r)[0], []).append(flat_metrics(r.get("metrics")))
    ctrls = sorted(by_ctrl)
    shown = [m for m in metrics if any(m in f for fs in by_ctrl.values() for f in fs)]
    with plots._style():
        fig = plots._figure((3.2 * max(1, len(shown)), 3.4))
        axes = fig.subplots(1, max(1, len(shown)), squeeze=False)[0]
        for ax, m in zip(axes, shown, strict=False):
            data = [np.asarray([f[m] for f in by_ctrl[c] if m in f]) for c in ctrls]
            bp = ax.boxplot(data, whis=(1, 99), patch_artist=True, widths=0.6,
                            flierprops={"marker": ".", "markersize": 2, "alpha": 0.5})  # fmt: skip
            for patch, c in zip(bp["boxes"], ctrls, strict=True):
                patch.set_facecolor(plots.controller_color(c))
                patch.set_alpha(0.6)
            ax.set_xticks(range(1, len(ctrls) + 1), ctrls)
            ax.set_ylabel(plots.axis_label(f"metrics.{m}"))
            lo = min((d.min() for d in data if d.size), default=0.0)
            hi = max((d.max() for d in data if d.size), default=0.0)
            ax.set_yscale("log" if lo > 0 and hi > 20 * lo else "linear")  # wide positive: log
        n = sum(len(v) for v in by_ctrl.values())
        fig.suptitle(title or f"Monte-Carlo robustness: {n} ok runs (box p25-p75, whiskers p1-p99)")
    return plots._save(fig, path)


def write_report(out: Path, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]
                 ) -> list[Path]:  # fmt: skip
    """Write ``robustness.md``, ``robustness.json`` and ``figures/mc_<plant>.png`` (module
    docstring); returns the figure paths."""
    from experiments.reports import write_json
    from twin.record import atomic_write_text

    table = percentile_table(rows)
    failing = failing_draws(rows, parameters)
    write_json(out / "robustness.json", {"percentiles": list(PERCENTILES), "groups": table,
                                         "failing": failing})  # fmt: skip
    atomic_write_text(out / "robustness.md", markdown(table, failing))
    figures = []
    plants = sorted({_group(r)[1] for r in rows if r.get("status") == "ok"})
    for plant in plants:
        sel = [r for r in rows if _group(r)[1] == plant]
        path = out / "figures" / f"mc_{plant.replace('/', '_')}.png"
        plot_distributions(sel, path=path)
        figures.append(path)
    return figures
