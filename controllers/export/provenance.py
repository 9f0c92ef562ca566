"""Where the exported numbers come from: data files, their SHA-256, the git commit."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import controllers.pid as pid_module


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _git(path: Path) -> dict[str, Any]:
    """Commit of the repository holding ``path`` and whether the file differs from it."""
    try:
        root = path.parent
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", str(path)],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return {"commit": head, "modified_since_commit": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "modified_since_commit": None}


def _package_file(package: str, name: str) -> Path:
    return Path(str(resources.files(package).joinpath(name)))


def data_files(name: str, kind: str, data_file: Path | None) -> list[Path]:
    """The data files the controller of registry name ``name`` was built from: its tuning file
    (``TUNED_<NAME>_FILE`` of :mod:`controllers.tracking_pdc` or :mod:`controllers.pid`, e.g.
    ``TUNED_PDC_FILE`` for ``pdc``) or ``data_file``, and the TS model of a PDC; the article's
    printed poles for ``pdc-article``."""
    import controllers.tracking_pdc as pdc_module

    ts = _package_file("identification", "data/article_ts_model.json")
    if name == "pdc-article":
        return [_package_file("identification", "data/article_printed.json"), ts]
    tail = [] if kind == "pid" else [ts]
    if data_file is not None:
        return [data_file, *tail]
    const = "TUNED_" + re.sub(r"[^0-9A-Za-z]+", "_", name).upper() + "_FILE"
    module = pid_module if kind == "pid" else pdc_module
    shipped = getattr(module, const, None)
    if shipped is not None:
        return [_package_file("controllers", shipped), *tail]
    # a registered variant without its own constant: every shipped tuning file
    data = sorted(Path(str(resources.files("controllers").joinpath("data"))).glob("*.json"))
    return [*data, *tail]


def file_provenance(files: Sequence[Path]) -> list[dict[str, Any]]:
    """One provenance entry per file: its resolved path, SHA-256, git state and the
    ``format``, ``Ts``, ``command``, ``seed`` and ``cost_deg`` a JSON data file records."""
    out = []
    for f in files:
        f = Path(f).resolve()
        entry: dict[str, Any] = {"file": str(f), "sha256": _sha256(f)}
        entry |= _git(f)
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            data = {}
        for key in ("format", "Ts", "command", "seed", "cost_deg"):
            if isinstance(data, dict) and key in data:
                entry[key] = data[key]
        out.append(entry)
    return out
