"""``rehabtwin deferred``: the coupled-vs-decoupled table from RunSpecs on the batch backend."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from experiments.deferred import CONTROLLERS, LEVELS, conditions, run_deferred
from experiments.running import run_spec


def test_one_factor_at_a_time_and_factorial() -> None:
    c = conditions()
    assert c[0] == {"payload": 1.5, "speed": 1.0, "counterweight": False}
    assert len(c) == 6 and len(conditions(full=True)) == 18


def test_short_run_writes_the_table_and_equals_inline_runs(tmp_path: Path) -> None:
    from experiments.deferred import _twin
    from experiments.spec import RunSpec

    cond = {"payload": 3.0, "speed": 2.0, "counterweight": True}
    # two conditions that differ in payload only share the batches (a group of one runs inline)
    other = cond | {"payload": 0.0}
    res = run_deferred(tmp_path, only=[cond, other], laps=0.15, figures=False, log=lambda _s: None)
    rows = res["rows"]
    assert {(r["controller"], r["level"]) for r in rows} == {
        (c, lv) for c in CONTROLLERS for lv in LEVELS
    }
    for name in ("deferred.md", "deferred.csv", "deferred.json"):
        assert (tmp_path / name).stat().st_size > 0
    md = (tmp_path / "deferred.md").read_text()
    assert "3 kg, ×2, cw on" in md
    # a batch row equals the same spec run alone (inline), independently built here; on the
    # article-matched twin (no dead zone, no Coulomb friction) the tuned controllers scale their
    # compensations by the twin, which the batch must tell them too
    dur = 0.15 * 2 * math.pi / 2.0
    ref = {"kind": "ellipse", "omega": 2.0}
    for ctrl, preset, level in (
        ("pid", "nominal", "coupled"),
        ("pdc", "article", "coupled-article"),
    ):
        spec = RunSpec(
            plant="coupled", twin=_twin(preset, cond), reference=ref, controller=ctrl, duration=dur
        )
        alone = run_spec(spec).metrics
        row = next(
            r
            for r in rows
            if r["controller"] == ctrl and r["level"] == level and r["payload"] == 3.0
        )
        assert row["q1_deg"] == pytest.approx(alone["joint_rmse_deg"]["q1"], rel=1e-9)
        assert row["q12_deg"] == pytest.approx(alone["joint_rmse_deg"]["q12"], rel=1e-9)
        assert row["handle_mm"] == pytest.approx(alone["handle_error_mm"]["rms_mm"], rel=1e-9)
        assert row["tau_c_q1"] is not None and row["tau_c_q1"] > 0
    bench = next(r for r in rows if r["controller"] == "pid" and r["level"] == "bench")
    assert bench["tau_c_q1"] is None and bench["handle_mm"] is None
