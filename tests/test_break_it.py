"""Issue 24's break-it list: each case exits 2 with one line on stderr, before any work, and
writes nothing (the test's folder is byte-identical afterwards, hidden files included)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from experiments.cli import main
from twin.constants import ARTICLE_TS_ASSUMED_S as TS

QUICK = ["--duration", "0.3", "--controller", "pid"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("rec")
    assert main(["ellipse", "--out", str(base / "run"), *QUICK]) == 0
    return base / "run" / "record.npz"


# (argv with {tmp} the test's folder and {rec} a run record, what the one line must name)
CASES = [
    ("deferred --out {tmp}/afile.txt", "is a file, not a folder"),
    ("readings --out {tmp}/afile.txt", "is a file, not a folder"),
    ("tune validate --out {tmp}/afile.txt", "is a file, not a folder"),
    ("faults --out {tmp}/afile.txt --n 1", "is a file, not a folder"),
    ("ellipse --out {tmp}/e --set timing.delay=0.05", "timing.delay + timing.jitter"),
    ("sweep --out {tmp}/s --seed -1 --mc 2 --draw payload.mass=uniform:0,1", "seed must be"),
    ("faults --out {tmp}/f --seed -1 --n 1", "--seed must be >= 0"),
    ("ellipse --out {tmp}/e --duration 1e9", "GiB of memory"),
    ("view --shot-size abc --screenshot {tmp}/x.png --duration 0", "--shot-size"),
    ("sweep --out {tmp}/binary --payload 0", "results.jsonl"),
    ("view {tmp}/binary --duration 0", "results.jsonl: line 1"),
    ("render {rec} --out {tmp}/v.mp4 --elevation nan", "--elevation"),
    ("render {rec} --out {tmp}/v.mp4 --distance -1", "--distance"),
    ("render {rec} --out {tmp}/v.mp4 --azimuth inf", "--azimuth"),
    ("sweep --out {tmp}/s --mc 0", "--mc must be >= 1"),
    ("ellipse --out {empty}", "an empty argument after --out"),
    ("ellipse --out {tmp}/e --duration 1 --supervisor {sup}", "supervisor.period"),
    ("sweep --out {tmp}/s --plant bench --patient relaxed --payload 0", "plant 'bench' has none"),
    ("export --out {tmp}/x --patient relaxed", "--patient does not apply"),
    ("patient --out {tmp}/p --patient relaxed", "--patient relaxed is --profile relaxed"),
    ("identify calibrate --csv {tmp}/nope.csv --out {tmp}/c", "no such file"),
    # refused inside the work, before its first write: OUT is not even created
    ("export --controller nonsense --out {tmp}/x", "unknown controller"),
    ("export --controller pid --Ts 0.01 --out {tmp}/x", f"tuned at Ts = {TS:g}"),
]


@pytest.mark.parametrize(("template", "match"), CASES, ids=[c[0][:50] for c in CASES])
def test_a_bad_input_is_refused_first_in_one_line(template, match, tmp_path, record, capsys):
    (tmp_path / "afile.txt").write_text("a user's file\n")
    (tmp_path / "binary").mkdir()
    (tmp_path / "binary" / "results.jsonl").write_bytes(bytes(range(256)) * 8)
    whole = {"{empty}": "", "{sup}": '{"period": 100}'}
    argv = [
        whole.get(a, a.replace("{tmp}", str(tmp_path)).replace("{rec}", str(record)))
        for a in template.split()
    ]
    before = _snapshot(tmp_path)
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 10  # before any work
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"rehabtwin {argv[0]}: error: ") and match in err, err
    assert _snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile.txt", "binary"]


def test_a_read_only_folder_is_refused_before_the_campaign(tmp_path, monkeypatch, capsys):
    """``faults`` into a folder it cannot write: one line before any run (as root every folder
    is writable, so the permission check is what is made to say no)."""
    import experiments.store as store

    out = tmp_path / "ro"
    out.mkdir()
    real = os.access
    monkeypatch.setattr(store.os, "access", lambda p, m: False if Path(p) == out else real(p, m))
    capsys.readouterr()
    assert main(["faults", "--out", str(out), "--n", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is not writable" in err
    assert list(out.iterdir()) == []


def test_view_screenshot_without_chromium_is_one_line_with_the_install(monkeypatch, tmp_path):
    import experiments.cmd_view as view

    monkeypatch.setattr(view, "CHROMIUM", str(tmp_path / "no-chromium"))
    with pytest.raises(Exception, match="apt-get install chromium"):
        view.check_chromium()
    from twin.errors import RehabTwinError

    with pytest.raises(RehabTwinError):
        view.check_chromium()


def test_a_hand_edited_export_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["export", "--controller", "pid", "--out", str(out)]) == 0
    src = out / "rehab_pid.c"
    src.write_text(src.read_text() + "/* my fix */\n")
    edited = src.read_bytes()
    capsys.readouterr()
    assert main(["export", "--controller", "pid", "--out", str(out)]) == 2
    assert "rehab_pid.c was not written by rehabtwin, or was changed" in capsys.readouterr().err
    assert src.read_bytes() == edited
