"""What a command writes, declared on its parser (the one output contract's declaration).

Light on purpose (no NumPy, no MuJoCo): every ``experiments/cmd_*.py`` imports it when the CLI
builds its parser.  :mod:`experiments.store` checks a declaration (:func:`experiments.store.
preflight`) and writes under it (:func:`experiments.store.writing`); see ``docs/assembly.md``,
"Writing a command's files".
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.errors import ConfigError, RehabTwinError

__all__ = ["FolderError", "Outputs", "declare"]


class FolderError(RehabTwinError, ValueError):
    """A folder holds a file this command would write but did not write itself, or a results
    store of another definition (:mod:`experiments.store` raises it too)."""


@dataclass(frozen=True)
class Outputs:
    """What a command writes, declared before it runs (the one output contract).

    Parameters
    ----------
    folder : path or None
        The folder it writes (its ``--out``), or None when this invocation writes nothing
        (``identify ts`` without ``--out``, ``view`` without ``--screenshot``).
    names : tuple of str
        The names it writes there, relative, glob patterns allowed (``figures/*.png``,
        ``runs/**/*``): a file of such a name that rehabtwin did not write refuses the command
        before it starts (exit 2).
    command : str
        The command's name (``"faults"``, ``"tune table5"``), recorded in the manifest beside
        each file it writes and named by the lock.
    clean : bool
        Remove the command's own earlier files first (still as written), so nothing of an
        earlier run looks current; False for a command that resumes from them (``paper``,
        ``tune coupled``).
    force : bool
        The ``names`` may replace a file rehabtwin did not write (``render --force``).
    flag : str
        The option that names the folder, for the messages (``--out``).
    also : tuple of Outputs
        Further folders the invocation writes (``render --still``, ``--preset-out``).
    legacy : tuple of str
        What a folder the command wrote before manifests existed holds as its own (adopted,
        :class:`experiments.store.OwnedFiles`).
    legacy_marker : str
        The file (a glob pattern allowed) whose content says such a folder is rehabtwin's
        (``status.json``; ``paper``: its ``sections/*.json``).
    """

    folder: Path | None
    names: tuple[str, ...] = ()
    command: str = "rehabtwin"
    clean: bool = True
    force: bool = False
    flag: str = "--out"
    also: tuple[Outputs, ...] = ()
    legacy: tuple[str, ...] = ()
    legacy_marker: str = "status.json"

    @classmethod
    def file(
        cls, path: str | os.PathLike[str], *, command: str, force: bool = False, flag: str = "--out"
    ) -> Outputs:
        """The declaration of ONE named output file (its folder, its name; never cleaned)."""
        p = Path(path)
        if str(path) == "" or p.name in ("", ".", ".."):
            raise ConfigError(f"{flag} must name a file, got {str(path)!r}")
        if p.is_dir():
            raise FolderError(f"{flag} {p} is a folder; name the file to write")
        return cls(p.parent, (p.name,), command=command, clean=False, force=force, flag=flag)

    def all(self) -> list[Outputs]:
        """This declaration and its ``also``, the ones that write something, one per folder
        (declarations of one folder merged: one lock, one manifest)."""
        flat = [self] if self.folder is not None else []
        for o in self.also:
            flat += o.all()
        merged: dict[str, Outputs] = {}
        for o in flat:
            key = os.path.abspath(str(o.folder))
            if key in merged:
                m = merged[key]
                merged[key] = Outputs(
                    m.folder,
                    (*m.names, *o.names),
                    command=m.command,
                    clean=m.clean,
                    force=m.force or o.force,
                    flag=m.flag,
                    legacy=(*m.legacy, *o.legacy),
                    legacy_marker=m.legacy_marker,
                )
            else:
                merged[key] = Outputs(
                    o.folder,
                    o.names,
                    command=o.command,
                    clean=o.clean,
                    force=o.force,
                    flag=o.flag,
                    legacy=o.legacy,
                    legacy_marker=o.legacy_marker,
                )
        return list(merged.values())


def declare(
    *names: str,
    command: str,
    clean: bool = True,
    attr: str = "out",
    legacy: tuple[str, ...] = (),
    legacy_marker: str = "status.json",
) -> Any:
    """A parser's ``outputs`` default (``p.set_defaults(outputs=declare(...))``): the function
    ``args -> Outputs(args.<attr>, names)`` (None when ``args.<attr>`` is None: nothing
    written)."""

    def outputs(args: Any) -> Outputs | None:
        folder = getattr(args, attr, None)
        if folder is None:
            return None
        flag = "--" + attr.replace("_", "-")
        return Outputs(
            folder if str(folder) == "" else Path(folder),
            tuple(names),
            command=command,
            clean=clean,
            flag=flag,
            legacy=legacy,
            legacy_marker=legacy_marker,
        )

    return outputs
