"""Files are safe: bad input is one line, exit 2, and leaves --out byte-identical; a run removes
only what it wrote; a sweep folder belongs to one definition; one writer at a time; a killed
writer's status reads as interrupted; a Dask sweep without workers fails after its timeout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--duration", "0.5", "--controller", "pid"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too) with its bytes."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A good ellipse run folder and a good sweep folder, copied fresh for each test."""
    base = tmp_path_factory.mktemp("good")
    assert main(["ellipse", "--out", str(base / "run"), *QUICK]) == 0
    sweep = ["sweep", "--out", str(base / "sweep"), "--grid", "payload.mass=0,1", "--records"]
    assert main([*sweep, *QUICK, "--no-progress"]) == 0
    rec = RunRecord.load(base / "run" / "record.npz")
    rec.channels["q"] = rec["q"].copy()
    rec.channels["q"][3, 1] = np.nan
    rec.save(base / "nan.npz")
    (base / "junk.npz").write_bytes(b"not a record\n")
    (base / "cut.npz").write_bytes((base / "run" / "record.npz").read_bytes()[:200])
    return base


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _toml(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


# (command template, what the one line must name); {run} / {sweep}: copies of the good folders,
# {tmp}: the test's folder, {good}: the fixture's folder (records)
BAD_INPUTS = [
    ("ellipse --out {run} --set payload.mas=2", "payload.mas"),
    ("ellipse --out {run} --set payload.mass=abc", "payload.mass"),
    ("ellipse --out {run} --Ts 0.0123", "whole multiple"),
    ("ellipse --out {run} --Ts 0.01 --duration 0.5", f"tuned at Ts = {TS:g}"),
    ("ellipse --out {run} --controller nonsense", "valid controllers"),
    ("compare --out {sweep} --set friction.coulomb=-1 --duration 0.5", "friction.coulomb"),
    ("compare --out {sweep} --duration 0.5 --controller pid", "holds a sweep's results"),
    ("compare --out {run} --duration 0.5 --controller pid", "holds a run's folder"),
    ("ellipse --out {sweep} --duration 0.5 --controller pid", "holds a results store"),
    ("sweep --out {run} --payload 0 --duration 0.5 --controller pid", "holds a run's folder"),
    ("sweep --out {sweep} --grid payload.mass=0 --grid payload.mass=1", "given twice"),
    ("sweep --out {sweep} --payload 1 --grid payload.mass=2", "not both"),
    ("sweep --out {sweep} --grid Ts=0.01,0.02 --duration 0.5", "tune coupled --Ts 0.01"),
    ("sweep --out {sweep} --file {mc_ten}", "mc.n"),
    ("sweep --out {sweep} --file {ctrl_number}", "controllers"),
    ("sweep --out {sweep} --grid payload.mass=0,2 --duration 0.5 --controller pid", "--new"),
    ("sweep --out {sweep} --mc 2 --draw payload.mass=uniform:1,0", "high > low"),
    ("render {good}/junk.npz --out {sweep}/v.mp4", "not an NPZ"),
    ("render {good}/cut.npz --out {sweep}/v.mp4", "not a readable run record"),
    ("render {good}/nan.npz --out {sweep}/v.mp4", "'q' is not finite"),
    ("render {run} --width 5", "width"),
    ("render {run} --out {run}/v.avi", "'.avi'"),
    ("render {run} --fps 0", "fps"),
    ("render {run} --start 99 --out {run}/v.gif", "start/end"),
    ("view {good}/junk.npz --duration 0", "not an NPZ"),
    ("view {good}/nan.npz --duration 0", "'q' is not finite"),
    ("tune validate --Ts 0 --out {run}", "--Ts"),
    ("tune validate --Ts 0.01 --out {run}", f"tuned at Ts = {TS:g}"),
]


@pytest.mark.parametrize(("template", "match"), BAD_INPUTS, ids=[b[0][:60] for b in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2_and_out_stays_byte_identical(
    tmp_path, capsys, good, template, match
):
    run = _copy(good / "run", tmp_path / "run")
    sweep = _copy(good / "sweep", tmp_path / "sweep")
    files = {
        "mc_ten": _toml(tmp_path / "mc.toml", '[grid]\n"payload.mass" = [0]\n[mc]\nn = "ten"\n'),
        "ctrl_number": _toml(tmp_path / "c.toml", "controllers = 3\n"),
    }
    argv = template.format(run=run, sweep=sweep, tmp=tmp_path, good=good, **files).split()
    before = {"run": _snapshot(run), "sweep": _snapshot(sweep)}
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rehabtwin {argv[0]}: error: ") and match in lines[0], err
    assert {"run": _snapshot(run), "sweep": _snapshot(sweep)} == before


def test_a_results_row_without_status_is_one_line(tmp_path, capsys, good):
    sweep = _copy(good / "sweep", tmp_path / "sweep")
    rows = (sweep / "results.jsonl").read_text().splitlines()
    row = json.loads(rows[0])
    del row["status"]
    (sweep / "results.jsonl").write_text("\n".join([json.dumps(row), *rows[1:]]) + "\n")
    before = _snapshot(sweep)
    argv = ["sweep", "--out", str(sweep), "--grid", "payload.mass=0,1", "--records", *QUICK]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "line 1" in err and "status" in err
    assert _snapshot(sweep) == before


# ------------------------------------------------------------------------------ foreign files
def _foreign(folder: Path) -> dict[str, bytes]:
    """Unrelated files a user keeps in a folder, some with names a run could also use."""
    files = {
        "README.png": b"\x89PNG the README's figure",
        "notes.txt": b"my notes\n",
        "data.json": b'{"mine": true}\n',
        "figures/keep.png": b"\x89PNG a figure of mine",
        "records/other.npz": b"PK\x03\x04 someone's archive",
        "sub/tracking.png": b"\x89PNG not the run's",
    }
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    return files


def test_runs_delete_nothing_foreign(tmp_path):
    out = tmp_path / "docs_img"
    out.mkdir()
    mine = _foreign(out)
    assert main(["ellipse", "--out", str(out), *QUICK]) == 0
    assert main(["ellipse", "--out", str(out), *QUICK, "--payload", "1"]) == 0  # a re-run
    assert (out / "tracking.png").is_file()
    for name, data in mine.items():
        assert (out / name).read_bytes() == data, name
    out = tmp_path / "sweep_here"
    out.mkdir()
    mine = _foreign(out)
    assert main(["sweep", "--out", str(out), "--payload", "0", "1", *QUICK, "--no-progress",
                 "--records"]) == 0  # fmt: skip
    assert main(["sweep", "--out", str(out), "--payload", "0", "2", *QUICK, "--no-progress",
                 "--records", "--new"]) == 0  # fmt: skip
    out2 = tmp_path / "cmp"
    out2.mkdir()
    mine2 = _foreign(out2)
    assert main(["compare", "--out", str(out2), *QUICK]) == 0
    assert main(["compare", "--out", str(out2), *QUICK]) == 0  # a re-run
    for name, data in mine2.items():
        assert (out2 / name).read_bytes() == data, name
    for name, data in mine.items():
        assert (out / name).read_bytes() == data, name


def test_a_foreign_file_where_a_run_writes_is_refused_before_anything_changes(tmp_path, capsys):
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "config.json").write_text('{"theirs": 1}\n')
    (out / "summary.md").write_text("their summary\n")
    before = _snapshot(out)
    for argv in (
        ["ellipse", "--out", str(out), *QUICK],
        ["sweep", "--out", str(out), "--payload", "0", *QUICK, "--no-progress"],
        ["compare", "--out", str(out), *QUICK],
    ):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "was not written by rehabtwin" in err and len(err.splitlines()) == 1
        assert _snapshot(out) == before


def test_a_file_changed_after_the_run_is_not_removed_by_a_rerun(tmp_path):
    out = tmp_path / "run"
    assert main(["ellipse", "--out", str(out), *QUICK]) == 0
    (out / "metrics.json").write_bytes(b"edited by hand")
    first = (out / "record.npz").read_bytes()
    assert main(["ellipse", "--out", str(out), "--duration", "0.3", "--controller", "pid"]) == 2
    # a run folder whose file was changed by hand refuses to overwrite it; the rest stays
    assert (out / "metrics.json").read_bytes() == b"edited by hand"
    assert (out / "record.npz").read_bytes() == first


# ------------------------------------------------------------------------------ definitions
def test_a_sweep_folder_belongs_to_one_definition(tmp_path, capsys):
    from twin.visual.results import open_results

    out = tmp_path / "s"
    base = ["sweep", "--out", str(out), *QUICK, "--no-progress"]
    assert main([*base, "--payload", "0", "1"]) == 0
    rows1 = {json.loads(x)["hash"] for x in (out / "results.jsonl").read_text().splitlines()}
    capsys.readouterr()
    assert main([*base, "--payload", "1", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "another sweep definition" in err and "grid" in err and len(err.splitlines()) == 1
    assert main([*base, "--payload", "1", "2", "--new"]) == 0
    assert "(1 computed, 1 from the store)" in capsys.readouterr().out  # the shared case kept
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert sorted(r["case"]["payload.mass"] for r in rows) == [1.0, 2.0]
    assert len(rows1 & {r["hash"] for r in rows}) == 1
    # an orphan row (an earlier definition's, e.g. from before sweep.json listed its cases)
    # shows neither in the summary nor in the viewer
    orphan = dict(rows[0], hash="0" * 16, case=dict(rows[0]["case"], **{"payload.mass": 9.0}))
    with open(out / "results.jsonl", "a") as fh:
        fh.write(json.dumps(orphan) + "\n")
    assert main([*base, "--payload", "1", "2"]) == 0
    assert "| 9 " not in (out / "summary.md").read_text()
    shown = open_results(out).cases
    assert sorted(c.params["payload.mass"] for c in shown) == [1.0, 2.0]


def test_sweep_file_takes_one_controller_name_as_one_name(tmp_path):
    from experiments.sweep_def import load_sweep_file

    f = tmp_path / "s.toml"
    f.write_text('controllers = "pdc-article"\nplants = "coupled"\n')
    data = load_sweep_file(f)
    assert data["controllers"] == ["pdc-article"] and data["plants"] == ["coupled"]


# ------------------------------------------------------------------------------ writers
def test_a_second_writer_fails_at_once_naming_the_holder(tmp_path, capsys):
    from experiments.store import FolderLock

    out = tmp_path / "busy"
    with FolderLock(out, command="sweep"):
        before = _snapshot(out)
        for argv in (
            ["sweep", "--out", str(out), "--payload", "0", *QUICK, "--no-progress"],
            ["ellipse", "--out", str(out), *QUICK],
        ):
            t0 = time.perf_counter()
            assert main(argv) == 2
            assert time.perf_counter() - t0 < 30
            err = capsys.readouterr().err.strip()
            assert f"pid {os.getpid()}" in err and "another process" in err
            assert len(err.splitlines()) == 1
        assert _snapshot(out) == before
    assert main(["ellipse", "--out", str(out), *QUICK]) == 0  # released


def test_a_killed_writers_running_status_reads_as_interrupted(tmp_path):
    from experiments.store import ResultStore, read_status

    store = ResultStore(tmp_path)
    store.write_status("running", total=3, done=1)
    assert read_status(tmp_path)["status"] == "running"  # this process: alive
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    status = json.loads((tmp_path / "status.json").read_text())
    (tmp_path / "status.json").write_text(json.dumps(status | {"pid": dead.pid}))
    got = read_status(tmp_path)
    assert got["status"] == "interrupted" and str(dead.pid) in got["reason"]
    # a live process that took over the pid (another start time) is not the writer
    (tmp_path / "status.json").write_text(json.dumps(status | {"pid_start": "1"}))
    assert read_status(tmp_path)["status"] == "interrupted"


@pytest.mark.slow
def test_sigkill_mid_sweep_leaves_a_status_that_reads_interrupted(tmp_path):
    import signal

    from experiments.store import read_status

    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "experiments", "sweep", "--out", str(out), "--backend",
            "inline", "--grid", "payload.mass=0,0.5,1,1.5,2,2.5", "--duration", "3",
            "--controller", "pid", "--no-progress"]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "results.jsonl").exists():
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert json.loads((out / "status.json").read_text())["status"] == "running"  # as left
    assert read_status(out)["status"] == "interrupted"
    # the lock died with its process: the same command resumes at once
    again = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "from the store" in again.stdout and read_status(out)["status"] == "ok"


def test_a_dask_sweep_without_workers_fails_after_its_timeout(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    from experiments import cmd_sweep, execute

    assert cmd_sweep.DEFAULT_WORKER_TIMEOUT_S == execute.DASK_WORKER_TIMEOUT_S
    # in-process (inproc:// address, no port opened), and no worker at all
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        out = tmp_path / "d"
        argv = ["sweep", "--out", str(out), "--payload", "0", *QUICK, "--no-progress",
                "--scheduler", cluster.scheduler_address, "--worker-timeout", "1"]  # fmt: skip
        t0 = time.perf_counter()
        assert main(argv) == 2
        wall = time.perf_counter() - t0
        err = capsys.readouterr().err.strip()
    assert "no Dask worker" in err and "1 s" in err and len(err.splitlines()) == 1
    assert wall < 20
    assert json.loads((out / "status.json").read_text())["status"] == "failed"


# ------------------------------------------------------------------------------ help text
def test_sweep_help_reads_right(capsys):
    from twin import constants as C

    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--no-progress no progress bar" in text and "(default: True)" not in text
    # the draw example sits at the parameter's own default (5 % standard deviation)
    assert f"motor.motor_constant=normal:{C.K_MOTOR:.4f},{0.05 * C.K_MOTOR:.4f}" in text
    assert "normal:0.0267" not in text


def test_the_viewer_counts_its_table_rows():
    from experiments.cmd_view import case_count

    assert case_count(3, 3) == "3 case(s)"
    assert case_count(62, 0).startswith("62 case(s) in the table, 0 replayable")
    assert "--records" in case_count(62, 0)


def test_the_viewer_reads_a_killed_runs_status_as_interrupted(tmp_path, good):
    from twin.visual.results import open_results

    run = _copy(good / "run", tmp_path / "run")
    status = json.loads((run / "status.json").read_text())
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (run / "status.json").write_text(json.dumps(status | {"status": "running", "pid": dead.pid}))
    (case,) = open_results(run).cases
    assert case.status == "interrupted" and str(dead.pid) in (case.error or "")


def test_a_dask_sweep_whose_last_worker_left_fails_after_its_timeout():
    distributed = pytest.importorskip("distributed")
    from experiments.execute import DaskWorkerError, execute
    from experiments.spec import RunSpec

    # far more work than the worker's retirement takes, so cases are still queued when it goes
    specs = [RunSpec(controller="pid", duration=1.0 + 0.01 * k) for k in range(40)]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:  # fmt: skip
        results = execute(specs, backend="dask", scheduler=cluster.scheduler_address,
                          worker_timeout=1.0)  # fmt: skip
        first = next(results)
        assert first.status == "ok"
        cluster.scale(0)  # the last worker leaves mid-sweep
        t0 = time.perf_counter()
        with pytest.raises(DaskWorkerError, match="no Dask worker"):
            for _ in results:
                pass
        assert time.perf_counter() - t0 < 30


def test_a_users_file_at_a_cases_record_name_survives(tmp_path, capsys, good):
    """``sweep --records`` writes ``records/<hash>.npz``: a user's file of that name (not the
    record rehabtwin writes for that case) is refused before work, in one line, and survives a
    ``--fresh`` (which removes the records its rows name) and a resume; moved away, the sweep
    writes its own record there, and replaces that one on the next ``--fresh``."""
    from experiments.store import record_is_own

    sweep = _copy(good / "sweep", tmp_path / "sweep")
    h = json.loads((sweep / "results.jsonl").read_text().splitlines()[0])["hash"]
    rec = sweep / "records" / f"{h}.npz"
    assert record_is_own(rec, h)
    rec.write_bytes(b"PK\x03\x04 the user's archive")
    before = _snapshot(sweep)
    argv = ["sweep", "--out", str(sweep), "--grid", "payload.mass=0,1", "--records", *QUICK,
            "--no-progress"]  # fmt: skip
    for extra in (["--fresh"], []):
        capsys.readouterr()
        assert main([*argv, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"records/{h}.npz" in err, err
        assert _snapshot(sweep) == before
    rec.unlink()
    assert main([*argv, "--fresh"]) == 0 and record_is_own(rec, h)
    assert main([*argv, "--fresh"]) == 0 and record_is_own(rec, h)  # its own: replaced
