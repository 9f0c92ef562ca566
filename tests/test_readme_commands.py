"""Every command the README documents runs: its default path, with short budgets.

The README is read, not copied: every ``rehabtwin …`` line of its fenced code blocks, every
backticked ``rehabtwin …`` in its tables (command templates such as ``--out DIR [--full]`` are
reduced to their default path: optional ``[...]`` groups dropped, ``a|b|c`` alternatives each
run, placeholders filled) and every backticked one in its prose that is a complete command line,
plus ``make run`` through the Makefile's recipe.  A newly documented command is therefore
covered without editing this file; one that is slow gets its short-budget flag in
:data:`FAST` (never a skip without a reason, :data:`SKIP`).

Each command runs in-process (``experiments.cli.main``) in README order, in one scratch working
directory (what a command writes under ``reports/`` or ``docs/img/`` lands there, and later
commands find the runs earlier ones wrote), and must exit 0.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: Short budgets, by command path: flag -> value (None: drop the flag).  Each has its reason.
FAST: dict[tuple[str, ...], dict[str, str | None]] = {
    # one second of the ellipse instead of two laps: the command path is the same
    ("ellipse",): {"--duration": "1"},
    ("compare",): {"--duration": "1"},
    ("sweep",): {"--duration": "1", "--no-progress": ""},
    # the smallest budget of every section (tests/test_paper.py's TINY)
    ("paper",): {
        "--epochs": "2",
        "--settings": "1x3",
        "--sine-duration": "2",
        "--ellipse-duration": "1",
        "--no-progress": "",
    },
    # 27 rules x 4 consequents need more than 108 samples
    ("identify", "table3"): {"--epochs": "2", "--samples": "200", "--no-plots": ""},
    ("identify", "ts-model"): {"--epochs": "2", "--duration": "5"},  # i26
    ("identify", "startup"): {"--mc": "1"},
    # the article twin on one grid point (its §4.4 run and the fit are the same path)
    ("identify", "calibrate"): {
        "--max-iters": "2",
        "--samples": "120",
        "--coulomb-grid": "0.1",
        "--deadzone-grid": "1",
    },
    ("tune", "table5"): {"--settings": "1x3"},
    ("tune", "table7"): {"--settings": "1x3"},
    ("tune", "campaign"): {"--settings": "1x3"},
    # --ship writes the tuned gains into controllers/data/ (the source tree): never from a test
    # (and one PDC law of the two: the same GWO path, half its runs)
    ("tune", "coupled"): {
        "--iterations": "1",
        "--agents": "3",
        "--ship": None,
        "--quiet": "",
        "--pdc-laws": "inverse",
    },
    # a short video: the path (ghost, layout, writer) is the same; the start time must lie in
    # the one-second record the fast ellipse wrote
    ("render",): {
        "--width": "64",
        "--height": "48",
        "--fps": "4",
        "--start": None,
        "--end": None,
        "--quiet": "",
    },
    # a free port, and exit at once (the live twin runs for a second)
    ("view",): {"--port": "0", "--duration": "1", "--shot-after": "0.5"},
    # the reading study on the TS model only, one dead-zone width (the twin stage runs the same
    # laws through RunSpecs; tests/test_article_readings.py covers the kernel = the controller)
    ("readings",): {"--twin-top": "0", "--dz-widths": "6"},
    # one controller, one profile, the stiff loop and one admittance stiffness, half a second
    ("patient",): {
        "--duration": "0.5",
        "--controller": "pid",
        "--profile": "relaxed",
        "--stiffness": "2000",
    },
    # one fault kind, one instant, one controller, a short horizon after it
    ("faults",): {
        "--n": "1",
        "--controller": "pid",
        "--fault": "driver_stuck",
        "--horizon": "0.3",
        "--settle": "0.2",
    },
}
#: Flags whose documented value is replaced wherever they appear (a Monte-Carlo sweep's draws).
REPLACE: dict[str, str] = {"--mc": "2"}
#: A sweep preset documented without ``--mc`` runs its own number of draws (robustness: 10 000):
#: the test gives it this many.
PRESET_DRAWS = "2"
#: Commands run once however often the README documents them (the first line): their other
#: documented lines differ in option values their short budget replaces or in defaults given
#: explicitly (``--Ts 0.02``, ``--twin article``), and each costs seconds even at that budget.
ONCE: set[tuple[str, ...]] = {
    ("paper",),
    ("readings",),
    ("patient",),
    ("faults",),
    ("tune", "campaign"),
    ("tune", "article-poles"),
    ("tune", "coupled"),
    ("tune", "validate"),
}
#: Documented commands whose documented exit status is not 0 (matched on a text of the line),
#: with that status: the README says why beside each (experiments/outcome.py).
EXPECTED_EXIT: dict[str, int] = {
    '"kind": "driver_stuck"': 3,  # the stuck bridge's full-scale PWM passes the saturation limit
    # the README: no trip, exit 3 all the same (the position loop drives the trembling hand
    # past 0.25 m/s: robot_driven_speed)
    "--patient tremor --supervisor": 3,
    # the README: a decay rate no gain reaches is refused with its margin (i26)
    "tune lmi --joint q1 --decay 0.5 --u-max 1": 2,
}
#: Commands not run, each with its reason (matched on the command path / a flag).
SKIP: dict[str, str] = {
    "make test": "it runs this test suite (and ruff) itself",
    "make bench": "the benchmarks run for minutes by design; benchmarks/ has its own checks",
}
#: Command paths not run, each with its reason (their documented lines must still parse:
#: test_skipped_commands_still_parse).
SKIP_PATHS: dict[tuple[str, ...], str] = {
    ("deferred",): (
        "no budget flag: its default is 126 runs of two laps on the batch backend (about 2 min "
        "on 2 cores); tests/test_deferred.py runs its conditions, levels and batch = inline on "
        "short runs"
    ),
    ("tune", "stability"): (
        "no budget flag: it runs each shipped controller's main job and solves the LMIs (about "
        "1 min); tests/test_stability.py checks the region-restricted check on known cases and "
        "on a shipped gain set"
    ),
    ("tune", "coupled"): (
        "no budget flag brings it near this file's ~90 s: even at --iterations 1 --agents 3 "
        "--pdc-laws inverse it runs a GWO over the 10 batched scenario twins per law and the "
        "held-out validation (82 s on the 2-core machine under load; `tune validate`, run "
        "here, is that validation)"
    ),
    ("tune", "verdict"): (
        "it reads the GWO run files of `tune coupled` (skipped above) and runs each selected "
        "gain set over 1 000 Monte-Carlo twins per belief (about 25 CPU-min); "
        "tests/test_verdict.py and tests/test_verdict_runs.py check its bootstrap, its driver "
        "against the registry's controller and its calibration cache against calibrating per run"
    ),
}
#: Fills for the placeholders of the command tables.
PLACEHOLDERS: dict[str, str] = {
    "DIR": "reports/readme_{name}",
    "NAME": "pdc",
    "RUN": "reports/ellipse",
    "FILE.mp4|.gif": "reports/readme_video.gif",
    "FILE.mp4": "reports/readme_video.mp4",
}


# ------------------------------------------------------------------------------ reading
def _fenced(text: str) -> tuple[list[str], str]:
    """Command lines of the fenced blocks (not ```python), and the text outside them."""
    lines, prose, block, lang = [], [], None, ""
    for line in text.splitlines():
        if line.startswith("```"):
            if block is None:
                block, lang = [], line[3:].strip()
            else:
                if lang in ("", "bash", "sh", "shell", "console"):
                    joined = "\n".join(block).replace("\\\n", " ")
                    lines += [ln for ln in joined.splitlines() if ln.strip()]
                block = None
            continue
        (block if block is not None else prose).append(line)
    return lines, "\n".join(prose)


def _strip_comment(line: str) -> str:
    return re.sub(r"\s+#.*$", "", line).strip()


def _template(cell: str) -> list[str]:
    """A table's command template reduced to its default path(s)."""
    text = cell.replace("\\|", "|")
    while re.search(r"\[[^\[\]]*\]", text):  # optional groups, innermost first
        text = re.sub(r"\s*\[[^\[\]]*\]", "", text)
    words = text.split()
    out = [[]]
    for w in words:
        if w in PLACEHOLDERS:
            w = PLACEHOLDERS[w]
        if "|" in w and not w.startswith("-") and "=" not in w:  # alternatives: each runs
            out = [[*o, alt] for o in out for alt in w.split("|") if alt]
        else:
            out = [[*o, w] for o in out]
    cmds = []
    for o in out:
        name = "_".join(x for x in o[1:3] if not x.startswith("-"))
        cmds.append(" ".join(o).replace("{name}", name.replace("-", "_")))
    return cmds


def _parses(cmd: str) -> bool:
    """Whether a prose span is a complete command line (not a command's bare name)."""
    import contextlib
    import io

    from experiments.cli import build_parser

    words = shlex.split(cmd)[1:]
    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            build_parser(only=words[0] if words else "").parse_args(words)
    except SystemExit as exc:
        return exc.code == 0  # --help
    return True


def readme_commands() -> list[tuple[str, str]]:
    """``(where, command line)`` of every documented command, in README order, deduplicated."""
    from experiments.cli import _commands

    text = README.read_text(encoding="utf-8")
    fenced, prose = _fenced(text)
    found: list[tuple[str, str]] = []
    for line in fenced:
        line = _strip_comment(line)
        if line.startswith(("rehabtwin ", "make ")):
            found.append(("code block", line))
    table = "\n".join(ln for ln in prose.splitlines() if ln.lstrip().startswith("|"))
    text = "\n".join(ln for ln in prose.splitlines() if not ln.lstrip().startswith("|"))
    for span in re.findall(r"`(rehabtwin [^`]+)`", table):
        found += [("table", cmd) for cmd in _template(span)]
    # prose: backticked command lines (they may wrap over lines), when complete command lines
    for span in re.findall(r"`(rehabtwin [^`]+)`", text.replace("\n", " ")):
        span = " ".join(span.split())
        if "COMMAND" in span:  # `rehabtwin COMMAND --help`: every command's help
            if "--help" in span:
                found += [("prose", f"rehabtwin {c} --help") for c in _commands()]
            continue
        found += [("prose", cmd) for cmd in _template(span) if _parses(cmd)]
    seen, out = set(), []
    for where, cmd in found:
        key = " ".join(cmd.split())
        if key not in seen:
            seen.add(key)
            out.append((where, key))
    return out


def _make_recipe(target: str) -> list[str]:
    """The ``rehabtwin`` lines of a Makefile target's recipe."""
    lines = (ROOT / "Makefile").read_text(encoding="utf-8").splitlines()
    start = lines.index(next(ln for ln in lines if ln.startswith(f"{target}:")))
    recipe = []
    for ln in lines[start + 1 :]:
        if not ln.startswith("\t"):
            break
        m = re.search(r"\$\(BIN\)/rehabtwin (.*)$", ln)
        if m:
            recipe.append("rehabtwin " + m.group(1).strip())
    return recipe


def _argv(cmd: str) -> list[str]:
    """The command line as arguments, with its short budget (:data:`FAST`)."""
    words = shlex.split(cmd)[1:]
    path = tuple(w for w in words[:2] if not w.startswith("-"))
    fast = FAST.get(path[:2]) or FAST.get(path[:1]) or {}
    out: list[str] = []
    i = 0
    while i < len(words):
        w = words[i]
        if w in fast:
            takes_value = i + 1 < len(words) and not words[i + 1].startswith("--")
            i += 2 if takes_value and fast[w] != "" else 1
            continue
        out.append(w)
        i += 1
    for flag, value in fast.items():
        if value is None:
            continue
        if flag == "--shot-after" and "--screenshot" not in out:
            continue
        if flag == "--duration" and path[:1] == ("view",) and "--screenshot" in out:
            continue
        out += [flag] if value == "" else [flag, value]
    for flag, value in REPLACE.items():
        if flag in out and out.index(flag) + 1 < len(out):
            out[out.index(flag) + 1] = value
    if path[:1] == ("sweep",) and "--preset" in out and "--mc" not in out:
        out += ["--mc", PRESET_DRAWS]
    return out


def _same_run(argv: list[str]) -> str:
    """What a command line computes: its parsed options, its output folder left out (two
    documented lines that differ only in --out, or in options left at their defaults, run
    once)."""
    import contextlib
    import io

    from experiments.cli import build_parser

    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            ns = vars(build_parser(only=argv[0] if argv else "").parse_args(argv))
    except SystemExit:
        return " ".join(argv)
    path = [w for w in argv[:2] if not w.startswith("-")]
    if path[:1] != ["export"]:  # an export's folder is what later lines use (--sil DIR)
        ns.pop("out", None)
    return repr(sorted((k, repr(v)) for k, v in ns.items() if k != "func")) + repr(path)


def _cases() -> list[pytest.param]:
    cases = []
    computed: set[str] = set()
    for where, cmd in readme_commands():
        if cmd.startswith("rehabtwin "):
            argv = _argv(cmd)
            path = tuple(w for w in argv[:2] if not w.startswith("-"))
            key = f"once: {path}" if path in ONCE else _same_run(argv)
            if key in computed:
                continue
            computed.add(key)
            if path in SKIP_PATHS:
                skip = pytest.mark.skip(reason=SKIP_PATHS[path])
                cases.append(pytest.param(where, cmd, id=cmd, marks=skip))
                continue
        if cmd.startswith("make "):
            target = cmd.split()[1]
            if cmd in SKIP:
                cases.append(
                    pytest.param(where, cmd, id=cmd, marks=pytest.mark.skip(reason=SKIP[cmd]))
                )
                continue
            for sub in _make_recipe(target):
                computed.add(_same_run(_argv(sub)))
                cases.append(pytest.param(f"{cmd} (Makefile)", sub, id=f"{cmd}: {sub}"))
            continue
        marks = []
        if "--screenshot" in cmd:
            from experiments.cmd_view import CHROMIUM

            if not Path(CHROMIUM).is_file():
                why = f"the capture needs Debian's chromium ({CHROMIUM}: apt-get install chromium)"
                marks.append(pytest.mark.skip(reason=why))
        cases.append(pytest.param(where, cmd, id=cmd, marks=marks))
    return cases


# ------------------------------------------------------------------------------ the tests
def test_the_readme_reader_finds_the_documented_commands():
    cmds = [c for _, c in readme_commands()]
    # what the README documents today (a command dropped from the reader would silently go)
    for must in (
        "rehabtwin identify ts --out",
        "rehabtwin tune validate --out",
        "rehabtwin view --live",
        "rehabtwin paper --out",
        "make run",
    ):
        assert any(c.startswith(must) for c in cmds), must
    assert not any("[" in c or "DIR" in c.split() or "|" in c for c in cmds), cmds
    assert _make_recipe("run") and all(c.startswith("rehabtwin ") for c in _make_recipe("run"))
    # the short budgets replace a flag's value or add it, never leave it twice
    argv = _argv("rehabtwin ellipse --out x --duration 12 --payload 1.5")
    assert argv == ["ellipse", "--out", "x", "--payload", "1.5", "--duration", "1"]
    assert "--ship" not in _argv("rehabtwin tune coupled --out x --ship")


def test_skipped_commands_still_parse():
    """A documented command this file does not run still parses: its flags exist."""
    from experiments.cli import build_parser

    for _, cmd in readme_commands():
        words = shlex.split(cmd)[1:]
        if cmd.startswith("rehabtwin ") and tuple(words[:2]) in SKIP_PATHS:
            build_parser(only=words[0]).parse_args(words)  # SystemExit(2) on a bad flag


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


@pytest.mark.slow
@pytest.mark.parametrize(("where", "cmd"), _cases())
def test_documented_command_runs(where, cmd, workdir, monkeypatch, capsys):
    from experiments.cli import main

    monkeypatch.chdir(workdir)
    argv = _argv(cmd)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: the documented line does not parse
        rc = exc.code if isinstance(exc.code, int) else 2
    captured = capsys.readouterr()
    expected = next((c for text, c in EXPECTED_EXIT.items() if text in cmd), 0)
    assert rc == expected, (
        f"documented command ({where}) `{cmd}` ran as `rehabtwin {shlex.join(argv)}` and "
        f"exited {rc}: {captured.err.strip()[-800:]}"
    )


def test_the_stated_workspace_is_the_one_the_safety_monitor_uses():
    """One source of truth: the README's and twin/safety.py's workspace radii are what the
    monitor checks (``SafetyLimits().workspace_radii``, computed from the links), and that is the
    closed form of the links l1 = 0.2 m, l3 + l5 = 0.3 m with cos(q2) >= 0.05:
    r = sqrt(l1² + (l3+l5)² ∓ 2 l1 (l3+l5) sqrt(1 − 0.05²)) = 0.10075 / 0.49985 m (by hand)."""
    import twin.safety
    from twin.safety import SafetyLimits

    lo, hi = SafetyLimits().workspace_radii
    assert (lo, hi) == pytest.approx((0.100748, 0.499850), abs=1e-6)
    stated = f"{lo:.4f}–{hi:.4f} m"
    readme = " ".join(README.read_text(encoding="utf-8").split())
    assert f"workspace ({stated}" in readme
    doc = " ".join((twin.safety.__doc__ or "").split())
    assert f"{lo:.4f} m .. {hi:.4f} m" in doc
