"""One output contract for every command (experiments.store.Outputs / preflight / writing), in
the dm_control suite-test shape: the commands are enumerated from the CLI's own registry (every
leaf parser: ``rehabtwin CMD [STAGE]``), so a command added later is covered without editing
this file -- or fails here until it declares what it writes.

For each command: a folder holding a user's file of the same name as each of its outputs -> the
file survives and the command refuses with exit 2 in one line, before any work; a folder whose
lock another process holds -> exit 2 naming that process's pid, nothing changed."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli import build_parser, main
from experiments.store import LOCK, MANIFEST, OwnedFiles

ROOT = Path(__file__).resolve().parents[1]


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """``(path, parser)`` of every leaf command of the CLI's parser tree."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


LEAVES = dict(_leaves(build_parser()))

# What a command needs besides its output to parse (its required inputs); {rec}: a run record.
# A command missing here runs with ``--out FOLDER`` alone.
INPUTS: dict[tuple[str, ...], list[str]] = {
    ("render",): ["{rec}"],
    ("identify", "calibrate"): ["--from-article"],
    ("view",): ["--duration", "0"],
    ("patient-stretch",): ["--grade", "1", "--speed", "3"],
    ("identify", "ts-model"): ["--joint", "q1"],
    ("tune", "lmi"): ["--joint", "q1", "--decay", "0.2"],
    ("tune", "verdict"): ["--runs", "{out}"],
}
# Where a command's output goes, when it is not ``--out FOLDER``.
TARGET: dict[tuple[str, ...], list[str]] = {
    ("render",): ["--out", "{out}/video.mp4", "--still", "{out}/last.png"],
    ("view",): ["--screenshot", "{out}/shot.png"],
}


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    """A run record for the commands that read one (a short ellipse run)."""
    base = tmp_path_factory.mktemp("rec")
    assert (
        main(["ellipse", "--out", str(base / "run"), "--duration", "0.3", "--controller", "pid"])
        == 0
    )
    return base / "run" / "record.npz"


def _argv(path: tuple[str, ...], out: Path, rec: Path) -> list[str]:
    extra = INPUTS.get(path, []) + TARGET.get(path, ["--out", "{out}"])
    return [*path, *(a.format(out=out, rec=rec) for a in extra)]


def _declared(argv: list[str]):
    """The command's own declaration of what it writes (its parser's ``outputs``)."""
    args = build_parser(only=argv[0]).parse_args(argv)
    return args.outputs(args)


def _concrete(name: str) -> str:
    """A file name a declared name or pattern matches (``figures/*.png`` -> ``figures/x.png``)."""
    return name.replace("**/", "").replace("*", "x").replace("?", "x")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_every_command_declares_what_it_writes():
    missing = [" ".join(p) for p, parser in LEAVES.items() if "outputs" not in parser._defaults]
    assert not missing, f"commands without an outputs declaration (experiments.store): {missing}"
    assert len(LEAVES) >= 20  # ellipse ... view, with identify's and tune's stages


@pytest.mark.parametrize("path", list(LEAVES), ids=[" ".join(p) for p in LEAVES])
def test_a_users_file_of_each_output_name_survives(path, tmp_path, record, capsys):
    out = tmp_path / "mine"
    argv = _argv(path, out, record)
    declared = _declared(argv)
    assert declared is not None, f"{argv} declares no output"
    mine: dict[Path, bytes] = {}
    for o in declared.all():
        for name in o.names:
            p = Path(o.folder) / _concrete(name)
            p.parent.mkdir(parents=True, exist_ok=True)
            data = f"a user's {name}, not rehabtwin's\n".encode()
            p.write_bytes(data)
            mine[p] = data
    assert mine
    before = {o.folder: _snapshot(Path(o.folder)) for o in declared.all()}
    capsys.readouterr()
    t0 = time.perf_counter()
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    for p, data in mine.items():
        assert p.read_bytes() == data, f"{argv}: {p} was replaced"
    assert rc in (0, 2), (rc, err)
    if rc == 2:  # refused: before any work, in one line, nothing written
        assert time.perf_counter() - t0 < 5, "the refusal came after work"
        assert len(err.splitlines()) == 1 and "was not written by rehabtwin" in err, err
        assert {o.folder: _snapshot(Path(o.folder)) for o in declared.all()} == before


