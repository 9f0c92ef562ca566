"""Sweep figures: a metric against one swept parameter (a line per controller or plant level)
and over a two-parameter grid (a heat map), failed, invalid and unsafe rows marked."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiments.plots.records import window_text
from experiments.plots.style import (
    LEVEL_COLORS,
    LEVEL_LABELS,
    axis_label,
    controller_color,
    new_figure,
    plot_style,
    save_figure,
    two_lines,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


# --------------------------------------------------------------------------------- sweeps
def _lookup(row: Mapping[str, Any], key: str) -> Any:
    """Value of ``key`` in a results row: ``row["case"][key]``, else a dotted path in the row."""
    case = row.get("case")
    if isinstance(case, Mapping) and key in case:
        return case[key]
    if key in row:
        return row[key]
    node: Any = row
    for part in key.split("."):
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            return None
    return node


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _row_ok(row: Mapping[str, Any]) -> bool:
    return row.get("status", "ok") == "ok"


def plot_sweep(
    rows: Sequence[Mapping[str, Any]],
    *,
    x: str,
    y: str,
    group: str = "controller",
    path: str | Path,
    title: str | None = None,
    xlabel: str | None = None,
    ylabel: str | None = None,
    logy: bool = False,
) -> Figure:
    """A metric against a swept parameter, one line per ``group`` value (controller), PNG.

    Parameters
    ----------
    rows : sequence of dict
        Result rows (``results.jsonl`` of a sweep: ``{"status", "case": {...}, "metrics": {...}}``)
        or flat dicts; ``x``, ``y`` and ``group`` are looked up in ``row["case"]`` first, then as
        dotted paths through the row (``"metrics.handle_error_mm.rms_mm"``).
    x, y, group : str
        Swept parameter, metric and the key whose values get one line each.
    path : str or Path
        PNG to write.
    title : str, optional
        First caption line.
    xlabel, ylabel : str, optional
        Axis labels (default :func:`axis_label` of ``x`` and ``y``, with units).
    logy : bool
        Logarithmic metric axis.

    Rows whose status is not ``"ok"`` (a failed run, or ``"invalid"``: a physics-validity bound
    violated) carry no metric to plot: they are marked as crosses on the x axis and counted in
    the legend, never drawn as a value.  A scored run that exceeded a safety limit
    (``row["safety"]["violations"]``) is ringed in red, the limits named in the legend.
    """
    if not rows:
        raise ValueError("no rows to plot")
    groups: dict[str, list[tuple[float, float]]] = {}
    bad: dict[str, list[tuple[float, str]]] = {}
    flagged: list[tuple[float, float]] = []
    flag_names: set[str] = set()
    for row in rows:
        xv = _number(_lookup(row, x))
        if xv is None:
            raise ValueError(f"row has no numeric {x!r}: {dict(row.get('case', row))}")
        g = str(_lookup(row, group))
        yv = _number(_lookup(row, y)) if _row_ok(row) else None
        if yv is None:
            bad.setdefault(g, []).append((xv, str(row.get("status", "no value"))))
        else:
            groups.setdefault(g, []).append((xv, yv))
            names = _violations(row)
            if names:
                flagged.append((xv, yv))
                flag_names.update(names)
    if not groups:
        raise ValueError(f"no row has a numeric {y!r} with status 'ok'")
    _refuse_repeated_x(rows, x, group)
    with plot_style():
        fig = new_figure((6.4, 4.2))
        ax = fig.add_subplot()
        for g in sorted(set(groups) | set(bad)):
            color = _group_color(group, g)
            pts = sorted(groups.get(g, []))
            if pts:
                xs, ys = np.array(pts).T
                ax.plot(xs, ys, "o-", color=color, lw=1.5, ms=4, label=f"{group} {g}")
            if g in bad:
                xs = [p[0] for p in bad[g]]
                statuses = sorted({p[1] for p in bad[g]})
                ax.plot(
                    xs,
                    np.zeros(len(xs)),
                    "x",
                    color=color,
                    ms=8,
                    mew=2,
                    clip_on=False,
                    transform=ax.get_xaxis_transform(),
                    label=f"{group} {g}: {len(xs)} {'/'.join(statuses)} (no metric)",
                )
        if flagged:
            fx, fy = np.array(flagged).T
            ax.plot(
                fx,
                fy,
                "o",
                ms=11,
                mfc="none",
                mec="#cc0000",
                mew=1.4,
                zorder=4,
                label=f"safety limit exceeded: {', '.join(sorted(flag_names))}",
            )
        if logy:
            ax.set_yscale("log")
        ax.margins(x=0.04)
        ax.set_xlabel(xlabel or axis_label(x))
        ax.set_ylabel(ylabel or axis_label(y))
        ax.legend(loc="best")
        fig.suptitle(two_lines(title, _rows_caption(rows, exclude=(x, group))))
        return save_figure(fig, path)


def _violations(row: Mapping[str, Any]) -> list[str]:
    """Names of the safety limits a result row's run exceeded (``row["safety"]["violations"]``)."""
    safety = row.get("safety")
    if not isinstance(safety, Mapping):
        return []
    return [
        str(v.get("name", "?")) for v in safety.get("violations") or [] if isinstance(v, Mapping)
    ]


