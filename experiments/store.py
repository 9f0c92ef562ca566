"""Where results go: a results store for many cases, a run folder for one run.

Results store (a sweep or compare folder)
-----------------------------------------
``results.jsonl``
    One JSON line per finished case, keyed by the spec hash::

        {"hash", "status", "error", "case": {"controller", "plant", "joint", "<dotted.param>": v},
         "spec": {...}, "window_s": [start, stop], "metrics": {...} | null,
         "safety": {...} | null, "record": "records/<hash>.npz" | null, "wall_s"}

    Each line is written with one ``write`` and flushed and fsynced before the next case is
    reported, so a kill loses at most the case in flight; a truncated last line (the kill came
    mid-write) is ignored on reading and cut off before the next append.  Re-running the same
    definition skips the hashes already present (resume).
``records/<hash>.npz``
    The case's run record (optional, ``--records``), written atomically before its row.
``sweep.json``, ``status.json``, ``summary.md``, ``summary.csv``, ``figures/*.png``
    Written by the command (atomically).

Run folder (one run)
--------------------
``config.json`` (the spec), ``status.json`` (``{"status": "running" | "ok" | "failed" |
"invalid", "reason", "spec_hash", "started", "finished"}``), ``metrics.json``, ``record.npz``
(partial for a failed run) and figures.  :meth:`RunFolder.begin` first removes the files an
earlier run left, so nothing of an earlier run looks current.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from experiments.reports import jsonable, write_json
from twin.record import read_rows

__all__ = ["RESULTS", "ResultStore", "RunFolder", "now_iso"]

#: File name of a store's rows.
RESULTS = "results.jsonl"


def now_iso() -> str:
    """UTC time, ISO 8601, seconds."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


class ResultStore:
    """Append-only rows keyed by spec hash in ``folder/results.jsonl``.

    Parameters
    ----------
    folder : path
        Created if missing.
    records : bool
        Save each case's record to ``records/<hash>.npz``.
    """

    def __init__(self, folder: str | os.PathLike[str], *, records: bool = False) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / RESULTS
        self.records = records
        self._rows: dict[str, dict[str, Any]] = {}
        self._load()

    # -------------------------------------------------------------- reading
    def reload(self) -> None:
        """Re-read the rows file: the rows a re-run would resume from (after an interrupt that
        may have landed between a row's write and its bookkeeping in memory)."""
        self._rows.clear()
        self._load()

    def _load(self) -> None:
        if not self.path.exists():
            return
        found = read_rows(self.path)  # the one reader of results.jsonl (twin.record)
        for row in found.rows:
            self._rows[row["hash"]] = row
        if found.tail == "unterminated":  # a complete last row without its newline still counts
            with open(self.path, "ab") as fh:
                fh.write(b"\n")
        elif found.tail == "truncated":  # cut the truncated line before the next append
            size = self.path.stat().st_size
            with open(self.path, "r+b") as fh:
                fh.truncate(size - found.tail_bytes)

    def __contains__(self, spec_hash: object) -> bool:
        return spec_hash in self._rows

    def __len__(self) -> int:
        return len(self._rows)

    def hashes(self) -> set[str]:
        """Hashes of the stored rows."""
        return set(self._rows)

    def rows(self, hashes: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """Stored rows (in ``hashes`` order when given; missing hashes are skipped)."""
        if hashes is None:
            return list(self._rows.values())
        return [self._rows[h] for h in hashes if h in self._rows]

    # -------------------------------------------------------------- writing
    def add(self, result: Any, *, case: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Append the row of a :class:`experiments.spec.RunResult` (and its record) durably."""
        record_path = None
        if self.records and result.record is not None:
            rel = f"records/{result.spec.hash}.npz"
            result.record.save(self.folder / rel)
            record_path = rel
        row = result.row(case=case, record=record_path)
        self.append(row)
        return row

    def append(self, row: Mapping[str, Any]) -> None:
        """Append one row as one line: written, flushed and fsynced."""
        line = json.dumps(row, sort_keys=True, default=jsonable, allow_nan=True) + "\n"
        with open(self.path, "ab") as fh:
            fh.write(line.encode("utf-8"))
            fh.flush()
            os.fsync(fh.fileno())
        self._rows[row["hash"]] = dict(row)

    def clear(self) -> None:
        """Forget every row (``--fresh``): the rows file and the records are removed."""
        self.path.unlink(missing_ok=True)
        rec = self.folder / "records"
        if rec.is_dir():
            for p in rec.glob("*.npz"):
                p.unlink()
        self._rows.clear()

    def write_status(self, status: str, **fields: Any) -> None:
        """Write ``status.json`` (atomically)."""
        write_json(self.folder / "status.json", {"status": status, "updated": now_iso()} | fields)


class RunFolder:
    """The report folder of one run (see the module docstring)."""

    #: Files a run writes; :meth:`begin` removes them first.
    OWNED: tuple[str, ...] = ("config.json", "status.json", "metrics.json", "record.npz")

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.started: str | None = None
        self.spec_hash: str | None = None

    def begin(self, spec: Any, *, figures: Iterable[str] = ()) -> None:
        """Remove an earlier run's files, write ``config.json`` and a ``running`` status."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for name in (*self.OWNED, *figures):
            (self.folder / name).unlink(missing_ok=True)
        for p in self.folder.glob("*.png"):
            p.unlink()
        self.started = now_iso()
        self.spec_hash = spec.hash
        write_json(self.folder / "config.json", spec.to_dict())
        self.status("running")

    def abort(self, reason: str) -> None:
        """The run could not start (bad input): remove an earlier run's files, status failed."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for name in self.OWNED:
            (self.folder / name).unlink(missing_ok=True)
        for p in self.folder.glob("*.png"):
            p.unlink()
        self.started = now_iso()
        self.status("failed", reason)

    def status(self, status: str, reason: str | None = None) -> None:
        """Write ``status.json``."""
        data = {
            "status": status,
            "reason": reason,
            "spec_hash": self.spec_hash,
            "started": self.started,
            "finished": None if status == "running" else now_iso(),
        }
        write_json(self.folder / "status.json", data)

    def finish(self, result: Any) -> None:
        """Write the record (partial for a failed run), ``metrics.json`` and the final status."""
        if result.record is not None:
            result.record.save(self.folder / "record.npz")
        write_json(
            self.folder / "metrics.json",
            {
                "status": result.status,
                "spec_hash": result.spec.hash,
                "window_s": list(result.window),
                "metrics": result.metrics,
                "safety": result.safety,
            },
        )
        self.status(result.status, result.reason)