HOLDER = """
import sys, time
from experiments.store import FolderLock
locks = [FolderLock(p, command="a first writer").acquire() for p in sys.argv[1:]]
print("held", flush=True)
time.sleep(120)
"""


@pytest.fixture(scope="module")
def held(tmp_path_factory, record):
    """One folder per command, each locked by ONE other process (the first writer)."""
    base = tmp_path_factory.mktemp("held")
    folders = {}
    for path in LEAVES:
        out = base / "_".join(path)
        for o in _declared(_argv(path, out, record)).all():
            folders.setdefault(path, set()).add(Path(o.folder))
    every = sorted({str(f) for fs in folders.values() for f in fs})
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, *every], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    yield base, proc.pid
    proc.kill()
    proc.wait()


@pytest.mark.parametrize("path", list(LEAVES), ids=[" ".join(p) for p in LEAVES])
def test_a_second_writer_is_refused_at_once_naming_the_first(path, held, record, capsys):
    base, pid = held
    out = base / "_".join(path)
    argv = _argv(path, out, record)
    folders = [Path(o.folder) for o in _declared(argv).all()]
    before = {f: _snapshot(f) for f in folders}
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 5
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"pid {pid}" in err and "another process" in err, err
    assert {f: _snapshot(f) for f in folders} == before


# ------------------------------------------------------------------------------ the manifest
def test_a_killed_writers_unsealed_entry_never_lets_a_users_file_go(tmp_path, capsys):
    """A kill -9 leaves names claimed without a digest; a user's file of such a name later is
    neither removed nor overwritten: the next run refuses it (exit 2)."""
    out = tmp_path / "run"
    argv = ["ellipse", "--out", str(out), "--duration", "0.3", "--controller", "pid"]
    assert main(argv) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert all(isinstance(d, str) for d in manifest["files"].values())  # sealed
    manifest["files"]["tracking.png"] = None  # as a writer killed before it wrote the figure
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / "tracking.png").write_bytes(b"\x89PNG the user's own figure")
    capsys.readouterr()
    assert main(argv) == 2
    assert "tracking.png was not written by rehabtwin" in capsys.readouterr().err
    assert (out / "tracking.png").read_bytes() == b"\x89PNG the user's own figure"
    files = OwnedFiles(out)
    removed = sorted(files.remove_previous())
    assert removed == ["config.json", "metrics.json", "record.npz", "status.json"]
    assert (out / "tracking.png").read_bytes() == b"\x89PNG the user's own figure"


def test_each_write_lands_in_the_manifest_with_its_digest_as_it_happens(tmp_path):
    """While a command writes, every atomic write is listed with its SHA-256 before it lands
    (a kill at any point leaves a manifest that vouches for the file), and a foreign file is
    never replaced, even one the command did not declare."""
    import hashlib

    from experiments.store import FolderError, Outputs, writing
    from twin.record import atomic_write_text

    out = tmp_path / "o"
    out.mkdir()
    (out / "theirs.txt").write_text("theirs\n")
    with writing(Outputs(out, ("a.txt",), command="test")):
        atomic_write_text(out / "a.txt", "one\n")
        listed = json.loads((out / MANIFEST).read_text())  # listed before it landed
        digest = hashlib.sha256(b"one\n").hexdigest()
        assert digest in (listed["files"]["a.txt"], listed.get("pending", {}).get("a.txt"))
        assert listed["writers"]["a.txt"] == "test"
        atomic_write_text(out / "sub" / "b.txt", "two\n")  # undeclared, new: listed
        with pytest.raises(FolderError, match=r"theirs\.txt"):
            atomic_write_text(out / "theirs.txt", "overwritten\n")
    assert (out / "theirs.txt").read_text() == "theirs\n"
    sealed = json.loads((out / MANIFEST).read_text())
    assert set(sealed["files"]) == {"a.txt", "sub/b.txt"} and "pending" not in sealed
    assert sealed["files"]["a.txt"] == digest
    assert (
        not (out / LOCK).read_text() or json.loads((out / LOCK).read_text())["pid"] == os.getpid()
    )


