"""Rows of results keyed by spec hash, without their wall time: what the backend-equality
tests compare (every backend must give the inline rows)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def rows_by_hash(results: Iterable[Any]) -> dict[str, dict[str, Any]]:
    """``{hash: row}`` of :class:`experiments.spec.RunResult` objects, ``wall_s`` removed."""
    out = {}
    for r in results:
        row = r.row()
        row.pop("wall_s")
        out[row["hash"]] = row
    return out


def batch_records_equal_inline(specs: list[Any]) -> dict[str, Any]:
    """Run ``specs`` inline and on the batch backend and assert every batched case is ``ok`` with
    the inline record, channel by channel, bit for bit; returns the inline results by hash."""
    import numpy as np

    from experiments.execute import execute

    inline = {r.spec.hash: r for r in execute(specs, backend="inline")}
    batch = list(execute(specs, backend="batch"))
    assert len(batch) == len(specs)
    for r in batch:
        ref = inline[r.spec.hash]
        assert r.status == ref.status == "ok", (r.reason, ref.reason)
        assert set(r.record.channels) == set(ref.record.channels)
        for name, arr in ref.record.channels.items():
            np.testing.assert_array_equal(r.record[name], arr, err_msg=name)
    return inline
