"""Gains shipped as data (``controllers/data/*.json``, written by ``rehabtwin tune coupled``).

One reader for every tuned controller: the file's format tag, the control period the gains were
tuned at (a discrete-time tuning holds at that period only, so another one is refused with the
command that regenerates the file there) and the joints the file covers.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["check_period", "joint_columns", "load_shipped"]


def load_shipped(
    path: str | Path | None, *, default_file: str, fmt: str, what: str
) -> dict[str, Any]:
    """Read a shipped tuning file.

    Parameters
    ----------
    path : path, optional
        Another file; default ``default_file`` inside the ``controllers`` package.
    default_file : str
        Package-relative name, e.g. ``"data/tuned_pid.json"``.
    fmt : str
        The format tag the file must carry (``"rehabtwin.tuned_pid/1"``).
    what : str
        Name used in errors (``"tuned-PID"``).

    Raises
    ------
    ValueError
        If the file carries another format tag.
    """
    if path is None:
        text = resources.files("controllers").joinpath(default_file).read_text(encoding="utf-8")
    else:
        text = Path(path).read_text(encoding="utf-8")
    data = json.loads(text)
    if data.get("format") != fmt:
        raise ValueError(f"not a {what} file (format {data.get('format')!r})")
    return data


def check_period(data: dict[str, Any], Ts: float, *, what: str) -> None:
    """Refuse a control period ``Ts`` (s) other than the one the shipped gains were tuned at.

    The message names the command that regenerates the file at ``Ts`` (the file's own command
    with ``--Ts`` replaced).
    """
    if abs(float(data["Ts"]) - Ts) > 1e-9 * Ts:
        command = str(data.get("command", "rehabtwin tune coupled --ship"))
        command = re.sub(r"--Ts\s+\S+", f"--Ts {Ts:g}", command)
        raise ValueError(
            f"the shipped {what} was tuned at Ts = {data['Ts']} s and runs only there, not at "
            f"Ts = {Ts:g} s; regenerate it at this period with `{command}`"
        )


def joint_columns(data: dict[str, Any], joint_names: Sequence[str], *, what: str) -> list[int]:
    """Columns of the shipped per-joint arrays for ``joint_names`` (refused if not covered)."""
    names = list(data["joint_names"])
    try:
        return [names.index(j) for j in joint_names]
    except ValueError:
        raise ValueError(f"{what} covers joints {names}, asked for {list(joint_names)}") from None
