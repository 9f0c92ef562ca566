"""The ``rehabtwin`` command line (also ``python -m experiments``).

Each stage lives in its own module ``experiments/cmd_<name>.py`` exposing
``register(subparsers) -> None``; this file discovers them without importing them (the one-line
help is the first line of the module's docstring), so adding a stage never edits it and
``rehabtwin --help`` imports no command.  Only the command being run is imported, and a command
module imports nothing heavy (MuJoCo, python-control, SciPy's signal, Matplotlib) until it runs.

Output contract: each command's parser declares what it writes (``set_defaults(outputs=F)``,
``F(args) -> experiments.store.Outputs`` or None); :func:`main` checks it before the command runs
(:func:`experiments.store.preflight`: ``--out`` writable and not a file, no foreign file where it
writes, no other writer) and the command writes through :func:`experiments.store.writing`.

Failure contract: every expected failure (:class:`twin.errors.RehabTwinError`, and ``OSError`` on
files) ends as one line ``rehabtwin CMD: error: ...`` on stderr and exit status 2; a run that
fails or is invalid exits with 1 after writing its status and partial record.
"""

from __future__ import annotations

import argparse
import ast
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from twin import constants as C

__all__ = [
    "CONTROLLER_HELP",
    "CONTROLLER_NAMES",
    "CONTROLLER_TABLE",
    "DEFAULT_DURATION_S",
    "DEFAULT_TS_S",
    "PLANT_NAMES",
    "HelpFormatter",
    "add_reference_args",
    "add_twin_args",
    "base_twin",
    "build_parser",
    "expected_errors",
    "main",
    "reference_from_args",
    "twin_from_args",
]

#: Names of :data:`experiments.registry.CONTROLLERS` and ``PLANTS`` for ``--help`` without
#: importing the registry (a test checks they agree).
CONTROLLER_NAMES: tuple[str, ...] = ("pdc", "pdc-article", "pdc-lmi", "pdc-rules", "pid")
#: What each controller name means, for ``--help`` (experiments.registry.CONTROLLERS).
CONTROLLER_HELP: str = (
    "pdc = the tracking fuzzy PDC tuned on the coupled twin, pdc-rules = the same with per-rule "
    "poles, pdc-lmi = per-rule LMI gains on this robot's TS models, pid = the strong PID "
    "(anti-windup, velocity feed-forward, Coulomb and dead-zone "
    "compensation), pdc-article = the article's PDC law; pdc, pdc-rules and pid are tuned at "
    f"Ts = {C.ARTICLE_TS_ASSUMED_S:g} s and run only there"
)
#: The same as lines for a command's description (kept as written by the help formatter).
CONTROLLER_TABLE: str = f"""\
  pdc          the tracking fuzzy PDC tuned on the coupled twin (controllers/data/tuned_pdc.json)
  pdc-rules    the same PDC with per-rule poles (the article's design; tuned_pdc_rules.json)
  pid          the strong PID: anti-windup, velocity feed-forward, Coulomb and dead-zone
               compensation, tuned on the coupled twin (controllers/data/tuned_pid.json)
  pdc-article  the article's PDC law (Eq. 29 on the tracking error, the printed gains)
  pdc-lmi      tracking PDC, per-rule gains from LMIs on this robot's TS models (tuned_pdc_lmi.json)
pdc, pdc-rules, pdc-lmi and pid ship gains tuned at Ts = {C.ARTICLE_TS_ASSUMED_S:g} s and refuse
another period."""
PLANT_NAMES: tuple[str, ...] = ("bench", "coupled", "ts")
#: The article's control period (``twin.constants.ARTICLE_TS_ASSUMED_S``) and two laps.
DEFAULT_TS_S: float = C.ARTICLE_TS_ASSUMED_S
DEFAULT_DURATION_S: float = 4 * math.pi


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the description's line breaks and adds ``(default: X)`` unless the default is None
    or False, or the option is a switch (``--no-progress``: its help says what it does; a
    "default: True" beside a flag that turns something off reads backwards)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if default is None or default is False or default == [] or default == argparse.SUPPRESS:
            return text
        if action.nargs == 0:  # store_true / store_false / store_const switches
            return text
        if "%(default)" in text or "(default:" in text:
            return text
        return super()._get_help_string(action) or text


