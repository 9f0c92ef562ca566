"""Rows of results keyed by spec hash, without their wall time: what the backend-equality
tests compare (every backend must give the inline rows)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def rows_by_hash(results: Iterable[Any]) -> dict[str, dict[str, Any]]:
    """``{hash: row}`` of :class:`experiments.scoring.RunResult` objects, ``wall_s`` removed."""
    out = {}
    for r in results:
        row = r.row()
        row.pop("wall_s")
        out[row["hash"]] = row
    return out
