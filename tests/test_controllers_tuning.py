"""Tuning campaigns on tiny packs and short horizons (the full campaigns are not tests)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from controllers.ackermann import rule_gains
from controllers.pdc import ts_arrays
from experiments.cli import build_parser
from experiments.tuning import (
    ARTICLE_TABLE5,
    TuningProtocol,
    e1_cost,
    e2_cost,
    run_article_poles,
    run_campaign,
    run_table5,
    run_table7,
    simulate_on_twin,
)
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S as TS

TINY = TuningProtocol(e1_duration=60 * TS, e2_duration=40 * TS, settings=((2, 4), (3, 5)))


def test_protocol_defaults_state_the_article_protocol() -> None:
    p = TuningProtocol()
    assert p.Ts == TS and p.n_e1 * p.Ts == pytest.approx(200.0)  # one 0.005 Hz period
    assert p.n_e2 == round(4 * np.pi / p.Ts)  # two laps of the ellipse


@pytest.mark.parametrize("Ts", [0.02, 0.05, 0.1])
def test_horizons_are_seconds_at_any_Ts(Ts: float) -> None:
    """Another Ts keeps the experiment: one sine period (200 s) and two laps (4 pi s)."""
    p = TuningProtocol(Ts=Ts)
    assert p.n_e1 * Ts == pytest.approx(200.0, abs=Ts / 2)
    assert p.n_e2 * Ts == pytest.approx(4 * np.pi, abs=Ts / 2)
    assert p.settings == ((5, 10), (15, 15), (30, 15), (50, 50), (100, 100))
    assert p.bounds == (0.04, 0.98)


@pytest.mark.parametrize(
    "kw", [dict(Ts=0.0), dict(e1_duration=1 * TS), dict(bounds=(0.5, 0.2)), dict(bounds=(0.1, 1.0))]
)
def test_bad_protocol_refused(kw: dict) -> None:
    with pytest.raises(ValueError):
        TuningProtocol(**kw)


def test_e1_cost_equals_ts_plant_run() -> None:
    model = TSModel.article()
    ts = ts_arrays(model)
    x = np.random.default_rng(0).uniform(0.04, 0.98, 16)
    f = e1_cost(model, TINY)(x[None])[0]
    sim = simulate_on_twin("ts", rule_gains(ts.A, ts.B, x), TINY, model)
    assert f == pytest.approx(sim["rmse_deg"]["q1"], rel=1e-9)


def test_e2_cost_is_sum_of_joint_costs() -> None:
    model = TSModel.article()
    X = np.random.default_rng(1).uniform(0.04, 0.98, (3, 32))
    both = e2_cost(model, TINY, per_joint=True)(X)
    np.testing.assert_allclose(e2_cost(model, TINY)(X), both.sum(axis=1))


def test_table5_tiny_writes_tables(tmp_path: Path) -> None:
    data = run_table5(tmp_path, TINY, workers=1)
    assert len(data["rows"]) == 2
    for row in data["rows"]:
        assert np.isfinite(row["rms_gwo"]) and row["history"][-1] == row["rms_gwo"]
        assert np.all(np.asarray(row["poles"]) >= 0.04) and np.all(np.asarray(row["poles"]) <= 0.98)
    with open(tmp_path / "table5.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:6] == ["Test", "Iterations", "Agents", "Bounds", "RMS1_GWO", "RMS1_SIMU"]
    assert rows[1][6] == f"{ARTICLE_TABLE5[0][0]:.4f}"  # article value beside ours
    assert "RMS1_SIMU" in (tmp_path / "table5.md").read_text()
    assert (tmp_path / "table5_convergence.png").stat().st_size > 1000
    saved = json.loads((tmp_path / "table5.json").read_text())
    assert saved["protocol"]["e1_duration"] == pytest.approx(60 * TS)
    # same seed -> same result
    again = run_table5(None, TINY, workers=1)
    assert [r["rms_gwo"] for r in again["rows"]] == [r["rms_gwo"] for r in data["rows"]]


def test_table7_tiny_runs_coupled_twin(tmp_path: Path) -> None:
    data = run_table7(
        tmp_path,
        TuningProtocol(e1_duration=60 * TS, e2_duration=20 * TS, settings=((1, 3),)),
        workers=1,
    )
    row = data["rows"][0]
    assert np.isfinite(row["rms1_gwo"]) and np.isfinite(row["rms2_gwo"])
    assert np.asarray(row["gains"]).shape == (2, 8, 2)
    assert (tmp_path / "table7.csv").is_file()


def test_article_poles_reproduce_printed_blocks() -> None:
    data = run_article_poles(
        None, TuningProtocol(e1_duration=20 * TS, e2_duration=20 * TS), workers=1
    )
    g = data["gains"]
    assert g["table6"]["best_block"] == "sec42_first"
    assert g["table6"]["block_max_abs_diff"]["sec42_first"] < 0.01
    assert g["table8_q2"]["best_block"] == "sec42_second"
    assert g["table8_q2"]["block_max_abs_diff"]["sec42_second"] < 0.01
    for k in ("table6", "table8_q1", "table8_q2"):
        assert not g[k]["lyapunov"]["proven"]  # opposite-sign b across rules: no common P


def test_cli_has_tune_commands() -> None:
    parser = build_parser()
    for what in ("table5", "table7", "campaign", "article-poles", "baselines", "coupled"):
        args = parser.parse_args(["tune", what, "--out", "x"])
        assert callable(args.func)
    args = parser.parse_args(
        ["tune", "table5", "--out", "x", "--settings", "2x5,3x4", "--Ts", "0.02"]
    )
    from experiments.cmd_tune import _protocol

    p = _protocol(args)
    assert p.settings == ((2, 5), (3, 4)) and p.Ts == 0.02 and p.n_e1 == 10000
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match="ITERATIONSxAGENTS"):  # one line, exit 2 in the CLI
        _protocol(parser.parse_args(["tune", "table5", "--out", "x", "--settings", "five"]))
    with pytest.raises(SystemExit):
        parser.parse_args(["tune", "table5", "--out", "x", "--law", "magic"])


def test_campaign_equals_separate_tables_with_a_pool(tmp_path: Path) -> None:
    proto = TuningProtocol(e1_duration=40 * TS, e2_duration=20 * TS, settings=((2, 3),))
    both = run_campaign(tmp_path, proto, workers=2)
    alone = run_table5(None, proto, workers=1)
    assert both["table5"]["rows"][0]["rms_gwo"] == alone["rows"][0]["rms_gwo"]
    assert both["table5"]["rows"][0]["rms_simu"] == pytest.approx(alone["rows"][0]["rms_simu"])
    assert (tmp_path / "table5.md").is_file() and (tmp_path / "table7.md").is_file()