# ------------------------------------------------------------------------------ discovery
def _commands() -> dict[str, tuple[str, str]]:
    """``{command: (module, one-line help)}`` from ``experiments/cmd_*.py`` without importing."""
    here = Path(__file__).resolve().parent
    out = {}
    for path in sorted(here.glob("cmd_*.py")):
        name = path.stem[4:].replace("_", "-")  # cmd_patient_stretch.py: patient-stretch
        try:
            doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        except (OSError, SyntaxError):
            doc = ""
        # the docstring's first paragraph, one line: "``rehabtwin x``: what it does ..."
        line = " ".join(doc.strip().split("\n\n")[0].split()) if doc.strip() else ""
        if line.startswith(("``", "rehabtwin")) and ": " in line:
            line = line.split(": ", 1)[1].strip()
        out[name] = (f"experiments.{path.stem}", line.replace("``", ""))
    return out


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``only`` the other commands get a placeholder parser (cheap)."""
    import importlib

    parser = argparse.ArgumentParser(
        prog="rehabtwin",
        description="Digital twin of a parallelogram rehabilitation robot (MuJoCo).",
        formatter_class=HelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, line) in _commands().items():
        if only is None or name == only:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(name, help=line, add_help=False)
    return parser


def expected_errors() -> tuple[type[BaseException], ...]:
    """What the CLI reports as one line: the project's root error and file errors."""
    from twin.errors import RehabTwinError

    return (RehabTwinError, OSError)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = _commands()
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=chosen if chosen in commands else "")
    if "" in argv:  # ``--out ''`` would be the current folder (Path('') is '.')
        after = argv[argv.index("") - 1] if argv.index("") else chosen
        print(
            f"rehabtwin {chosen}: error: an empty argument after {after}; give a value",
            file=sys.stderr,
        )
        return 2
    args = parser.parse_args(argv)
    try:
        outputs = getattr(args, "outputs", None)
        from experiments.store import preflight, route_mujoco_log

        if outputs is not None:  # the one output contract, checked before any work
            preflight(outputs(args))
        route_mujoco_log()  # MuJoCo's warnings into the run folder, not ./MUJOCO_LOG.TXT
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"rehabtwin {args.command}: interrupted", file=sys.stderr)
        return 130
    except expected_errors() as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        if isinstance(exc, OSError) and exc.filename:
            message = f"{exc.strerror or exc}: {exc.filename}"
        print(f"rehabtwin {args.command}: error: {message}", file=sys.stderr)
        return 2


# ------------------------------------------------------------------------------ shared options
def add_twin_args(p: argparse.ArgumentParser) -> None:
    """``--twin-preset NAME``, ``--config FILE`` and ``--set KEY=VALUE`` (dotted twin
    parameters)."""
    p.add_argument(
        "--twin-preset",
        default=None,
        metavar="NAME",
        help="start from a shipped twin preset (twin/presets/NAME.json: 'nominal', 'article' = "
        "the bench twin calibrated to the article's TS model); --set and flags apply on top; "
        "not with --config",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help='twin configuration file, JSON or TOML, nested sections (e.g. {"payload": '
        '{"mass": 2.0}}); missing keys keep the twin\'s defaults. Explicit values in it win '
        "over every flag left at its default",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="dotted twin parameter, repeatable, applied after --config (e.g. --set "
        "payload.mass=2 --set friction.enabled=false); units are the config's SI units",
    )
    p.add_argument(
        "--patient",
        default=None,
        metavar="NAME",
        help="a patient's arm at the handle (coupled twin): relaxed, spastic, rigid, weak, "
        "assist, resist, tremor or none (twin.patient.PROFILES; sets patient.* before --set)",
    )


def add_reference_args(p: argparse.ArgumentParser) -> None:
    """The ellipse of the article's Eq. 40 (each flag left out keeps the article's value)."""
    g = p.add_argument_group("ellipse (article Eq. 40: x = xc + a cos(omega t), y = yc + b sin)")
    g.add_argument(
        "--ellipse-a",
        type=float,
        default=None,
        metavar="M",
        help="semi-axis along x, m (default: 0.058)",
    )
    g.add_argument(
        "--ellipse-b",
        type=float,
        default=None,
        metavar="M",
        help="semi-axis along y, m (default: 0.11)",
    )
    g.add_argument(
        "--ellipse-xc",
        type=float,
        default=None,
        metavar="M",
        help="centre x from the motor axes, m (default: 0.1)",
    )
    g.add_argument(
        "--ellipse-yc",
        type=float,
        default=None,
        metavar="M",
        help="centre y from the motor axes, m (default: 0.32)",
    )
    g.add_argument(
        "--omega",
        type=float,
        default=None,
        metavar="RAD_S",
        help="angular rate of the path parameter, rad/s (default: 1.0, one lap per 2 pi s)",
    )


