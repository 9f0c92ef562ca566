"""What produced a result: the model files and the code, as fingerprints.

A result is keyed by what produced it (:attr:`experiments.spec.RunSpec.hash`): the spec (the
twin's configuration: every edit the plant makes to the MJCF follows from it), the controller's
shipped parameter files, and the two fingerprints here:

* :func:`model_fingerprint` -- SHA-256 over the names and bytes of every model file the plants
  compile (the folders of :data:`models.SCENES` and of the patient's arm,
  ``twin.config.ARM_MODEL``): with the spec's configuration, exactly what the compiled model is.
  A file's name is its path relative to the package root (the folder holding ``models`` and
  ``experiments``), so the same model in another clone or folder has the same fingerprint (a
  results folder moved between clones resumes).  Re-read when a file's modification time or size
  changes (an edit inside one process is seen), otherwise cached; the folders are walked again
  when one of their directories changes (a file added or removed), otherwise a stat per file
  and directory is all a call costs.
* :func:`code_fingerprint` -- the package version and SHA-256 over the package's source and data
  files (``twin``, ``controllers``, ``identification``, ``experiments``: ``.py``, ``.json``,
  ``.csv``, ``.in``, ``.toml``), computed once per process.

A results store holds rows of one key; a resume whose key differs computes the case again
(``rehabtwin sweep`` says which fingerprint changed).
"""

from __future__ import annotations

import functools
import hashlib
import os
from importlib import metadata
from pathlib import Path
from typing import Any

import models
from twin.config import ARM_MODEL

__all__ = ["CODE_PACKAGES", "code_fingerprint", "model_fingerprint", "produced_by"]

#: The packages whose files the code fingerprint covers.
CODE_PACKAGES: tuple[str, ...] = ("twin", "controllers", "identification", "experiments")
#: The file kinds the fingerprints read.
_CODE_SUFFIXES = (".py", ".json", ".csv", ".in", ".toml")
_MODEL_SUFFIXES = (".xml", ".stl", ".obj", ".msh", ".png")
#: The package root: model file names are hashed relative to it.
_ROOT = Path(__file__).resolve().parents[1]


def _model_folders() -> tuple[Path, ...]:
    """The folders of the scenes and of the arm, sorted (:data:`models.SCENES` and
    ``twin.config.ARM_MODEL`` read at each call: a caller may point a scene elsewhere)."""
    return _resolved_folders((*map(str, models.SCENES.values()), str(ARM_MODEL)))


@functools.lru_cache(maxsize=8)
def _resolved_folders(paths: tuple[str, ...]) -> tuple[Path, ...]:
    """The resolved parent folders of ``paths``, sorted (resolving costs a system call per part
    of a path: once per set of paths)."""
    return tuple(sorted({Path(p).resolve().parent for p in paths}))


#: The last walk of the model folders: the folders, ``((directory, mtime_ns), ...)`` of every
#: directory it went through, and the model files it found.
_walk: tuple[tuple[Path, ...], tuple[tuple[str, int], ...], list[Path]] = ((), (), [])


def _walked_dirs() -> tuple[tuple[str, int], ...] | None:
    """The last walk's directories with their modification times now; None if one is gone."""
    try:
        return tuple((d, os.stat(d).st_mtime_ns) for d, _ in _walk[1])
    except OSError:
        return None


def _model_files() -> list[Path]:
    """Every model file a plant may compile (the scene folders and the arm's), sorted.

    The folders are walked again only when they are other folders or one of their directories
    changed (a file added, removed or renamed changes its directory's modification time), else
    the last walk's list is returned: a stat per directory instead of a walk per call (a spec's
    hash asks for it)."""
    global _walk
    folders = _model_folders()
    if folders != _walk[0] or not _walk[1] or _walked_dirs() != _walk[1]:
        files: list[Path] = []
        dirs: list[tuple[str, int]] = []
        for folder in folders:
            for here, subdirs, _files in os.walk(folder):
                subdirs.sort()
                dirs.append((here, os.stat(here).st_mtime_ns))
            files += sorted(p for p in folder.rglob("*") if p.suffix.lower() in _MODEL_SUFFIXES)
        _walk = (folders, tuple(dirs), files)
    return list(_walk[2])


def _name(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` in POSIX form (absolute if it lies outside ``root``)."""
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return path.as_posix()


@functools.lru_cache(maxsize=8)
def _digest(stats: tuple[tuple[str, str, int, int], ...]) -> str:
    """SHA-256 (16 hex) of ``name NUL bytes NUL`` per file; ``stats`` rows are
    ``(path, name, mtime_ns, size)``: the stats key the cache, only the names are hashed."""
    h = hashlib.sha256()
    for path, name, _, _ in stats:
        h.update(name.encode() + b"\0")
        h.update(Path(path).read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def model_fingerprint() -> str:
    """16 hex digits of SHA-256 over the model files' names (relative to the package root) and
    bytes (module docstring)."""
    root = _ROOT
    stats = []
    for p in _model_files():
        st = p.stat()
        stats.append((str(p), _name(p, root), st.st_mtime_ns, st.st_size))
    return _digest(tuple(stats))


@functools.cache
def code_fingerprint() -> str:
    """``"<version>+<16 hex digits>"``: the package version and SHA-256 over its files (module
    docstring); once per process."""

    try:
        version = metadata.version("rehabtwin")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    root = _ROOT
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        for p in sorted((root / pkg).rglob("*")):
            if p.suffix in _CODE_SUFFIXES and "__pycache__" not in p.parts and p.is_file():
                h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return f"{version}+{h.hexdigest()[:16]}"


def produced_by() -> dict[str, Any]:
    """``{"model": ..., "code": ...}``: what this process produces results with (written beside
    a run's spec in ``config.json`` and into a sweep's ``sweep.json``)."""
    return {"model": model_fingerprint(), "code": code_fingerprint()}
