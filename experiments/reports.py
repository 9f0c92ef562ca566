"""Report folders: config, metrics and record of a run, written atomically; the Markdown, CSV
and JSON forms every report table is written in.  Figures are in :mod:`experiments.plots`."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from twin.record import atomic_write_bytes, atomic_write_text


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


def metric_start(duration: float) -> float:
    """Start (s) of the scored window of an ellipse run: the second lap (2 pi s on), or the second
    half of a run shorter than two laps."""
    return min(2 * np.pi, duration / 2)


# ------------------------------------------------------------------------------ result tables
def _fmt(value: Any, spec: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return format(value, spec)


def flat_row(row: dict[str, Any]) -> dict[str, Any]:
    """A results-store row flattened for tables and figures: the case columns, then
    ``status``, ``rmse_<joint>_deg``, ``handle_rms_mm``, ``peak_current_a``, ``max_abs_pwm``,
    ``saturated_fraction``, ``max_loop_gap_mm``, ``safety_valid`` and ``violations``."""
    m = row.get("metrics") or {}
    out: dict[str, Any] = dict(row.get("case") or {}) | {"hash": row["hash"]}
    out["status"] = row["status"]
    for joint, v in (m.get("joint_rmse_deg") or {}).items():
        out[f"rmse_{joint}_deg"] = v
    out["handle_rms_mm"] = (m.get("handle_error_mm") or {}).get("rms_mm")
    out["peak_current_a"] = m.get("peak_current_a")
    out["max_abs_pwm"] = m.get("max_abs_pwm")
    out["saturated_fraction"] = m.get("saturated_fraction")
    gap = m.get("max_loop_gap_m")
    out["max_loop_gap_mm"] = None if gap is None else gap * 1e3
    safety = row.get("safety") or {}
    out["safety_valid"] = safety.get("valid")
    out["violations"] = sorted({v["name"] for v in safety.get("violations", [])})
    out["error"] = row.get("error")
    return out


#: Columns of a results summary after the case parameters: (flat key, header, format).
SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("status", "status", "s"),
    ("rmse_q1_deg", "RMSE q1 (deg)", ".4f"),
    ("rmse_q12_deg", "RMSE q12 (deg)", ".4f"),
    ("handle_rms_mm", "handle RMS (mm)", ".2f"),
    ("peak_current_a", "peak current (A)", ".2f"),
    ("max_abs_pwm", "max abs PWM (counts)", ".0f"),
    ("saturated_fraction", "saturated (fraction)", ".3f"),
    ("max_loop_gap_mm", "max loop gap (mm)", ".3g"),
)


def summary_ids(parameters: list[str], *, draw: bool, unknown: bool) -> list[str]:
    """The leading columns of a results summary: the swept ``parameters``, ``draw`` (a
    Monte-Carlo sweep), controller, plant, joint, and ``unknown`` (the swept values the
    controller was not told) when the rows have it."""
    ids = [*parameters, *(["draw"] if draw else [])]
    ids += ["controller", "plant", "joint"]
    if unknown:
        ids.append("unknown")
    return ids


def summary_header(ids: list[str]) -> list[str]:
    """The header of a results summary with the leading columns ``ids``."""
    return ids + [h for _, h, _ in SUMMARY_COLUMNS] + ["safety flags"]


def summary_line(row: dict[str, Any], ids: list[str]) -> tuple[list[str], list[Any]]:
    """One row of a results summary: its Markdown cells and its raw CSV values."""
    f = flat_row(row)
    flags = ", ".join(f["violations"]) or ("—" if f["status"] == "ok" else "")
    if f["status"] != "ok":
        flags = f"{flags} {f['error'] or ''}".strip()
    cells = (
        [_fmt(f.get(k), "g") if k != "joint" else (f.get(k) or "both") for k in ids]
        + [_fmt(f.get(k), spec) for k, _, spec in SUMMARY_COLUMNS]
        + [flags]
    )
    raw = [f.get(k) for k in ids] + [f.get(k) for k, _, _ in SUMMARY_COLUMNS] + [flags]
    return cells, raw


def summary_table(
    rows: list[dict[str, Any]], parameters: list[str]
) -> tuple[list[str], list[list[str]], list[list[Any]]]:
    """Header, Markdown cells and raw CSV values of a results summary.

    One line per case: the swept ``parameters``, controller, plant, joint, then
    :data:`SUMMARY_COLUMNS` and the safety flags (violation names, or the error of a failed
    case); :func:`summary_line` gives one line (a sweep writes its summary a row at a time).
    """
    ids = summary_ids(
        parameters,
        draw=any("draw" in (r.get("case") or {}) for r in rows),
        unknown=any("unknown" in (r.get("case") or {}) for r in rows),
    )
    lines = [summary_line(r, ids) for r in rows]
    return summary_header(ids), [c for c, _ in lines], [r for _, r in lines]


def markdown_line(cells: list[Any]) -> str:
    """One line of a GitHub-flavoured Markdown table (:func:`markdown_table`), with its newline."""
    return "| " + " | ".join(str(v) for v in cells) + " |\n"


def csv_line(values: list[Any]) -> str:
    """One line of :func:`csv_table` (RFC 4180 quoting), with its newline."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()
