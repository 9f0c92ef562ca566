"""Report folders: config, metrics and record of a run, written atomically; the Markdown, CSV
and JSON forms every report table is written in.  Figures are in :mod:`experiments.plots`."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from twin.record import RunRecord, atomic_write_bytes, atomic_write_text


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, default=jsonable) + "\n")


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    """A GitHub-flavoured Markdown table (cells as ``str(value)``)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def csv_table(header: list[str], rows: list[list[Any]]) -> str:
    """Comma-separated values with a header line (RFC 4180 quoting)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def jsonable(obj: Any) -> Any:
    """``json.dumps(default=...)`` hook: numpy arrays and scalars, paths."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def save_png(fig: Any, path: Path, *, dpi: int, **savefig_kw: Any) -> None:
    """Write a Matplotlib figure as PNG, atomically (the caller closes the figure)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **savefig_kw)
    atomic_write_bytes(path, buf.getvalue())


def plot_tracking(record: RunRecord, path: Path, *, title: str = "") -> Any:
    """Tracking figure of a run; moved to :func:`experiments.plots.plot_tracking` (kept here so
    existing callers work; new code imports it from :mod:`experiments.plots`)."""
    from experiments.plots import plot_tracking as _plot_tracking

    return _plot_tracking(record, path, title=title or None)


def metric_start(duration: float) -> float:
    """Start (s) of the scored window of an ellipse run: the second lap (2 pi s on), or the second
    half of a run shorter than two laps."""
    return min(2 * np.pi, duration / 2)
