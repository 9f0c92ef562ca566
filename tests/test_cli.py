"""The rehabtwin command line: run folders, precedence of inputs, the failure contract, start-up."""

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
from twin.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]


def _spec(out: Path) -> dict:
    return json.loads((out / "config.json").read_text())


def test_ellipse_job_writes_a_complete_run_folder(tmp_path):
    out = tmp_path / "rep"
    assert main(["ellipse", "--out", str(out), "--duration", "3"]) == 0
    written = ["config.json", "metrics.json", "record.npz", "status.json", "tracking.png"]
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == written
    manifest = json.loads((out / ".rehabtwin-files.json").read_text())["files"]
    assert sorted(manifest) == written  # what a re-run may remove: exactly what it wrote
    assert all(len(v) == 64 for v in manifest.values())  # SHA-256 of each, sealed
    spec = _spec(out)
    assert spec["controller"] == "pdc" and spec["plant"] == "coupled"  # the tuned tracking PDC
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["window_s"] == [1.5, 3.0]
    m = metrics["metrics"]
    assert set(m["joint_rmse_deg"]) == {"q1", "q12"}
    assert max(m["joint_rmse_deg"].values()) < 0.5 and m["handle_error_mm"]["rms_mm"] < 2
    assert metrics["safety"]["valid"] is True
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "ok" and status["spec_hash"] == metrics["spec_hash"]
    rec = RunRecord.load(out / "record.npz")
    assert rec.meta["spec_hash"] == status["spec_hash"]


def test_config_values_win_over_flag_defaults(tmp_path):
    cfg = tmp_path / "twin.json"
    cfg.write_text(json.dumps({"payload": {"mass": 2.0}, "friction": {"coulomb": 0.5}}))
    out = tmp_path / "a"
    args = ["ellipse", "--out", str(out), "--duration", "0.5", "--controller", "pid"]
    assert main([*args, "--config", str(cfg)]) == 0
    twin = _spec(out)["twin"]
    assert twin["payload"]["mass"] == 2.0 and twin["friction"]["coulomb"] == 0.5
    assert main([*args, "--config", str(cfg), "--payload", "1"]) == 0  # an explicit flag wins
    assert _spec(out)["twin"]["payload"]["mass"] == 1.0
    assert main([*args, "--config", str(cfg), "--set", "payload.mass=3"]) == 0
    assert _spec(out)["twin"]["payload"]["mass"] == 3.0
    assert main([*args, "--ellipse-a", "0.04", "--omega", "0.5"]) == 0
    ref = _spec(out)["reference"]
    assert ref["a"] == 0.04 and ref["omega"] == 0.5 and ref["b"] == 0.11