def _group_color(group: str, value: str) -> str:
    """A plant level keeps its level colour; anything else is coloured as a controller name."""
    if group.split(".")[-1] == "plant" and value in LEVEL_COLORS:
        return LEVEL_COLORS[value]
    return controller_color(value)


def _refuse_repeated_x(rows: Sequence[Mapping[str, Any]], x: str, group: str) -> None:
    """A line per group needs one row per x: name the other varying parameters otherwise."""
    seen: dict[tuple[str, float | None], Mapping[str, Any]] = {}
    for row in rows:
        key = (str(_lookup(row, group)), _number(_lookup(row, x)))
        if key in seen:
            a, b = seen[key].get("case", {}), row.get("case", {})
            varying = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise ValueError(
                f"several rows at {x} = {key[1]:g} for {group} {key[0]!r}: the rows also vary "
                f"{varying or 'something outside case'}; filter them to one value, or plot the "
                "two parameters with plot_heatmap"
            )
        seen[key] = row


def _rows_caption(rows: Sequence[Mapping[str, Any]], exclude: Iterable[str]) -> str:
    """Caption of a sweep: Ts, duration and scoring window when every row's spec agrees."""
    specs = [r["spec"] for r in rows if isinstance(r.get("spec"), Mapping)]
    parts = []
    for key, fmt in (("plant", "{}"), ("Ts", "Ts = {:g} s"), ("duration", "duration {:.3g} s")):
        if key in exclude:
            continue
        vals = {s.get(key) for s in specs}
        if len(vals) == 1 and None not in vals:
            v = vals.pop()
            parts.append(LEVEL_LABELS.get(v, fmt.format(v)) if key == "plant" else fmt.format(v))
    wins = {
        tuple(r["window_s"])
        if isinstance(r.get("window_s"), Sequence) and len(r["window_s"]) == 2
        else (r["spec"].get("score_start"), r["spec"].get("score_stop"))
        for r in rows
        if isinstance(r.get("spec"), Mapping) or r.get("window_s") is not None
    }
    if len(wins) == 1:
        start, stop = wins.pop()
        if start is not None:
            parts.append(window_text((float(start), stop)))
    parts.append(f"{len(rows)} cases")
    return " · ".join(parts)


def plot_heatmap(
    rows: Sequence[Mapping[str, Any]],
    *,
    x: str,
    y: str,
    z: str,
    path: str | Path,
    title: str | None = None,
    zlabel: str | None = None,
    cmap: str = "viridis",
) -> Figure:
    """A metric ``z`` over a two-parameter grid ``(x, y)`` as a heat map with values, PNG.

    Cells with no ``"ok"`` row (failed or invalid runs) are drawn hatched grey and labelled by
    status; a grid point with several rows (e.g. two controllers) is refused, so filter first.
    Keys are looked up as in :func:`plot_sweep`.
    """
    if not rows:
        raise ValueError("no rows to plot")
    cells: dict[tuple[float, float], tuple[float | None, str]] = {}
    for row in rows:
        xv, yv = _number(_lookup(row, x)), _number(_lookup(row, y))
        if xv is None or yv is None:
            raise ValueError(f"row has no numeric {x!r} and {y!r}: {dict(row.get('case', row))}")
        if (xv, yv) in cells:
            raise ValueError(
                f"several rows at {x}={xv:g}, {y}={yv:g}; filter the rows to one per grid point "
                "(one controller, one plant)"
            )
        zv = _number(_lookup(row, z)) if _row_ok(row) else None
        cells[(xv, yv)] = (zv, str(row.get("status", "no value")))
    xs = sorted({k[0] for k in cells})
    ys = sorted({k[1] for k in cells})
    Z = np.full((len(ys), len(xs)), np.nan)
    for (xv, yv), (zv, _) in cells.items():
        if zv is not None:
            Z[ys.index(yv), xs.index(xv)] = zv
    if not np.isfinite(Z).any():
        raise ValueError(f"no row has a numeric {z!r} with status 'ok'")
    with plot_style():
        fig = new_figure((1.1 * len(xs) + 3.2, 0.7 * len(ys) + 2.4))
        ax = fig.add_subplot()
        ax.grid(False)
        masked = np.ma.masked_invalid(Z)
        im = ax.imshow(
            masked, origin="lower", aspect="auto", cmap=cmap, vmin=np.nanmin(Z), vmax=np.nanmax(Z)
        )
        ax.set_facecolor("0.85")
        mid = 0.5 * (np.nanmin(Z) + np.nanmax(Z))
        for (xv, yv), (zv, status) in cells.items():
            i, k = ys.index(yv), xs.index(xv)
            if zv is None:
                ax.text(k, i, status, ha="center", va="center", fontsize=7, color="0.2")
                ax.add_patch(_hatch(k, i))
            else:
                ax.text(
                    k,
                    i,
                    f"{zv:.3g}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if zv < mid else "black",
                )
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(axis_label(y))
        fig.colorbar(im, ax=ax, label=zlabel or axis_label(z))
        fig.suptitle(two_lines(title, _rows_caption(rows, exclude=(x, y))))
        return save_figure(fig, path)


def _hatch(k: int, i: int):
    from matplotlib.patches import Rectangle

    return Rectangle((k - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", edgecolor="0.55", lw=0)