def test_a_rerun_removes_only_its_own_commands_earlier_files(tmp_path):
    from experiments.store import Outputs, writing
    from twin.record import atomic_write_text

    out = tmp_path / "shared"
    with writing(Outputs(out, ("a.md",), command="one")):
        atomic_write_text(out / "a.md", "a\n")
        atomic_write_text(out / "a_extra.md", "stale next time\n")
    with writing(Outputs(out, ("b.md",), command="two")):
        atomic_write_text(out / "b.md", "b\n")
    with writing(Outputs(out, ("a.md",), command="one")):  # its re-run: a_extra.md goes
        atomic_write_text(out / "a.md", "a again\n")
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["a.md", "b.md"]


def test_render_replaces_a_foreign_video_only_with_force(tmp_path, record, capsys):
    out = tmp_path / "v.gif"
    out.write_bytes(b"GIF89a the user's own animation")
    base = [
        "render",
        str(record),
        "--out",
        str(out),
        "--quiet",
        "--width",
        "64",
        "--height",
        "48",
        "--fps",
        "5",
        "--end",
        "0.1",
    ]
    assert main(base) == 2
    assert out.read_bytes() == b"GIF89a the user's own animation"
    assert main([*base, "--force"]) == 0
    assert out.read_bytes() != b"GIF89a the user's own animation"
    assert main(base) == 0  # now its own: replaced without --force