@pytest.mark.parametrize(
    ("config", "match"),
    [
        ({"friction": {"enabled": "no"}}, "friction.enabled"),
        ({"motor": {"resistance": "abc"}}, "motor.resistance"),
        ({"physics": {"timestep": 0.05}}, "physics.timestep"),
        ({"payload": {"mass": -1}}, "payload.mass"),
    ],
)
def test_bad_config_is_one_line_exit_2_and_the_earlier_run_stays(tmp_path, capsys, config, match):
    out = tmp_path / "run"
    assert main(["ellipse", "--out", str(out), "--duration", "0.5", "--controller", "pid"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps(config))
    capsys.readouterr()
    assert main(["ellipse", "--out", str(out), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rehabtwin ellipse: error:") and match in err
    assert len(err.splitlines()) == 1
    # refused before anything in OUT changed: the earlier good run is intact, byte for byte
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_bad_arguments_give_clear_errors(tmp_path, capsys):
    assert main(["ellipse", "--out", str(tmp_path / "x"), "--Ts", "0.0123"]) == 2
    assert "whole multiple" in capsys.readouterr().err
    assert main(["ellipse", "--out", str(tmp_path / "x"), "--controller", "nonsense"]) == 2
    valid = "valid controllers: ['pdc', 'pdc-article', 'pdc-lmi', 'pdc-rules', 'pid']"
    assert valid in capsys.readouterr().err
    assert main(["ellipse", "--out", str(tmp_path / "x"), "--config", "/nonexistent.json"]) == 2
    assert "nonexistent" in capsys.readouterr().err


def test_a_failing_run_leaves_its_partial_record_and_status(tmp_path, monkeypatch, capsys):
    from experiments import registry

    class Diverging:
        def __init__(self, **_):
            self.n = 0

        def reset(self):
            self.n = 0

        def compute(self, t, y, r):
            self.n += 1
            return np.full(np.shape(y), np.nan if self.n > 12 else 20.0)

    entry = registry.ControllerEntry(
        name="diverging",
        factory=Diverging,
        plants=frozenset({"coupled"}),
        batchable=False,
        rmse_bound_deg={"coupled": 0.0},
    )
    monkeypatch.setitem(registry.CONTROLLERS, "diverging", entry)
    out = tmp_path / "run"
    assert main(["ellipse", "--out", str(out), "--duration", "0.5", "--controller", "pid"]) == 0
    assert main(["ellipse", "--out", str(out), "--duration", "2", "--controller", "diverging"]) == 1
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "failed" and "non-finite" in status["reason"]
    assert len(RunRecord.load(out / "record.npz")) == 12  # the ticks before the failure
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["metrics"] is None
    assert _spec(out)["controller"] == "diverging"


def test_compare_runs_each_controller_on_three_plants(tmp_path):
    out = tmp_path / "cmp"
    cfg = tmp_path / "twin.json"
    cfg.write_text(json.dumps({"payload": {"mass": 1.0}}))
    assert (
        main(
            [
                "compare",
                "--out",
                str(out),
                "--controller",
                "pid",
                "--duration",
                "1.5",
                "--config",
                str(cfg),
            ]
        )
        == 0
    )
    table = (out / "compare.md").read_text()
    for plant in ("ts", "bench", "coupled"):
        assert f"| pid | {plant} |" in table
    assert "failed" not in table
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 5  # ts q1, ts q12, bench q1, bench q12, coupled
    for r in rows:  # each single-joint run tracks the column of ITS joint
        rec = RunRecord.load(out / r["record"])
        assert rec.joint_names == ((r["case"]["joint"],) if r["case"]["joint"] else ("q1", "q12"))
        from twin.references import EllipseReference

        q = EllipseReference().joint(rec.t)
        cols = [0, 1] if r["case"]["joint"] is None else [("q1", "q12").index(r["case"]["joint"])]
        np.testing.assert_allclose(rec["q_ref"], q[:, cols], atol=1e-12)
        mass = r["spec"]["twin"]["payload"]["mass"]
        # the bench carries the payload's inertia (coupled - bench = the cross-coupling alone)
        assert mass == (0.0 if r["case"]["plant"] == "ts" else 1.0)
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == ["coupled_vs_decoupled_pid.png", "tracking_pid_coupled.png"]
    # the command decomposition of the coupled run (experiments.command_parts)
    parts = json.loads((out / "decomposition.json").read_text())["rows"]
    assert [p["controller"] for p in parts] == ["pid"]
    assert sum(parts[0]["projection"][k]["q12"] for k in parts[0]["projection"]) == pytest.approx(1)


def test_compare_table_keeps_its_printed_text():
    from experiments import cmd_compare

    result = {
        "rows": [
            {
                "controller": "pid",
                "plant": "coupled",
                "failed": None,
                "rmse_deg": {"q1": 0.12345, "q12": 1.5},
                "handle_rms_mm": 3.214,
            },
            {"controller": "pdc", "plant": "bench", "failed": "aborted"},
        ]
    }
    assert cmd_compare.markdown(result) == (
        "| controller | plant | RMSE q1 (deg) | RMSE q12 (deg) | handle RMS (mm) |\n"
        "|---|---|---|---|---|\n"
        "| pid | coupled | 0.1235 | 1.5000 | 3.21 |\n"
        "| pdc | bench | failed | failed | — |\n"
    )


HEAVY = ("mujoco", "control", "scipy.signal", "matplotlib", "cvxpy", "numba")


@pytest.mark.parametrize(
    "argv", [["--help"], ["sweep", "--help"], ["ellipse", "--help"], ["compare", "--help"]]
)
def test_help_is_fast_and_imports_nothing_heavy(argv):
    code = (
        "import sys, time; t = time.perf_counter(); from experiments.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        f"print('HEAVY', [m for m in {HEAVY!r} if m in sys.modules])"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stdout
    assert wall < 1.5, f"rehabtwin {' '.join(argv)} took {wall:.2f} s"
    if argv != ["--help"]:
        assert "(default:" in proc.stdout  # defaults and units in the help
        assert ":class:" not in proc.stdout and "``" not in proc.stdout  # plain text


def test_every_command_is_listed_without_importing_it(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for name in ("ellipse", "compare", "sweep", "tune", "identify", "render", "view"):
        assert name in text