def reference_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The reference dict of a run spec from the ellipse flags (only those given)."""
    ref: dict[str, Any] = {"kind": "ellipse"}
    for flag, key in (
        ("ellipse_a", "a"),
        ("ellipse_b", "b"),
        ("ellipse_xc", "xc"),
        ("ellipse_yc", "yc"),
        ("omega", "omega"),
    ):
        value = getattr(args, flag, None)
        if value is not None:
            ref[key] = value
    return ref


def load_twin_file(path: Path) -> dict[str, Any]:
    """A twin config file (JSON or TOML) as a full nested dict (types checked).

    A twin preset file (JSON with ``"format": "rehabtwin.twin_preset/1"``, the layout of
    ``twin/presets/*.json`` and of ``identify calibrate --preset-out``) is read as its
    ``config`` mapping; any other ``format`` is refused.

    Raises
    ------
    ConfigError
        An unreadable or invalid file; a ``format`` that is not a twin preset's.
    """
    import json

    from twin.config import TwinConfig
    from twin.errors import ConfigError
    from twin.presets import FORMAT, names

    if Path(path).suffix.lower() == ".json" and Path(path).is_file():
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            data = None  # TwinConfig.load names the problem
        if isinstance(data, dict) and "format" in data:
            if data["format"] != FORMAT or not isinstance(data.get("config"), dict):
                raise ConfigError(
                    f"{str(path)!r} has format {data['format']!r}, not a twin config; give a "
                    f"config ({{section: {{key: value}}}}) or a {FORMAT!r} preset file with a "
                    f"'config' mapping, or a shipped preset with --twin-preset NAME "
                    f"({', '.join(names())})"
                )
            cfg = TwinConfig.from_dict(data["config"], source=f"twin preset file {str(path)!r}")
            cfg.validate()
            return cfg.to_dict()
    return TwinConfig.load(path).to_dict()


def preset_twin(name: str) -> dict[str, Any]:
    """The full twin dict of shipped preset ``name`` (``--twin-preset``).

    Raises
    ------
    ConfigError
        An unknown name (the message lists the valid ones).
    """
    from twin.presets import load

    return load(name).to_dict()


def base_twin(args: argparse.Namespace, config: Path | None = None) -> dict[str, Any]:
    """The twin before overrides: ``--twin-preset``, else ``--config`` (or ``config``), else the
    defaults.

    Raises
    ------
    ConfigError
        Both a preset and a config file; an unknown preset; a bad file.
    """
    from twin.config import TwinConfig
    from twin.errors import ConfigError

    preset = getattr(args, "twin_preset", None)
    config = getattr(args, "config", None) if config is None else config
    if preset is not None:
        if config is not None:
            raise ConfigError(
                f"give --twin-preset {preset} or a config file ({config}), not both; apply "
                "changes to the preset with --set KEY=VALUE"
            )
        return preset_twin(preset)
    return load_twin_file(config) if config is not None else TwinConfig().to_dict()


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"payload.mass=2"`` -> ``("payload.mass", 2.0)`` (:func:`twin.config.parse_override`)."""
    from twin.config import parse_override

    return parse_override(text)


def apply_overrides(twin: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Dotted overrides on a full twin dict (:meth:`twin.config.TwinConfig.with_overrides`)."""
    from twin.config import TwinConfig

    if not overrides:
        return twin
    return TwinConfig.from_dict(twin).with_overrides(overrides).to_dict()


def twin_from_args(args: argparse.Namespace, **flags: Any) -> dict[str, Any]:
    """Twin dict: defaults < ``--twin-preset`` or ``--config`` < ``--set`` < explicit flags
    (``flags`` given as dotted keys; a None value means the flag was not given and overrides
    nothing)."""
    from twin.patient import profile_overrides

    twin = base_twin(args)
    patient = getattr(args, "patient", None)
    overrides = profile_overrides(patient) if patient is not None else {}
    overrides |= dict(parse_assignment(s) for s in args.overrides)
    overrides |= {k: v for k, v in flags.items() if v is not None}
    return apply_overrides(twin, overrides)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
