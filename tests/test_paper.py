"""``rehabtwin paper``: every section present with the article's value and ours; failures reported.

The article's values checked here are transcribed independently from the article's text
(/work/shared/paper/actuators-2025-14-495.txt), not read from the project's tables.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from experiments import paper
from experiments.cli import build_parser, main
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import RehabTwinError

#: The smallest budget: every section runs, in seconds.
TINY = ["--epochs", "2", "--settings", "1x3", "--sine-duration", "2", "--ellipse-duration", "1"]

#: Transcribed from the article's text.
TABLE3_333 = "0.26446"  # Table 3: θ(k), θ(k−1), u(k), Gaussian 3, 3, 3
TABLE5_TEST1 = ("0.8117", "0.8302")  # Table 5, test 1: RMS1_GWO, RMS1_SIMU
TABLE7_TEST1_RMS2_SIMU = "5.2355"  # Table 7, test 1
SINE_RMSE = "0.7578"  # §4.3
ELLIPSE_RMSE = ("2.7817", "5.1978")  # §4.5, q1 and q12
GAIN_Q1_RULE1 = ("4.319", "1.528")  # "Gains for joint q1", first pair (magnitudes)


def _row(report: str, *must: str) -> str:
    """The one table line of ``report`` containing every string of ``must``."""
    lines = [ln for ln in report.splitlines() if ln.startswith("|") and all(m in ln for m in must)]
    assert len(lines) >= 1, f"no table row with {must}"
    return lines[0]


def _number_cells(line: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+\.\d+", line)]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("paper")
    rc = main(["paper", "--out", str(out), *TINY, "--no-progress"])
    return out, rc


def test_every_section_is_written_beside_the_article(tiny_report: tuple[Path, int]) -> None:
    out, rc = tiny_report
    assert rc == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    for name, (title, _) in paper.SECTIONS.items():
        assert f"## {title}" in report
        data = json.loads((out / "sections" / f"{name}.json").read_text(encoding="utf-8"))
        assert data["status"] == "ok", data.get("error")
    assert "FAILED" not in report
    assert "REDUCED" in report  # the tiny budget is flagged
    assert f"Ts = {ARTICLE_TS_ASSUMED_S:g} s" in report and "docs/sampling_period.md" in report
    # figures referenced in the report exist
    for target in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):
        assert (out / target).is_file(), target


def test_article_values_are_the_printed_ones(tiny_report: tuple[Path, int]) -> None:
    out, _ = tiny_report
    report = (out / "report.md").read_text(encoding="utf-8")
    # Table 3 row 3,3,3: the article's value and ours (a finite RMSE) side by side
    line = _row(report, "| 3, 3, 3 |", TABLE3_333)
    assert len(_number_cells(line)) >= 3
    # Table 5 and Table 7, test 1
    line = _row(report, "| 1 | 1 | 3 |", *TABLE5_TEST1)
    assert len(_number_cells(line)) >= 4
    assert TABLE7_TEST1_RMS2_SIMU in _row(report, "| 1 | 1 | 3 |", "2.9006")
    # §4.3 and §4.5 in the summary, ours beside (a number, not a dash)
    sine = _cells(_row(report, "§4.3 sinusoid, TS model"))
    assert sine[2] == SINE_RMSE
    for level in ("TS model", "bench twin"):
        cells = _cells(_row(report, f"§4.5 ellipse, {level}"))
        assert cells[2] == " / ".join(ELLIPSE_RMSE)
    # our values: test_our_values_are_the_article_definition_recomputed
    # Table 6 poles -> the printed q1 block, rule 1 (ours has the sign the text lost)
    line = _row(report, "| 1 | 4.3", GAIN_Q1_RULE1[0], GAIN_Q1_RULE1[1])
    ours = _number_cells(line)
    assert abs(abs(ours[0]) - float(GAIN_Q1_RULE1[0])) < 0.01
    assert abs(abs(ours[2]) - float(GAIN_Q1_RULE1[1])) < 0.01
    # every registered controller appears on the coupled twin
    from experiments.registry import CONTROLLERS

    for name in CONTROLLERS:
        assert f"coupled twin, ellipse, `{name}`" in report


#: The article's references, in closed form: §4.3 θ_r = 45° sin(2π 0.005 Hz t); Eq. 40
#: x = 0.1 + 0.058 cos(t), y = 0.32 + 0.11 sin(t) (m, from the motor axes).
SINE_DEG, SINE_HZ = 45.0, 0.005
ELLIPSE = {"xc": 0.1, "yc": 0.32, "a": 0.058, "b": 0.11, "omega": 1.0}
#: Links (m), §3.1: crank l1 = 0.2, coupler + extension l3 + l5 = 0.12 + 0.18.
L1, REACH = 0.2, 0.30
#: The report prints four decimals: our cell equals the recomputed RMSE to half a unit of the
#: last place (plus float noise).
PRINTED = 0.5e-4 + 1e-9


def _runs(out: Path) -> list[dict]:
    lines = (out / "runs" / "results.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(x) for x in lines if x.strip()]


def _article_run(rows: list[dict], plant: str, kind: str, joint: str) -> dict:
    found = [
        r
        for r in rows
        if r["spec"]["controller"] == "pdc-article"
        and r["spec"]["plant"] == plant
        and r["spec"]["reference"].get("kind") == kind
        and r["spec"]["joint"] == joint
    ]
    assert len(found) == 1, (plant, kind, joint)
    return found[0]


def _rmse_deg(rec) -> float:
    """Article Eq. 39 from the record alone: sqrt(mean((θ_r − θ_measured)²)) in degrees over the
    whole run (the report scores these runs from t = 0)."""
    err = np.degrees(np.asarray(rec["q_ref"], float) - np.asarray(rec["q_meas"], float))
    return float(np.sqrt(np.mean(err[:, 0] ** 2)))


def test_our_values_are_the_article_definition_recomputed(tiny_report: tuple[Path, int]) -> None:
    """Our §4.3 / §4.5 cells are Eq. 39 over the run's own record, and that record tracked the
    article's reference (closed forms above), not some other path: checked without the
    project's metrics, references or kinematics."""
    from twin.record import RunRecord

    out, _ = tiny_report
    report = (out / "report.md").read_text(encoding="utf-8")
    rows = _runs(out)
    # §4.3 on the TS model: the reference is the article's sine, the cell its RMSE
    row = _article_run(rows, "ts", "sine", "q1")
    rec = RunRecord.load(out / "runs" / row["record"])
    sine = SINE_DEG * np.sin(2 * np.pi * SINE_HZ * rec.t)
    np.testing.assert_allclose(np.degrees(rec["q_ref"][:, 0]), sine, atol=1e-9)
    ours = float(_cells(_row(report, "§4.3 sinusoid, TS model"))[3])
    assert abs(ours - _rmse_deg(rec)) <= PRINTED
    # §4.5, each joint alone on the TS model and on the bench twin: together the two joints'
    # references put the handle on Eq. 40's ellipse (forward kinematics written out here)
    for plant, level in (("ts", "TS model"), ("bench", "bench twin")):
        recs = [
            RunRecord.load(out / "runs" / _article_run(rows, plant, "ellipse", j)["record"])
            for j in ("q1", "q12")
        ]
        q1, q12 = recs[0]["q_ref"][:, 0], recs[1]["q_ref"][:, 0]
        t = recs[0].t
        x = REACH * np.cos(q12) - L1 * np.sin(q1)
        y = REACH * np.sin(q12) + L1 * np.cos(q1)
        e = ELLIPSE
        np.testing.assert_allclose(x, e["xc"] + e["a"] * np.cos(e["omega"] * t), atol=1e-9)
        np.testing.assert_allclose(y, e["yc"] + e["b"] * np.sin(e["omega"] * t), atol=1e-9)
        cells = _cells(_row(report, f"§4.5 ellipse, {level}"))[3].split(" / ")
        for cell, r in zip(cells, recs, strict=True):
            assert abs(float(cell) - _rmse_deg(r)) <= PRINTED, (plant, cell, _rmse_deg(r))


