"""Named twin presets: loading, errors, and the article preset's fit to the article's TS model."""

from __future__ import annotations

import numpy as np
import pytest

from identification.arx import fit_percent
from identification.calibration import k_step_fit, simulate_bench
from identification.data_io import IOData
from identification.excitation import staircase
from identification.ts_model import TSModel
from twin import presets
from twin.config import ConfigError, TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S


def test_names_and_unknown_preset_lists_the_valid_ones():
    assert {"article", "nominal"} <= set(presets.names())
    assert presets.DEFAULT in presets.names()
    with pytest.raises(ConfigError, match=r"valid presets: .*article"):
        presets.load("articel")


def test_nominal_is_the_default_config_and_article_differs_in_the_fitted_keys():
    assert presets.load("nominal") == TwinConfig()
    art = presets.load("article")
    d = presets.describe("article")
    assert d["fit"]["Ts"] == pytest.approx(ARTICLE_TS_ASSUMED_S)
    assert "--preset-out" in d["command"]
    assert art.motor.motor_constant == pytest.approx(
        d["fit"]["values"]["motor.motor_constant"], rel=1e-5
    )
    assert art.motor.resistance == TwinConfig().motor.resistance  # not fitted
    assert art != TwinConfig()


def _article_record(n: int, seed: int) -> IOData:
    Ts = ARTICLE_TS_ASSUMED_S
    u = staircase(n, Ts, seed=seed)
    theta = TSModel.article().simulate(u, 0.0)[:-1]  # theta(k) before u(k)
    return IOData.from_article_units(np.arange(n) * Ts, u, theta, "article")


def test_article_preset_predicts_the_ts_model_20_steps_ahead_better_than_nominal():
    """On the CHECKING staircase (seed 1; the preset was fitted on seed 0)."""
    data = _article_record(1275, seed=1)
    fit_art, rmse_art = k_step_fit(data, ARTICLE_TS_ASSUMED_S, k=20, config=presets.load("article"))
    fit_nom, _ = k_step_fit(data, ARTICLE_TS_ASSUMED_S, k=20, config=TwinConfig())
    assert fit_art > 90.0 and fit_art > fit_nom + 2.0
    assert rmse_art < 6.0  # deg (nominal: 7.6)


def test_k_step_fit_of_the_twin_on_its_own_record_is_perfect():
    Ts = ARTICLE_TS_ASSUMED_S
    cfg = TwinConfig()
    cfg.encoder.counts_per_rev = 0
    own = simulate_bench(staircase(120, Ts, seed=2), Ts, config=cfg)
    fit, err = k_step_fit(own, Ts, k=120, config=cfg)  # one window from rest = the free run
    assert fit == pytest.approx(100.0, abs=1e-6) and err < 1e-6
    assert fit_percent(own.y_deg, own.y_deg) == 100.0
