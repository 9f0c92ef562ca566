"""Named twin presets: complete :class:`twin.config.TwinConfig` values shipped as data.

A preset is a JSON file ``<name>.json`` in this folder::

    {"format": "rehabtwin.twin_preset/1", "name": ..., "description": ...,
     "command": "<the command that regenerates it>", "fit": {...provenance...},
     "config": {<TwinConfig sections, only the keys that differ from the defaults>}}

Shipped presets
---------------
``nominal``
    ``TwinConfig()``: the rated motor and the project's assumptions (``twin.constants``).
``article``
    The bench twin calibrated to the article's TS model at the assumed Ts = 0.025 s (motor
    constant, rotor inertia, gearbox friction, dead zone; ``docs/identification.md``).  The PDC
    studies use it by default (:data:`DEFAULT`).
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from twin.config import TwinConfig
from twin.errors import ConfigError

__all__ = ["DEFAULT", "FORMAT", "describe", "load", "names"]

FORMAT = "rehabtwin.twin_preset/1"
#: The preset the article-matched studies (PDC tuning and validation) use unless told otherwise.
DEFAULT = "article"


def names() -> list[str]:
    """Names of the shipped presets, sorted."""
    folder = resources.files(__name__)
    return sorted(p.name[: -len(".json")] for p in folder.iterdir() if p.name.endswith(".json"))


def describe(name: str) -> dict[str, Any]:
    """The preset file's content (description, command, fit provenance, config sections).

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the valid ones) or a malformed file.
    """
    valid = names()
    if not isinstance(name, str) or name not in valid:
        raise ConfigError(f"unknown twin preset {name!r}; valid presets: {', '.join(valid)}")
    text = resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"twin preset {name!r} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or "config" not in data:
        raise ConfigError(f"twin preset {name!r} is not a {FORMAT!r} file with a 'config' mapping")
    return data


def load(name: str) -> TwinConfig:
    """The :class:`TwinConfig` of preset ``name`` (defaults for every key the preset omits).

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the valid ones) or an invalid config.
    """
    data = describe(name)
    cfg = TwinConfig.from_dict(data["config"], source=f"twin preset {name!r}")
    cfg.validate()
    return cfg