# ------------------------------------------------------------------------------ the store key
def test_a_model_edit_between_two_runs_of_a_sweep_recomputes(tmp_path, monkeypatch, capsys):
    """The store key covers the model files: the same sweep after an edit of robot.xml (the
    coupler's mass 0.45 -> 2.45 kg, in a copy the plants are pointed at) computes its case again,
    says so, and stores other numbers."""
    import shutil

    import models

    copy = tmp_path / "models" / "parallelogram"
    shutil.copytree(Path(models.__file__).parent / "parallelogram", copy)
    for name, path in list(models.SCENES.items()):
        monkeypatch.setitem(models.SCENES, name, copy / Path(path).name)
    out = tmp_path / "sweep"
    argv = [
        "sweep",
        "--out",
        str(out),
        "--payload",
        "0",
        "--duration",
        "0.5",
        "--controller",
        "pid",
        "--no-progress",
    ]

    def rmse() -> float:
        (row,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
        return row["metrics"]["handle_error_mm"]["rms_mm"]

    assert main(argv) == 0
    assert "(1 computed, 0 from the store)" in capsys.readouterr().out
    first = rmse()
    assert main(argv) == 0
    assert "(0 computed, 1 from the store)" in capsys.readouterr().out
    robot = copy / "robot.xml"
    text = robot.read_text()
    assert text.count('mass="0.45"') == 1
    robot.write_text(text.replace('mass="0.45"', 'mass="2.45"'))  # scene.xml untouched: the
    assert main(argv) == 0  # plant's cache keys on every file the scene includes (twin.plant)
    got = capsys.readouterr()
    assert "(1 computed, 0 from the store)" in got.out
    assert "another model or code (model " in got.err and "1 stored row(s) removed" in got.err
    assert rmse() != first  # the heavier coupler's numbers, not the stored ones
    config = json.loads((out / "sweep.json").read_text())["produced_by"]
    from experiments.provenance import model_fingerprint

    assert config["model"] == model_fingerprint()


def test_a_run_folder_names_what_produced_it(tmp_path):
    from experiments.provenance import code_fingerprint, model_fingerprint
    from experiments.spec import RunSpec

    out = tmp_path / "run"
    assert main(["ellipse", "--out", str(out), "--duration", "0.3", "--controller", "pid"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["produced_by"] == {"model": model_fingerprint(), "code": code_fingerprint()}
    RunSpec.from_dict(config)  # still the spec: it re-runs as written


def test_a_command_that_fails_before_its_first_write_leaves_the_folder_as_it_was(tmp_path):
    """A refusal found late (inside the work, before any file lands) changes nothing: the folder
    is not created, and an earlier run's files are neither cleaned nor re-listed."""
    from experiments.store import Outputs, writing
    from twin.errors import ConfigError
    from twin.record import atomic_write_text

    new = tmp_path / "new"
    with pytest.raises(ConfigError), writing(Outputs(new, ("a.md",), command="one")):
        raise ConfigError("found late")
    assert not new.exists()
    out = tmp_path / "old"
    with writing(Outputs(out, ("a.md",), command="one")):
        atomic_write_text(out / "a.md", "the earlier run\n")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != LOCK}
    with pytest.raises(ConfigError), writing(Outputs(out, ("a.md",), command="one")):
        raise ConfigError("found late")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != LOCK} == before


def test_a_kill_between_the_manifest_and_the_rename_keeps_the_file_vouched(tmp_path, monkeypatch):
    """The manifest lists a file's new digest (pending) before the rename: whether the kill
    comes before or after the rename, the file on disk is vouched for and a re-run owns it."""
    from experiments.store import Outputs, OwnedFiles, writing
    from twin import record
    from twin.record import atomic_write_text

    out = tmp_path / "k"
    with writing(Outputs(out, ("s.json",), command="t")):
        atomic_write_text(out / "s.json", "old\n")

    class Killed(BaseException):
        pass

    def kill(path, tmp):  # after the store's hook listed the landing: the rename never happens
        if Path(path).name == "s.json":
            raise Killed

    monkeypatch.setattr(record, "BEFORE_REPLACE", [*record.BEFORE_REPLACE, kill])
    files = OwnedFiles(out, writer="t")  # a writer that dies there: nothing after runs
    files.track(auto=True)
    with pytest.raises(Killed):
        atomic_write_text(out / "s.json", "new\n")
    files.untrack()
    assert "pending" in json.loads((out / MANIFEST).read_text())
    assert (out / "s.json").read_text() == "old\n"
    assert OwnedFiles(out).foreign(["s.json"]) == []  # the old content: still vouched for
    (out / "s.json").write_text("new\n")  # as if the rename had happened before the kill
    assert OwnedFiles(out).foreign(["s.json"]) == []
    (out / "s.json").write_text("a user's edit\n")
    assert OwnedFiles(out).foreign(["s.json"]) == ["s.json"]


# ------------------------------------------------------------------ folders before manifests
def test_a_paper_folder_written_before_manifests_is_adopted(tmp_path, capsys):
    """A ``paper`` folder without a manifest whose ``sections/<name>.json`` is a section record
    (``section`` = ``<name>``, ``inputs``) is adopted as ``ellipse``/``compare``/``sweep`` adopt
    theirs: the files of the paper's names are its own, a re-run goes on; a file of a paper
    pattern it cannot recognise by name (``sections/notes.json``) still refuses it, and so does
    a folder without a section record; the user's other files survive."""
    tiny = [
        "--epochs",
        "2",
        "--settings",
        "1x3",
        "--sine-duration",
        "2",
        "--ellipse-duration",
        "1",
        "--no-progress",
        "--only",
        "gains6_8",
    ]
    out = tmp_path / "paper"
    (out / "figures").mkdir(parents=True)
    (out / "report.md").write_text("# The article regenerated on the twin\n(the old report)\n")
    (out / "figures" / "sine_q1.png").write_bytes(b"\x89PNG the old run's figure")
    mine = {"notes.txt": b"my notes\n", "figures/mine.png": b"\x89PNG a figure of mine"}
    for name, data in mine.items():
        (out / name).write_bytes(data)
    argv = ["paper", "--out", str(out), *tiny]
    capsys.readouterr()
    assert main(argv) == 2  # no section record: nothing vouches for report.md
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    (out / "sections").mkdir()
    record = {
        "section": "gains6_8",
        "status": "ok",
        "inputs": {"budget": "old"},
        "markdown": "",
        "data": None,
        "error": None,
    }
    (out / "sections" / "gains6_8.json").write_text(json.dumps(record))
    (out / "sections" / "notes.json").write_bytes(b'{"mine": 1}')
    assert main(argv) == 2  # a sections/ file that is not a section of the paper's
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "sections/notes.json" in err, err
    (out / "sections" / "notes.json").unlink()
    assert not (out / ".rehabtwin-files.json").exists()
    assert main(argv) == 0
    assert "(the old report)" not in (out / "report.md").read_text()
    section = json.loads((out / "sections" / "gains6_8.json").read_text())
    assert section["inputs"] != {"budget": "old"}
    for name, data in mine.items():
        assert (out / name).read_bytes() == data, name
    listed = json.loads((out / ".rehabtwin-files.json").read_text())["files"]
    assert {"report.md", "sections/gains6_8.json", "figures/sine_q1.png"} <= set(listed)
    assert "notes.txt" not in listed and "figures/mine.png" not in listed
