"""Named twin presets: loading, errors, and the article preset's fit to the article's TS model."""

from __future__ import annotations

import numpy as np
import pytest

from identification.arx import fit_percent
from identification.calibration import k_step_fit, simulate_bench
from identification.data_io import IOData
from identification.excitation import staircase
from identification.sampling import bench_velocity_arx, rated_speed_evidence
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
    from identification.calibration import PHYSICAL_BOUNDS

    assert presets.load("nominal") == TwinConfig()
    art = presets.load("article")
    d = presets.describe("article")
    assert d["fit"]["Ts"] == pytest.approx(ARTICLE_TS_ASSUMED_S)
    assert "--preset-out" in d["command"]
    ident = d["fit"]["identifiability"]
    for name, st in ident.items():
        sec, fld = name.split(".")
        v = getattr(getattr(art, sec), fld)
        # identifiable: the fitted value; not: held (bound / nominal), never the fit quoted
        want = st["value"] if st["identifiable"] and "value" in st else st["held"]
        assert v == pytest.approx(want, rel=1e-9), name
    for name, (lo, hi) in PHYSICAL_BOUNDS.items():  # a physical 30:1 gearmotor
        sec, fld = name.split(".")
        assert lo <= getattr(getattr(art, sec), fld) <= hi, name
    assert art.motor.resistance == TwinConfig().motor.resistance  # not fitted
    assert art != TwinConfig()


def test_article_preset_reproduces_its_recorded_section_4_4_number():
    """§4.4 (the article's law, pdc-article's default, on the sine) re-run on the preset gives
    the number the calibration recorded, within 15 % of the hardware's 0.3979° (the default
    reading of the study at Ts = 0.025 s gives 0.455°, +14 %; the former default gave 0.359°:
    the TS term of the rule picks the same grid point for both, the lowest friction and dead
    zone)."""
    from experiments.article_twin import S44_DURATION_S, _s44

    d = presets.describe("article")
    got = _s44(presets.load("article").to_dict(), ARTICLE_TS_ASSUMED_S)
    assert got == pytest.approx(d["fit"]["s44_deg"], rel=1e-6)
    assert got == pytest.approx(0.3979, rel=0.15)
    assert S44_DURATION_S == 100.0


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
    assert fit_art > 92.5 and fit_art > fit_nom + 2.0  # 93.1 % against the nominal's 90.5 %
    assert rmse_art < 6.0  # deg (nominal: 7.6)


def test_article_preset_has_the_ts_models_steady_gain_at_the_settled_period():
    """The velocity fit v(k+1) = p v(k) + b u(k) + c of twin and TS model, at the assumed Ts."""
    ts = rated_speed_evidence(excitation_ts=(ARTICLE_TS_ASSUMED_S,), seeds=(0,))
    p, b, _ = bench_velocity_arx(ARTICLE_TS_ASSUMED_S, config=presets.load("article"), n=1275)
    # steady speed per count, what sets the feed-forward gain: 0.0570 against the model's 0.0561
    assert b / (1 - p) == pytest.approx(ts["b"] / (1 - ts["p"]), rel=0.05)
    # at 0.025 s the fitted motor constant (0.0795) gives the model's pole with the rotor
    # inertia held at its nominal: 0.605 against the model's 0.606 (the nominal twin: 0.719;
    # at 0.02 s the preset's pole was 0.746 against the model's 0.61)
    p_nom, _, _ = bench_velocity_arx(ARTICLE_TS_ASSUMED_S, config=TwinConfig(), n=1275)
    assert abs(p - ts["p"]) < 0.01 and p_nom - p > 0.1


def test_k_step_fit_of_the_twin_on_its_own_record_is_perfect():
    Ts = ARTICLE_TS_ASSUMED_S
    cfg = TwinConfig()
    cfg.encoder.counts_per_rev = 0
    own = simulate_bench(staircase(120, Ts, seed=2), Ts, config=cfg)
    fit, err = k_step_fit(own, Ts, k=120, config=cfg)  # one window from rest = the free run
    assert fit == pytest.approx(100.0, abs=1e-6) and err < 1e-6
    assert fit_percent(own.y_deg, own.y_deg) == 100.0
