"""Where results go: a results store for many cases, a run folder for one run.

Results store (a sweep or compare folder)
-----------------------------------------
``results.jsonl``
    One JSON line per finished case, keyed by the spec hash::

        {"hash", "status", "error", "case": {"controller", "plant", "joint", "<dotted.param>": v},
         "spec": {...}, "window_s": [start, stop], "metrics": {...} | null,
         "safety": {...} | null, "record": "records/<hash>.npz" | null, "wall_s"}

    Each line (or each finished chunk's lines, :meth:`ResultStore.add_many`) is written with one
    ``write`` and flushed and fsynced before the next case is reported, so a kill loses at most
    the cases in flight; a truncated last line (the kill came
    mid-write) is ignored on reading and cut off before the next append.  Re-running the same
    definition skips the hashes already present (resume).
``records/<hash>.npz``
    The case's run record (optional, ``--records``), written atomically before its row.
``sweep.json``, ``status.json``, ``summary.md``, ``summary.csv``, ``figures/*.png``
    Written by the command (atomically).  ``sweep.json`` holds the definition and the spec
    hashes of its cases: a folder belongs to ONE definition (another one is refused unless the
    command is told to start it there), and a reader shows only the rows of those hashes.

Run folder (one run)
--------------------
``config.json`` (the spec), ``status.json`` (``{"status": "running" | "ok" | "failed" |
"invalid", "reason", "spec_hash", "started", "finished", "pid", "pid_start", "host"}``),
``metrics.json``, ``record.npz`` (partial for a failed run) and figures.

Files are safe
--------------
* Every folder a command writes keeps a manifest, ``.rehabtwin-files.json``: the names it wrote
  and their SHA-256.  A re-run removes only the files the manifest lists whose content is still
  what was written (so nothing of an earlier run looks current); it never deletes, and never
  overwrites, a file it did not write: such a file where a command would write is refused
  before anything changes (:class:`FolderError`).  A folder written before manifests existed
  is recognised by its own status file and adopted.
* One writer at a time: :class:`FolderLock` holds ``fcntl.flock`` on ``.rehabtwin.lock``; a
  second writer fails at once with one line naming the holder's pid.  The kernel drops the
  lock when its process dies, so a killed writer leaves no stale lock.
* A ``running`` status carries the writer's pid, its start time and the host;
  :func:`read_status` reads a ``running`` status whose writer is gone as ``interrupted``.
* Bad input is refused before a command touches its folder: commands validate first, then
  lock, check the manifest and write.
* Every command writes through ONE helper (:func:`writing`, declared by :class:`Outputs`; see
  ``docs/assembly.md``, "Writing a command's files"): the CLI checks the declaration before the
  command runs (:func:`preflight`: ``--out`` a writable folder, no foreign file where the
  command writes, no other writer), and every atomic write
  (:func:`twin.record.atomic_writer`) into a folder being written is listed in its manifest
  with its SHA-256 the moment it lands, so a killed writer's manifest vouches for what it
  wrote; an entry without a digest (claimed, never written) never lets a file of that name be
  removed or overwritten.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import os
import weakref
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from experiments.outputs import FolderError, Outputs, declare
from experiments.provenance import produced_by
from experiments.reports import jsonable, write_json
from twin import record as _record
from twin.errors import RehabTwinError
from twin.record import (
    RowsReader,
    atomic_write_text,
    atomic_writer,
    process_identity,
    status_with_liveness,
)

__all__ = [
    "LOCK",
    "MANIFEST",
    "RESULTS",
    "FolderBusyError",
    "FolderError",
    "FolderLock",
    "Outputs",
    "OwnedFiles",
    "ResultStore",
    "RunFolder",
    "check_out",
    "declare",
    "now_iso",
    "preflight",
    "read_status",
    "writing",
]

#: File name of a store's rows.
RESULTS = "results.jsonl"
#: The manifest of the files rehabtwin wrote in a folder.
MANIFEST = ".rehabtwin-files.json"
#: The lock file of a folder's writer.
LOCK = ".rehabtwin.lock"


class FolderBusyError(RehabTwinError, RuntimeError):
    """Another process is writing the folder (it holds the folder's lock)."""


def _sha256(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


#: The folders being written by this process whose manifests follow every atomic write into
#: them (:meth:`OwnedFiles.track`), by resolved folder path.
_TRACKED: weakref.WeakValueDictionary[str, OwnedFiles] = weakref.WeakValueDictionary()


def _tracked_for(path: Path) -> tuple[OwnedFiles, str] | None:
    """The tracked manifest whose folder holds ``path`` and the name in it (the innermost
    folder), or None."""
    if not _TRACKED:
        return None
    resolved = path.parent.resolve() / path.name
    best: tuple[OwnedFiles, str] | None = None
    for folder, files in list(_TRACKED.items()):
        try:
            name = resolved.relative_to(folder).as_posix()
        except ValueError:
            continue
        if best is None or len(name) < len(best[1]):
            best = (files, name)
    return best


def _before_write(path: Path, tmp: Path) -> None:
    """:data:`twin.record.BEFORE_REPLACE` hook: refuse to replace a foreign file in a folder
    this process is writing (the last line of defence behind :func:`preflight`)."""
    hit = _tracked_for(path)
    if hit is not None:
        hit[0]._guard(hit[1])
        hit[0]._landing(hit[1], Path(tmp))


def _after_write(path: Path) -> None:
    """:data:`twin.record.AFTER_REPLACE` hook: list the file just written, with its digest."""
    hit = _tracked_for(path)
    if hit is not None:
        hit[0]._written(hit[1])


_record.BEFORE_REPLACE.append(_before_write)
_record.AFTER_REPLACE.append(_after_write)


def _is_marker(path: Path) -> bool:
    """Whether ``path`` is a status file rehabtwin wrote before manifests existed: a JSON object
    with ``status`` and ``updated`` or ``spec_hash`` (a run's or a sweep's ``status.json``), or
    ``paper``'s section record (``sections/<name>.json`` naming ``section`` = ``<name>`` and its
    ``inputs``)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(data, dict) or "status" not in data:
        return False
    if "updated" in data or "spec_hash" in data:
        return True
    return data.get("section") == path.stem and "inputs" in data


class OwnedFiles:
    """The manifest of what rehabtwin wrote in ``folder`` (module docstring, "Files are safe").

    Names are relative to the folder (``"figures/sweep_coupled.png"``).  Each maps to the
    SHA-256 of the content written, or None while the name is claimed but not written yet (or a
    results store's rows file, which grows by appends).  A name with no digest vouches for no
    content: a file of that name found later is not removed or overwritten
    (:meth:`foreign` counts it as foreign) unless it is a rows file that reads as one.  The
    manifest also records which command wrote each name (``writers``): a command's re-run
    removes only its own earlier files (:meth:`remove_previous`).

    Parameters
    ----------
    folder : path
    legacy : sequence of str
        Names a folder written before manifests existed holds as its own, adopted (with their
        digests as found) when the folder has no manifest and ``legacy_marker`` (a status
        file) says rehabtwin wrote it.
    legacy_marker : str
        The status file (a glob pattern allowed) that marks such a folder (``status.json``;
        ``paper``'s ``sections/*.json``), :func:`_is_marker`.
    writer : str
        The command writing now (recorded beside each name it claims or writes).
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        *,
        legacy: Iterable[str] = (),
        legacy_marker: str = "status.json",
        writer: str | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / MANIFEST
        self.writer = writer
        self.writers: dict[str, str] = {}
        self.pending: dict[str, str] = {}  # name -> digest of a content landing now
        self.files: dict[str, str | None] = self._read(tuple(legacy), legacy_marker)
        self._auto = False  # list every new file written (writing()), not only claimed names
        self._forced: set[str] = set()  # names this run may replace whoever wrote them
        self._on_first_write: Any = None  # writing(): clean and claim at the first write

    def _read(self, legacy: tuple[str, ...], marker: str) -> dict[str, str | None]:
        if self.path.is_file():
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
                files = data["files"]
                if not isinstance(files, dict):
                    raise TypeError
            except (OSError, ValueError, KeyError, TypeError):
                raise FolderError(
                    f"{self.path} is not a rehabtwin manifest (damaged?); remove it, or write "
                    "to another folder"
                ) from None
            writers = data.get("writers")
            if isinstance(writers, dict):
                self.writers = {str(k): str(v) for k, v in writers.items()}
            pending = data.get("pending")
            if isinstance(pending, dict):
                self.pending = {str(k): str(v) for k, v in pending.items() if isinstance(v, str)}
            return {str(k): (v if isinstance(v, str) else None) for k, v in files.items()}
        if legacy and any(_is_marker(p) for p in self._expand_in(marker)):
            out: dict[str, str | None] = {}  # the marker vouches: the legacy names adopted
            for name in legacy:
                matches = self.folder.glob(name) if "*" in name else [self.folder / name]
                for p in matches:
                    if p.is_file():  # adopted as found
                        out[p.relative_to(self.folder).as_posix()] = _sha256(p)
            return out
        return {}

    def _expand_in(self, pattern: str) -> list[Path]:
        """The existing files ``pattern`` (a name or glob) names in the folder."""
        if any(c in pattern for c in "*?["):
            return sorted(p for p in self.folder.glob(pattern) if p.is_file())
        p = self.folder / pattern
        return [p] if p.is_file() else []

    def owns(self, name: str) -> bool:
        """Whether ``name`` is a file rehabtwin wrote here (listed in the manifest)."""
        return name in self.files

    def _vouched(self, name: str, p: Path) -> bool:
        """Whether the existing file ``p`` (listed as ``name``) is still what rehabtwin wrote."""
        digest = self.files.get(name)
        if digest is None:
            if name.rsplit("/", 1)[-1] in self.APPEND_ONLY:  # a rows file: its first row vouches
                try:
                    with open(p, "rb") as fh:
                        first = json.loads(fh.readline() or b'{"hash": ""}')
                except (OSError, ValueError):
                    return False
                return isinstance(first, dict) and "hash" in first
            if name in self.pending:  # its first content was landing when the writer died
                return p.is_file() and _sha256(p) == self.pending[name]
            return False  # claimed, never sealed (a killed writer): content unknown
        return p.is_file() and _sha256(p) in (digest, self.pending.get(name))

    def _expand(self, names: Iterable[str]) -> list[str]:
        """Names with glob patterns (``figures/*.png``, ``runs/**/*``) expanded to the existing
        files they match."""
        out: list[str] = []
        for n in names:
            if any(c in n for c in "*?["):
                out += sorted(
                    p.relative_to(self.folder).as_posix()
                    for p in self.folder.glob(n)
                    if p.is_file() and p.name not in (MANIFEST, LOCK)
                )
            else:
                out.append(n)
        return list(dict.fromkeys(out))

    def foreign(self, names: Iterable[str]) -> list[str]:
        """Those of ``names`` (glob patterns allowed) that exist in the folder and are not
        rehabtwin's as written: not in the manifest, changed since it was sealed (edited by
        hand), or listed without a digest (content no manifest vouches for)."""
        out: list[str] = []
        if not self.folder.is_dir():
            return out
        for n in self._expand(names):
            p = self.folder / n
            if not p.exists() or n in self._forced:
                continue
            if n not in self.files or not self._vouched(n, p):
                out.append(n)
        return out

    def check(self, names: Iterable[str], *, what: str = "this command") -> None:
        """Refuse (before anything changes) when a file ``what`` would write is foreign.

        Raises
        ------
        FolderError
            Naming the first foreign file.
        """
        bad = self.foreign(names)
        if bad:
            raise FolderError(
                f"{self.folder}/{bad[0]} was not written by rehabtwin, or was changed since (see "
                f"the folder's manifest {MANIFEST}); {what} would overwrite it: move it away or "
                "choose another --out"
                + (f" ({len(bad) - 1} more such file(s))" if len(bad) > 1 else "")
            )

    def remove_previous(self, *, keep: Iterable[str] = (), writer: str | None = None) -> list[str]:
        """Remove the files an earlier run wrote (still as written: the manifest's digest
        matches), except ``keep``; with ``writer``, only the files that command wrote (or whose
        writer the manifest does not name).  Returns the names removed.  A listed file whose
        content changed since, or that the manifest holds no digest for, is left alone (and
        forgotten)."""
        keep = set(keep)
        removed = []
        for name, digest in list(self.files.items()):
            if name in keep or name in (MANIFEST, LOCK):
                continue
            if writer is not None and self.writers.get(name, writer) != writer:
                continue
            p = self.folder / name
            if p.is_file() and digest is not None and self._vouched(name, p):
                p.unlink()
                removed.append(name)
            self.files.pop(name, None)
            self.writers.pop(name, None)
        self._write()
        return removed

    def claim(self, *names: str) -> None:
        """List ``names`` as this run's (before they are written).  A name already listed keeps
        its digest until it is written again (:meth:`track` records the new one as it lands),
        so a kill before the write leaves the earlier content vouched for."""
        new = [n for n in names if n not in self.files]
        for n in new:
            self.files[n] = None
        changed = bool(new)
        if self.writer is not None:
            for n in names:
                if self.writers.get(n) != self.writer:
                    self.writers[n] = self.writer
                    changed = True
        if changed or not self.path.exists():
            self._write()
        self.track()

    def track(self, *, auto: bool = False, force: Iterable[str] = ()) -> None:
        """Follow every atomic write into the folder from now on: a listed name gets its digest
        as it lands; with ``auto``, every new file is listed too, and a foreign file is never
        replaced (the write fails with :class:`FolderError`), except the names in ``force``."""
        self._auto = self._auto or auto
        self._forced |= set(force)
        _TRACKED[str(self.folder.resolve())] = self

    def untrack(self) -> None:
        """Stop following writes (:meth:`seal` does)."""
        key = str(self.folder.resolve()) if self.folder.exists() else None
        if key is not None and _TRACKED.get(key) is self:
            del _TRACKED[key]

    def _start(self) -> None:
        """Run the pending start of :func:`writing` (its clean and claim) once, before the first
        file lands: a command that fails before writing leaves the folder as it was."""
        start, self._on_first_write = self._on_first_write, None
        if start is not None:
            start()

    def _guard(self, name: str) -> None:
        if name not in (MANIFEST, LOCK):
            self._start()
        if not self._auto or name in (MANIFEST, LOCK) or name in self._forced:
            return
        p = self.folder / name
        if p.exists() and (
            name not in self.files or (self.files[name] is not None and not self._vouched(name, p))
        ):
            raise FolderError(
                f"{p} was not written by rehabtwin, or was changed since (see the folder's "
                f"manifest {MANIFEST}); it is left as it was: move it away or choose another --out"
            )

    def _landing(self, name: str, tmp: Path) -> None:
        """Before ``name`` is replaced by ``tmp``: list ``tmp``'s digest as pending (the manifest
        then vouches for the old content and the new, whenever a kill comes)."""
        if name in (MANIFEST, LOCK) or (name not in self.files and not self._auto):
            return
        digest = _sha256(tmp)
        if digest is None:  # the temporary file is unreadable: nothing to vouch for
            return
        self.files.setdefault(name, None)
        self.pending[name] = digest
        if self.writer is not None:
            self.writers[name] = self.writer
        self._write()

    def _written(self, name: str) -> None:
        """After ``name`` landed: its pending digest is its digest (written with the next
        manifest; until then the manifest on disk vouches for it as pending)."""
        if name in self.pending:
            self.files[name] = self.pending.pop(name)

    #: Files that grow by appends (a results store's rows): listed, never sealed to a digest.
    APPEND_ONLY: tuple[str, ...] = (RESULTS,)

    def seal(self, *, new: Iterable[str] = ()) -> None:
        """Record the content of every listed file (what a later run may remove), list ``new``
        (files this run created without an atomic write) and stop following writes."""
        self.untrack()
        for name in new:
            self.files.setdefault(name, None)
            if self.writer is not None:
                self.writers[name] = self.writer
        for name in list(self.files):
            p = self.folder / name
            if p.is_file():
                self.files[name] = None if name in self.APPEND_ONLY else _sha256(p)
            else:
                self.files.pop(name)
                self.writers.pop(name, None)
        self.pending.clear()
        self._write()

    def _write(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        data = {
            "about": "files rehabtwin wrote in this folder (name: SHA-256); a re-run removes "
            "only these, and only while their content is unchanged",
            "files": dict(sorted(self.files.items())),
            "writers": {k: v for k, v in sorted(self.writers.items()) if k in self.files},
        }
        if self.pending:  # written, the earlier content or this one (a kill may come between)
            data["pending"] = {k: v for k, v in sorted(self.pending.items()) if k in self.files}
        atomic_write_text(self.path, json.dumps(data, indent=1) + "\n")


class FolderLock:
    """An exclusive writer's lock on a folder (``fcntl.flock`` on ``.rehabtwin.lock``).

    Use as a context manager, or :meth:`acquire` / :meth:`release`.  The lock file holds the
    holder's pid, command and start time, named in the error a second writer gets.

    Raises
    ------
    FolderBusyError
        From :meth:`acquire`, at once, when another process holds the lock.
    """

    def __init__(self, folder: str | os.PathLike[str], *, command: str = "rehabtwin") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK
        self.command = command
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock (creating the folder); see the class docstring."""

        if self._fd is not None:
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.read(fd, 4096).decode("utf-8") or "{}")
            except ValueError:
                holder = {}
            os.close(fd)
            raise FolderBusyError(
                f"{self.folder} is being written by another process (pid "
                f"{holder.get('pid', '?')}, {holder.get('command', 'rehabtwin')}, since "
                f"{holder.get('started', '?')}); wait for it to finish or choose another --out"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        info = {"pid": os.getpid(), "command": self.command, "started": now_iso()}
        os.pwrite(fd, json.dumps(info).encode("utf-8"), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (the file stays: removing it would race with a new writer)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def read_status(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """``folder/status.json`` as it stands (None if absent or unreadable): a ``running`` status
    whose writer is gone (killed) reads as ``interrupted``
    (:func:`twin.record.status_with_liveness`)."""
    try:
        data = json.loads((Path(folder) / "status.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return status_with_liveness(data) if isinstance(data, dict) else None


def now_iso() -> str:
    """UTC time, ISO 8601, seconds."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


class ResultStore:
    """Append-only rows keyed by spec hash in ``folder/results.jsonl``.

    The store holds in memory only where each hash's row is in the file (its byte offset: about
    100 bytes per case); a row is read back from the file when asked for (:meth:`iter_rows`),
    so what a sweep holds does not grow with its rows.  A hash written twice reads as its later
    row (the re-run).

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
        self._offsets: dict[str, int] = {}  # hash -> byte offset of its (latest) line
        self._load()

    # -------------------------------------------------------------- reading
    def reload(self) -> None:
        """Re-read the rows file: the rows a re-run would resume from (after an interrupt that
        may have landed between a row's write and its bookkeeping in memory)."""
        self._offsets.clear()
        self._load()

    def _load(self) -> None:
        if not self.path.exists():
            return
        reader = RowsReader(self.path)  # the one reader of results.jsonl (twin.record)
        for offset, row in reader:
            self._offsets[row["hash"]] = offset
        if reader.tail == "unterminated":  # a complete last row without its newline still counts
            with open(self.path, "ab") as fh:
                fh.write(b"\n")
        elif reader.tail == "truncated":  # cut the truncated line before the next append
            size = self.path.stat().st_size
            with open(self.path, "r+b") as fh:
                fh.truncate(size - reader.tail_bytes)

    @classmethod
    def check(cls, folder: str | os.PathLike[str]) -> None:
        """Read ``folder``'s rows file without changing anything (:class:`twin.record.
        RowsReader`, a line at a time): a line that is not a results row raises here, before a
        command touches the folder.

        Raises
        ------
        RecordError
        """
        path = Path(folder) / RESULTS
        if path.is_file():
            for _ in RowsReader(path):
                pass

    def __contains__(self, spec_hash: object) -> bool:
        return spec_hash in self._offsets

    def __len__(self) -> int:
        return len(self._offsets)

    def hashes(self) -> set[str]:
        """Hashes of the stored rows."""
        return set(self._offsets)

    def _lines(self, hashes: Iterable[str] | None) -> Iterator[bytes]:
        """The stored lines (bytes, with their newline) of ``hashes`` in that order (missing
        ones skipped), else of every hash in first-stored order."""
        wanted = self._offsets if hashes is None else hashes
        with open(self.path, "rb") as fh:
            for h in wanted:
                offset = self._offsets.get(h)
                if offset is None:
                    continue
                fh.seek(offset)
                yield fh.readline()

    def iter_rows(self, hashes: Iterable[str] | None = None) -> Iterator[dict[str, Any]]:
        """Stored rows, read from the file one at a time (in ``hashes`` order when given;
        missing hashes are skipped)."""
        if not self._offsets:
            return
        for line in self._lines(hashes):
            yield json.loads(line)

    def rows(self, hashes: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """Stored rows as a list (in ``hashes`` order when given; missing hashes are skipped);
        :meth:`iter_rows` reads them one at a time."""
        return list(self.iter_rows(hashes))

    # -------------------------------------------------------------- writing
    def add(self, result: Any, *, case: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Append the row of a :class:`experiments.scoring.RunResult` (and its record) durably."""
        return self.add_many([result], [case])[0]

    def add_many(
        self, results: Iterable[Any], cases: Iterable[Mapping[str, Any] | None]
    ) -> list[dict[str, Any]]:
        """Append the rows of several results (a finished chunk) in ONE write and one fsync.

        Records (``records=True``) are written first, each atomically; the rows then go in as
        one ``write`` of complete lines, so a kill leaves at most a truncated last line (cut
        off on the next open, as for :meth:`append`) and rows either stored or not.
        """
        rows = []
        for result, case in zip(results, cases, strict=True):
            record_path = None
            if self.records and result.record is not None:
                rel = f"records/{result.spec.hash}.npz"
                check_records(self.folder, [result.spec.hash])  # the last line of defence
                result.record.save(self.folder / rel)
                record_path = rel
            rows.append(result.row(case=case, record=record_path))
        self._write(rows)
        return rows

    def append(self, row: Mapping[str, Any]) -> None:
        """Append one row as one line: written, flushed and fsynced."""
        self._write([row])

    def _write(self, rows: list[Mapping[str, Any]]) -> None:
        if not rows:
            return
        lines = [
            (json.dumps(r, sort_keys=True, default=jsonable, allow_nan=True) + "\n").encode()
            for r in rows
        ]
        with open(self.path, "ab") as fh:
            offset = fh.seek(0, os.SEEK_END)
            fh.write(b"".join(lines))
            fh.flush()
            os.fsync(fh.fileno())
        for r, line in zip(rows, lines, strict=True):
            self._offsets[r["hash"]] = offset
            offset += len(line)

    def clear(self) -> None:
        """Forget every row (``--fresh``): the rows file and the records its rows name are
        removed (nothing else in ``records/``)."""
        self.keep_only(())

    def keep_only(self, hashes: Iterable[str]) -> int:
        """Keep only the rows of ``hashes`` (a new definition keeps the cases it shares with the
        old one); the other rows and the records they name are removed.  The rows file is
        rewritten atomically, a line at a time.  Returns the number of rows removed."""
        keep = set(hashes)
        drop = [h for h in self._offsets if h not in keep]
        if not drop:
            return 0
        for row in self.iter_rows(drop):
            rec = row.get("record")
            if isinstance(rec, str) and rec.startswith("records/") and rec.endswith(".npz"):
                if record_is_own(self.folder / rec, str(row.get("hash"))):  # a user's stays
                    (self.folder / rec).unlink(missing_ok=True)
        kept = [h for h in self._offsets if h in keep]
        if not kept:
            self.path.unlink(missing_ok=True)
            self._offsets.clear()
        else:
            with atomic_writer(self.path) as fh:  # a line at a time
                for line in self._lines(kept):
                    fh.write(line)
            self.reload()
        return len(drop)

    def write_status(self, status: str, **fields: Any) -> None:
        """Write ``status.json`` (atomically), with this process's pid, start time and host (a
        reader tells a killed writer's ``running`` from a live one: :func:`read_status`)."""
        data = {"status": status, "updated": now_iso()} | process_identity() | fields
        write_json(self.folder / "status.json", data)


def record_is_own(path: str | os.PathLike[str], spec_hash: str) -> bool:
    """Whether ``path`` (a sweep's ``records/<spec_hash>.npz``) is the run record rehabtwin writes
    for that case: an NPZ whose ``meta`` names ``spec_hash`` (:meth:`experiments.spec.RunSpec.
    record_meta`).  A sweep replaces only such a file (the same case's record, recomputed)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or "meta" not in z.files:
                return False
            meta = json.loads(str(z["meta"]))
    except Exception:  # not an NPZ, damaged, not JSON: not a record of ours
        return False
    return isinstance(meta, dict) and meta.get("spec_hash") == spec_hash


def check_records(folder: str | os.PathLike[str], hashes: Iterable[str]) -> None:
    """Refuse (before a sweep changes anything) when ``records/<hash>.npz`` of one of
    ``hashes`` exists and is not rehabtwin's record of that case (:func:`record_is_own`).

    Raises
    ------
    FolderError
        Naming the first such file (and how many more).
    """
    folder = Path(folder)
    if not (folder / "records").is_dir():
        return
    bad = [
        h
        for h in hashes
        if (folder / "records" / f"{h}.npz").exists()
        and not record_is_own(folder / "records" / f"{h}.npz", h)
    ]
    if bad:
        raise FolderError(
            f"{folder}/records/{bad[0]}.npz is not the run record rehabtwin writes for that case; "
            "this sweep (--records) would overwrite it: move it away or choose another --out"
            + (f" ({len(bad) - 1} more such file(s))" if len(bad) > 1 else "")
        )


class RunFolder:
    """The report folder of one run (see the module docstring).

    Use :meth:`begin` (after the input is validated: it locks the folder, refuses a foreign
    file where the run would write, removes the earlier run's files and writes ``config.json``
    and a ``running`` status), :meth:`finish`, :meth:`own` for each figure written, and
    :meth:`close` (always: it seals the manifest and drops the lock).
    """

    #: Files a run writes.
    OWNED: tuple[str, ...] = ("config.json", "status.json", "metrics.json", "record.npz")
    #: What a folder written before manifests existed holds as its own.
    LEGACY: tuple[str, ...] = (*OWNED, "tracking.png")

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.started: str | None = None
        self.spec_hash: str | None = None
        self._lock: FolderLock | None = None
        self._files: OwnedFiles | None = None

    def begin(self, spec: Any, *, figures: Iterable[str] = ()) -> None:
        """Lock, check, remove the earlier run's files, write ``config.json`` and ``running``.

        Raises
        ------
        FolderBusyError
            Another process writes the folder.
        FolderError
            A file the run would write (``OWNED`` and ``figures``) is not rehabtwin's; nothing
            in the folder changed.
        """
        names = (*self.OWNED, *figures)
        if (self.folder / RESULTS).exists():  # a sweep / compare folder: its rows would go
            raise FolderError(
                f"{self.folder} holds a results store ({RESULTS}: a sweep or comparison), which "
                "a run's folder would replace; choose another --out"
            )
        OwnedFiles(self.folder, legacy=self.LEGACY).check(names, what="this run")
        self._lock = FolderLock(self.folder, command=f"run {spec.hash[:12]}").acquire()
        try:
            self._files = OwnedFiles(self.folder, legacy=self.LEGACY)
            self._files.check(names, what="this run")  # again, under the lock
            self._files.remove_previous()
            self._files.claim(*names)
            self.started = now_iso()
            self.spec_hash = spec.hash
            write_json(self.folder / "config.json", spec.to_dict() | {"produced_by": produced_by()})
            self.status("running")
        except BaseException:
            self.close()
            raise

    def own(self, name: str) -> bool:
        """Claim ``name`` (relative) before writing it; False (and nothing claimed) when a foreign
        file is there, which the caller must then leave alone."""
        if self._files is None:
            raise RuntimeError("RunFolder.own() before begin()")
        if self._files.foreign([name]):
            return False
        self._files.claim(name)
        return True

    def status(self, status: str, reason: str | None = None) -> None:
        """Write ``status.json`` (with the writer's pid, start time and host)."""
        data = {
            "status": status,
            "reason": reason,
            "spec_hash": self.spec_hash,
            "started": self.started,
            "finished": None if status == "running" else now_iso(),
        } | process_identity()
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

    def close(self) -> None:
        """Seal the manifest (what a later run may remove) and drop the lock."""
        try:
            if self._files is not None:
                self._files.seal()
        finally:
            if self._lock is not None:
                self._lock.release()
            self._lock = self._files = None


# ------------------------------------------------------------------------------ one contract
def check_out(folder: str | os.PathLike[str], *, flag: str = "--out") -> Path:
    """``folder`` as a folder a command can write: not empty, not a file, in a writable place.

    Nothing is created.

    Raises
    ------
    FolderError
        One line naming the option and what is wrong.
    """
    if str(folder) == "":
        raise FolderError(f"{flag} must name a folder, got ''")
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise FolderError(f"{flag} {p} is a file, not a folder; choose a folder")
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise FolderError(f"{flag} {p}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise FolderError(f"{flag} {p}: {probe} is not writable; choose another folder")
    return p


def _probe_lock(folder: Path, command: str) -> None:
    """Refuse at once when another writer holds ``folder``'s lock (nothing is written)."""

    path = folder / LOCK
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(_busy_message(folder, fd)) from None
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _busy_message(folder: Path, fd: int) -> str:
    try:
        holder = json.loads(os.pread(fd, 4096, 0).decode("utf-8") or "{}")
    except (ValueError, OSError):
        holder = {}
    if not isinstance(holder, dict):
        holder = {}
    return (
        f"{folder} is being written by another process (pid {holder.get('pid', '?')}, "
        f"{holder.get('command', 'rehabtwin')}, since {holder.get('started', '?')}); wait for it "
        "to finish or choose another --out"
    )


def preflight(outputs: Outputs | None) -> None:
    """Check a command's declared outputs before it runs; writes nothing.

    Each folder must be writable and not a file (:func:`check_out`), hold no foreign file where
    the command writes (:meth:`OwnedFiles.check`) and have no other writer
    (:class:`FolderLock`).  ``rehabtwin`` calls it for every command (the parser's
    ``outputs`` default) before the command computes anything; :func:`writing` calls it again.

    Raises
    ------
    FolderError, FolderBusyError
    """
    if outputs is None:
        return
    for o in outputs.all():
        assert o.folder is not None
        folder = check_out(o.folder, flag=o.flag)
        if not folder.is_dir():
            continue
        files = OwnedFiles(folder, legacy=o.legacy, legacy_marker=o.legacy_marker)
        if o.force:
            files._forced |= set(o.names)
        files.check(o.names, what=f"rehabtwin {o.command}")
        _probe_lock(folder, o.command)


@contextlib.contextmanager
def writing(outputs: Outputs) -> Iterator[OwnedFiles]:
    """Write a command's outputs under the one contract (call it after validating the input).

    Checks (:func:`preflight`), takes the folder's lock (one writer), checks again under it,
    removes the command's own earlier files (``clean``), and follows every atomic write into
    the folder until the block ends: each lands in the manifest with its SHA-256 (so a kill
    leaves the manifest true), a foreign file is never replaced (the write fails with
    :class:`FolderError`), and files created otherwise (appends) are listed when the block
    ends.  Yields the folder's :class:`OwnedFiles` (of the first folder; ``also`` folders are
    held the same way).

    Example
    -------
    ::

        with writing(Outputs(args.out, ("faults.csv", "faults.md"), command="faults")):
            ... compute, then write with twin.record.atomic_write_text / write_json ...
    """
    preflight(outputs)
    with contextlib.ExitStack() as stack:
        held: list[OwnedFiles] = []
        for o in outputs.all():
            assert o.folder is not None
            folder = Path(o.folder)
            fresh = (not folder.exists(), not (folder / LOCK).exists())  # made here: undone
            lock = FolderLock(folder, command=o.command).acquire()
            stack.callback(lock.release)
            files = OwnedFiles(
                folder, writer=o.command, legacy=o.legacy, legacy_marker=o.legacy_marker
            )
            if o.force:
                files._forced |= set(o.names)
            files.check(o.names, what=f"rehabtwin {o.command}")  # again, under the lock
            before = {p for p in folder.rglob("*") if p.is_file()}
            plain = tuple(n for n in o.names if not any(c in n for c in "*?["))

            def start(files: OwnedFiles = files, o: Outputs = o, plain: tuple = plain) -> None:
                if o.clean:
                    files.remove_previous(writer=o.command)
                files.claim(*plain)

            files._on_first_write = start  # at the first write: nothing changes before it
            files.track(auto=True, force=o.names if o.force else ())

            def seal(
                files: OwnedFiles = files,
                before: set[Path] = before,
                fresh: tuple[bool, bool] = fresh,
            ) -> None:
                folder = files.folder
                new = [
                    p.relative_to(folder).as_posix()
                    for p in folder.rglob("*")
                    if p.is_file()
                    and p not in before
                    and p.name not in (MANIFEST, LOCK)
                    and not p.name.startswith(".")
                ]
                if files._on_first_write is not None and not new:  # nothing was written:
                    files._on_first_write = None  # the folder stays as it was
                    files.untrack()
                    if fresh[1]:
                        (folder / LOCK).unlink(missing_ok=True)
                    if fresh[0]:
                        with contextlib.suppress(OSError):
                            folder.rmdir()
                    return
                files._start()
                files.seal(new=[n for n in new if n not in files.files])

            stack.callback(seal)
            held.append(files)
        yield held[0]


#: MuJoCo's messages of this process (the last ones), as :func:`route_mujoco_log` caught them.
MUJOCO_MESSAGES: list[str] = []
#: The file a folder being written gets MuJoCo's messages in (listed in its manifest).
MUJOCO_LOG: str = "mujoco.log"


def _mujoco_message(text: str) -> None:
    """MuJoCo's warning handler (:func:`route_mujoco_log`): kept in :data:`MUJOCO_MESSAGES` and
    appended to the ``mujoco.log`` of the folder being written, if any (never to the current
    folder's ``MUJOCO_LOG.TXT``).  The plants still see every simulation warning through
    MuJoCo's warning counters (a run with one fails or is invalid)."""
    line = " ".join(str(text).split())
    MUJOCO_MESSAGES.append(line)
    del MUJOCO_MESSAGES[:-100]
    for files in list(_TRACKED.values()):
        path = files.folder / MUJOCO_LOG
        if path.exists() and not files.owns(MUJOCO_LOG):
            continue  # a user's file of that name: left alone
        files._start()
        try:
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(f"{now_iso()} {line}\n")
        except OSError:
            continue
        files.files.setdefault(MUJOCO_LOG, None)
        if files.writer is not None:
            files.writers.setdefault(MUJOCO_LOG, files.writer)
        break


def route_mujoco_log() -> None:
    """Send MuJoCo's warnings to :func:`_mujoco_message` instead of ``MUJOCO_LOG.TXT`` in the
    current folder and stdout (``rehabtwin`` calls it before a command runs)."""

    mujoco.set_mju_user_warning(_mujoco_message)
