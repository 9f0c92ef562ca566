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
from array import array
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments import plots
from experiments.reports import markdown_table, write_json
from twin.record import atomic_write_text

__all__ = [
    "PERCENTILES",
    "REPORT_FILES",
    "MonteCarloSummary",
    "failing_draws",
    "flat_metrics",
    "percentile_table",
    "plot_columns",
    "summarise",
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


class MonteCarloSummary:
    """What the report needs of a sweep's rows, gathered a row at a time (:meth:`add`): per
    controller and plant the counts and one float array per metric (8 bytes per value), the
    failing draws; the rows themselves are not kept, so the report of any number of draws holds
    a few numbers per row.

    Parameters
    ----------
    parameters : sequence of str
        The swept dimensions (the values listed with each failing draw).
    """

    def __init__(self, parameters: Sequence[str] = ()) -> None:
        self.parameters = list(parameters)
        self.groups: dict[tuple[str, str], dict[str, Any]] = {}
        self.failing: list[dict[str, Any]] = []

    def add(self, row: Mapping[str, Any]) -> None:
        """Take one results row into the summary."""

        g = self.groups.setdefault(_group(row), {"n": 0, "ok": 0, "unknown": set(), "columns": {}})
        g["n"] += 1
        g["unknown"].add(str(row.get("case", {}).get("unknown", "none")))
        if row.get("status") == "ok":
            g["ok"] += 1
            for k, v in flat_metrics(row.get("metrics")).items():
                g["columns"].setdefault(k, array("d")).append(v)
        failing = _failing(row, self.parameters)
        if failing is not None:
            self.failing.append(failing)

    def table(self) -> dict[str, Any]:
        """The percentile table (:func:`percentile_table`)."""
        out: dict[str, Any] = {}
        for (ctrl, plant), g in sorted(self.groups.items()):
            stats = {}
            for k, vals in g["columns"].items():
                a = np.frombuffer(vals, dtype=float)
                a = a[np.isfinite(a)]
                if a.size == 0:
                    continue
                q = np.percentile(a, PERCENTILES)
                stats[k] = {f"p{p:g}": float(v) for p, v in zip(PERCENTILES, q, strict=True)}
                stats[k]["max"] = float(a.max())
            out[f"{ctrl} @ {plant}"] = {
                "controller": ctrl,
                "plant": plant,
                "n": g["n"],
                "ok": g["ok"],
                "not_told": sorted(g["unknown"]),
                "metrics": stats,
            }
        return out

    def failing_draws(self) -> list[dict[str, Any]]:
        """The failing draws (:func:`failing_draws`), in draw order."""
        return sorted(self.failing, key=_draw_order)

    def plants(self) -> list[str]:
        """The plants with at least one ``ok`` draw, sorted."""
        return sorted({plant for (_, plant), g in self.groups.items() if g["ok"]})

    def n_ok(self, plant: str) -> int:
        """The number of ``ok`` draws of one plant (every controller)."""
        return sum(g["ok"] for (_, p), g in self.groups.items() if p == plant)

    def columns(self, plant: str) -> dict[str, dict[str, np.ndarray]]:
        """``{controller: {metric: values over its ok draws}}`` for one plant."""
        return {
            ctrl: {k: np.frombuffer(v, dtype=float) for k, v in g["columns"].items()}
            for (ctrl, p), g in self.groups.items()
            if p == plant and g["ok"]
        }


def summarise(
    rows: Iterable[Mapping[str, Any]], parameters: Sequence[str] = ()
) -> MonteCarloSummary:
    """A :class:`MonteCarloSummary` of ``rows`` (read once, one at a time)."""
    summary = MonteCarloSummary(parameters)
    for r in rows:
        summary.add(r)
    return summary


def percentile_table(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """``{"<controller> @ <plant>": {"n", "ok", "not_told", "metrics": {key: {"p50", "p95",
    "p99", "max"}}}}``.

    Percentiles are over the ``ok`` rows (a failed or invalid run has no metric); ``n`` counts
    every draw of the group; ``not_told`` lists the rows' ``unknown`` columns (the swept values
    the controller was not told, :mod:`experiments.sweep_def`).
    """
    return summarise(rows).table()


def _failing(row: Mapping[str, Any], parameters: Sequence[str]) -> dict[str, Any] | None:
    """A row's entry in the failing draws, or None when it ran ``ok`` without a violation."""
    case = row.get("case", {})
    violations = [v.get("name") for v in (row.get("safety") or {}).get("violations", [])]
    if row.get("status") == "ok" and not violations:
        return None
    return {
        "draw": case.get("draw"),
        "controller": case.get("controller"),
        "plant": case.get("plant"),
        "status": row.get("status"),
        "reason": row.get("error"),
        "violations": violations,
        "values": {p: case.get(p) for p in parameters},
    }


def _draw_order(d: Mapping[str, Any]) -> tuple[int, str]:
    return (d["draw"] if d["draw"] is not None else -1, str(d["controller"]))


def failing_draws(
    rows: Iterable[Mapping[str, Any]], parameters: Sequence[str]
) -> list[dict[str, Any]]:
    """Draws that did not run ``ok`` or whose safety monitor flagged a violation, in draw order."""
    found = (_failing(r, parameters) for r in rows)
    return sorted((d for d in found if d is not None), key=_draw_order)


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.3e}"
    return f"{v:.4g}"


def markdown(
    table: Mapping[str, Any], failing: Sequence[Mapping[str, Any]], *, max_failing: int = 200
) -> str:
    """The report as Markdown (percentile table per controller, then the failing draws)."""

    parts = ["# Monte-Carlo robustness\n"]
    for name, g in table.items():
        parts.append(f"\n## {name}: {g['ok']} of {g['n']} draws ok\n\n")
        told = "; ".join(g.get("not_told", []))
        parts.append(f"Not told to the controller (its belief stays the base twin): {told}.\n\n")
        rows = [
            [k, *(_fmt(s[c]) for c in ("p50", "p95", "p99", "max"))]
            for k, s in sorted(g["metrics"].items())
        ]
        parts.append(markdown_table(["metric", "p50", "p95", "p99", "max"], rows))
    parts.append(f"\n## Failing draws ({len(failing)})\n\n")
    if not failing:
        parts.append("None: every draw ran ok without a safety violation.\n")
    else:
        shown = list(failing[:max_failing])
        params = sorted({p for d in shown for p in d["values"]})
        rows = [
            [
                d["draw"],
                d["controller"],
                d["status"],
                ", ".join(n for n in d["violations"] if n) or (d["reason"] or "")[:80],
                *(
                    _fmt(float(d["values"][p]))
                    if isinstance(d["values"].get(p), int | float)
                    else d["values"].get(p)
                    for p in params
                ),
            ]
            for d in shown
        ]
        parts.append(markdown_table(["draw", "controller", "status", "why", *params], rows))
        if len(failing) > max_failing:
            parts.append(f"\n… and {len(failing) - max_failing} more (robustness.json)\n")
    return "".join(parts)


def plot_distributions(
    rows: Iterable[Mapping[str, Any]],
    *,
    path: str | Path,
    metrics: Sequence[str] = FIGURE_METRICS,
    title: str | None = None,
) -> Any:
    """Box plots of ``metrics`` per controller over the ``ok`` rows (whiskers p1-p99), PNG.

    Returns the matplotlib Figure (saved atomically to ``path``).
    """
    by_ctrl: dict[str, dict[str, list[float]]] = {}
    n = 0
    for r in rows:
        if r.get("status") == "ok":
            n += 1
            cols = by_ctrl.setdefault(_group(r)[0], {})
            for k, v in flat_metrics(r.get("metrics")).items():
                cols.setdefault(k, []).append(v)
    columns = {c: {k: np.asarray(v, dtype=float) for k, v in m.items()} for c, m in by_ctrl.items()}
    return plot_columns(columns, path=path, metrics=metrics, title=title, n_ok=n)


def plot_columns(
    columns: Mapping[str, Mapping[str, np.ndarray]],
    *,
    path: str | Path,
    metrics: Sequence[str] = FIGURE_METRICS,
    title: str | None = None,
    n_ok: int,
) -> Any:
    """:func:`plot_distributions` from ``{controller: {metric: values}}`` (the ``ok`` draws'
    values, :meth:`MonteCarloSummary.columns`); ``n_ok``: the number of ok runs behind them
    (the title)."""

    ctrls = sorted(columns)
    shown = [m for m in metrics if any(m in cols for cols in columns.values())]
    with plots.plot_style():
        fig = plots.new_figure((3.2 * max(1, len(shown)), 3.4))
        axes = fig.subplots(1, max(1, len(shown)), squeeze=False)[0]
        for ax, m in zip(axes, shown, strict=False):
            data = [np.asarray(columns[c].get(m, np.empty(0)), dtype=float) for c in ctrls]
            bp = ax.boxplot(
                data,
                whis=(1, 99),
                patch_artist=True,
                widths=0.6,
                flierprops={"marker": ".", "markersize": 2, "alpha": 0.5},
            )
            for patch, c in zip(bp["boxes"], ctrls, strict=True):
                patch.set_facecolor(plots.controller_color(c))
                patch.set_alpha(0.6)
            ax.set_xticks(range(1, len(ctrls) + 1), ctrls)
            ax.set_ylabel(plots.axis_label(f"metrics.{m}"))
            lo = min((d.min() for d in data if d.size), default=0.0)
            hi = max((d.max() for d in data if d.size), default=0.0)
            ax.set_yscale("log" if lo > 0 and hi > 20 * lo else "linear")  # wide positive: log
        fig.suptitle(
            title or f"Monte-Carlo robustness: {n_ok} ok runs (box p25-p75, whiskers p1-p99)"
        )
    return plots.save_figure(fig, path)


def write_report(
    out: Path, rows: Iterable[Mapping[str, Any]] | MonteCarloSummary, parameters: Sequence[str]
) -> list[Path]:
    """Write ``robustness.md``, ``robustness.json`` and ``figures/mc_<plant>.png`` (module
    docstring) from the rows (read once) or their :class:`MonteCarloSummary`; returns the
    figure paths."""

    summary = rows if isinstance(rows, MonteCarloSummary) else summarise(rows, parameters)
    table = summary.table()
    failing = summary.failing_draws()
    write_json(
        out / "robustness.json",
        {"percentiles": list(PERCENTILES), "groups": table, "failing": failing},
    )
    atomic_write_text(out / "robustness.md", markdown(table, failing))
    figures = []
    for plant in summary.plants():
        path = out / "figures" / f"mc_{plant.replace('/', '_')}.png"
        plot_columns(summary.columns(plant), path=path, n_ok=summary.n_ok(plant))
        figures.append(path)
    return figures
