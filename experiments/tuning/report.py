"""Formatting of the tuning tables: Markdown/CSV/JSON output, convergence plot, protocol text."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from experiments.reports import csv_table, jsonable, markdown_table
from experiments.tuning.protocol import TuningProtocol
from twin.record import atomic_write_text


# ---------------------------------------------------------------------------- output
def article_row(table: tuple[tuple[float, ...], ...], i: int, n: int) -> tuple[float, ...]:
    """Row ``i`` (1-based) of an article table, or ``n`` NaNs where the table has no such row."""
    return table[i - 1] if 1 <= i <= len(table) else (float("nan"),) * n


def lyap_text(res: Any) -> str:
    """A table cell of an LMI stability result: ``proven``, or the largest pair radius."""
    if res.proven:
        return "proven"
    return f"none (max radius G_ij {res.max_pair_radius:.3g})"


def simulation_text(sim: dict[str, Any], joint: str) -> str:
    """A table cell of a twin run: its RMSE (deg) on ``joint``, or why it failed."""
    if sim.get("failed"):
        return "twin run failed"
    return format_number(sim["rmse_deg"][joint])


def lyap_detail(res: Any) -> dict[str, Any]:
    """The JSON record of an LMI stability result (proven, solver status, max pair radius)."""
    return {"proven": res.proven, "status": res.status, "max_pair_radius": res.max_pair_radius}


def format_number(x: float) -> str:
    """A table cell of a number with 4 decimals; ``n/a`` for None or non-finite."""
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.4f}"


def write_table(
    out: Path | None, stem: str, header: list[str], rows: list[list], data: dict
) -> str:
    """The table as Markdown; written with its CSV and ``data`` as JSON into ``out`` if given."""
    md = markdown_table(header, rows)
    if out is None:
        return md
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / f"{stem}.md", md)
    atomic_write_text(out / f"{stem}.csv", csv_table(header, rows))
    atomic_write_text(out / f"{stem}.json", json.dumps(data, indent=2, default=jsonable))
    return md


def protocol_text(p: TuningProtocol) -> str:
    """The tuning protocol in one paragraph (period, excitations, law, bounds, seeds,
    twin preset), for a report's header."""
    return (
        f"Protocol: Ts = {p.Ts} s; E1 sinusoid 45 deg / 0.005 Hz, N = {p.n_e1} ticks "
        f"({p.n_e1 * p.Ts:g} s); E2 ellipse Eq. 40 via IK, N = {p.n_e2} ticks "
        f"({p.n_e2 * p.Ts:g} s); start at rest on the reference; law = {p.law}, premise "
        f"u = {p.premise_u}; bounds {list(p.bounds)}; seed of setting i = {p.seed} + i; "
        f"twin preset {p.twin_preset!r}.\n"
    )