def test_a_failing_section_is_reported_and_the_others_kept(
    tiny_report: tuple[Path, int], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    out, _ = tiny_report
    before = (out / "sections" / "table3.json").stat().st_mtime_ns

    def boom(ctx: paper.PaperContext) -> dict:
        raise RehabTwinError("the sine section broke on purpose")

    monkeypatch.setitem(paper.SECTIONS, "sine", (paper.SECTIONS["sine"][0], boom))
    capsys.readouterr()
    rc = main(["paper", "--out", str(out), *TINY, "--no-progress", "--only", "sine", "--force"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert len(err) == 1 and "sine" in err[0] and "broke on purpose" in err[0]
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "**FAILED**: RehabTwinError: the sine section broke on purpose" in report
    # the other sections are still in the report (stored, not re-run)
    for name in ("table3", "tables5_7", "gains6_8", "ellipse", "coupled"):
        assert f"## {paper.SECTIONS[name][0]}" in report
    assert (out / "sections" / "table3.json").stat().st_mtime_ns == before
    assert "§4.3 sinusoid, TS model | RMSE (deg) | 0.7578 | — |" in report


def test_help_states_defaults_and_units() -> None:
    text = build_parser(only="paper")._subparsers._group_actions[0].choices["paper"].format_help()
    for s in ("--full", "--no-progress", "(default: 1)", "--sine-duration S", "s (quick 100",
              "ITxAG"):  # fmt: skip
        assert s in text


def test_bad_budget_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["paper", "--out", str(tmp_path), "--settings", "5x2", "--no-progress"])
    assert rc == 2
    assert "agents >= 3" in capsys.readouterr().err
    assert not (tmp_path / "report.md").exists()


def test_paper_help_is_fast_and_imports_nothing_heavy() -> None:
    import os
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[1]
    heavy = ("mujoco", "control", "scipy.signal", "matplotlib", "numba", "experiments.paper")
    code = (
        "import sys; from experiments.cli import main\n"
        "try:\n    main(['paper', '--help'])\nexcept SystemExit:\n    pass\n"
        f"print('HEAVY', [m for m in {heavy!r} if m in sys.modules])"
    )
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=root,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(root)),
    )
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stdout
    assert time.perf_counter() - t0 < 1.5
    assert "``" not in proc.stdout and ":class:" not in proc.stdout  # plain text


def test_the_help_lists_the_sections_the_report_has() -> None:
    from experiments.cmd_paper import SECTION_NAMES

    assert SECTION_NAMES == tuple(paper.SECTIONS)
