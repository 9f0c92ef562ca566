"""Every example a command's ``--help`` gives is run here (tiny budgets), and the sweep file of
``sweep --help`` is accepted as printed; a help text that gains an ``e.g. --flag`` example
this file does not run fails :func:`test_every_help_example_is_run_here`."""

from __future__ import annotations

import argparse
import re
import textwrap
from pathlib import Path

import pytest

from experiments.cli import build_parser, main

QUICK = ["--duration", "0.5", "--controller", "pid"]
FAULT = '{"kind": "driver_stuck", "joint": "q1", "start": 2.0, "pwm": 255}'


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


def _help(path: tuple[str, ...]) -> str:
    """The command's ``--help`` text, its lines joined (wrapping undone)."""
    parser = dict(_leaves(build_parser()))[path]
    return " ".join(parser.format_help().split())


# (command whose help shows it, the example as printed, how it is run: argv with {out}, {tmp})
EXAMPLES = [
    (
        ("ellipse",),
        "--set payload.mass=2 --set friction.enabled=false",
        [
            "ellipse",
            "--out",
            "{out}",
            *QUICK,
            "--set",
            "payload.mass=2",
            "--set",
            "friction.enabled=false",
        ],
    ),
    (
        ("ellipse",),
        "--fault '" + FAULT + "'",
        [
            "ellipse",
            "--out",
            "{out}",
            "--controller",
            "pid",
            "--duration",
            "2.5",
            "--fault",
            FAULT,
            "--supervisor",
            "{}",
        ],
    ),
    (
        ("ellipse",),
        "'{}' for its defaults",
        ["ellipse", "--out", "{out}", *QUICK, "--supervisor", "{}"],
    ),
    (
        ("ellipse",),
        """(e.g. {"payload": {"mass": 2.0}})""",
        ["ellipse", "--out", "{out}", *QUICK, "--config", "{tmp}/twin.json"],
    ),
    (
        ("sweep",),
        "e.g. motor.motor_constant=normal:0.0596,0.0030",
        [
            "sweep",
            "--out",
            "{out}",
            *QUICK,
            "--mc",
            "2",
            "--no-progress",
            "--draw",
            "motor.motor_constant=normal:0.0596,0.0030",
        ],
    ),
    (
        ("export",),
        "e.g. deadzone_width=2",
        ["export", "--controller", "pid", "--out", "{out}", "--param", "deadzone_width=2"],
    ),
]
#: Flags an ``e.g. --flag`` of some help names, each run by an entry above.
RUN_FLAGS = {"--set", "--fault"}


@pytest.mark.parametrize(("path", "shown", "argv"), EXAMPLES, ids=[e[1][:40] for e in EXAMPLES])
def test_a_help_example_runs(path, shown, argv, tmp_path, capsys):
    assert " ".join(shown.split()) in _help(path), f"{shown!r} is no longer in the help"
    (tmp_path / "twin.json").write_text('{"payload": {"mass": 2.0}}\n')
    args = [a.replace("{out}", str(tmp_path / "out")).replace("{tmp}", str(tmp_path)) for a in argv]
    from experiments.outcome import EXIT_LIMITS, EXIT_OK, EXIT_STOPPED

    # the example runs to its end: ok, or (a fault injected) a limit exceeded / a safety stop
    assert main(args) in (EXIT_OK, EXIT_LIMITS, EXIT_STOPPED), capsys.readouterr().err


def test_every_help_example_is_run_here():
    shown = set()
    for path, parser in _leaves(build_parser()):
        text = " ".join(parser.format_help().split())
        shown |= {(path, m) for m in re.findall(r"e\.g\.,? (--[\w-]+)", text)}
    missing = sorted({f for _, f in shown} - RUN_FLAGS)
    assert not missing, f"help examples of {missing} are not run by this test"


def test_the_sweep_file_of_the_help_is_accepted_as_printed(tmp_path, capsys):
    """The ``--file`` example of ``sweep --help``, written out as printed (its base config too),
    runs: flags win over it, so a tiny budget keeps the test short."""
    parser = dict(_leaves(build_parser()))[("sweep",)]
    text = parser.format_help()
    block = text.split(
        "Sweep file (--file sweep.toml); flags given on the command line win over the file:\n", 1
    )[1].split("\nValid controllers", 1)[0]
    toml = textwrap.dedent(block)
    assert "known = []" in toml and "[grid]" in toml and "[mc]" in toml
    (tmp_path / "sweep.toml").write_text(toml)
    config = re.search(r'^config = "([^"]+)"', toml, re.M)
    assert config is not None
    (tmp_path / config.group(1)).write_text("{}\n")
    argv = [
        "sweep",
        "--file",
        str(tmp_path / "sweep.toml"),
        "--out",
        str(tmp_path / "o"),
        "--duration",
        "0.5",
        "--mc",
        "1",
        "--grid",
        "payload.mass=0",
        "--no-progress",
    ]
    assert main(argv) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "2 cases (2 computed" in out  # pid and pdc of the file, one draw, one payload
    assert Path(tmp_path / "o" / "summary.md").is_file()


def test_sweep_patient_reaches_every_case_and_the_summary(tmp_path, capsys):
    """``sweep --patient NAME`` puts the arm on every case (its numbers differ from the
    patient-free run), names it in the summary, and is refused on a plant without a handle."""
    import json

    def run(out: Path, *extra: str) -> dict:
        argv = ["sweep", "--out", str(out), "--payload", "0", *QUICK, "--no-progress", *extra]
        assert main(argv) == 0, capsys.readouterr().err
        (row,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
        return row

    free = run(tmp_path / "free")
    arm = run(tmp_path / "arm", "--patient", "relaxed")
    assert arm["spec"]["twin"]["patient"]["profile"] == "relaxed"
    assert arm["case"]["patient"] == "relaxed"
    assert arm["metrics"]["joint_rmse_deg"] != free["metrics"]["joint_rmse_deg"]
    header = (tmp_path / "arm" / "summary.md").read_text().splitlines()[0]
    assert "| patient |" in header
    assert "| patient |" not in (tmp_path / "free" / "summary.md").read_text().splitlines()[0]
    capsys.readouterr()
    argv = [
        "sweep",
        "--out",
        str(tmp_path / "b"),
        "--plant",
        "bench",
        "--patient",
        "relaxed",
        "--payload",
        "0",
        *QUICK,
        "--no-progress",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "plant 'bench' has none" in err
    assert not (tmp_path / "b").exists()
