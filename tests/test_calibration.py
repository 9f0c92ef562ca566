"""Calibration of the bench twin with mujoco.sysid recovers parameters of the twin's own data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from identification.calibration import (
    CalibrationError,
    calibrate,
    config_with,
    load_calibrated_config,
    simulate_bench,
)
from identification.data_io import IOData
from identification.excitation import staircase
from twin.config import TwinConfig

pytest.importorskip("mujoco.sysid")

TRUTH = {
    "motor.motor_constant": 0.070,  # nominal 0.0639
    "friction.coulomb": 0.9,  # nominal 0.6
    "friction.viscous": 0.08,  # nominal 0.05
    "driver.deadzone": 11.0,  # nominal 6
}


def test_staircase_shape_and_signs():
    u = staircase(1275, 0.05, seed=3)
    assert u.shape == (1275,)
    assert (u > 100).any() and (u < -100).any() and (np.abs(u) < 30).any() and (u == 0).any()
    assert np.abs(u).max() <= 255
    np.testing.assert_array_equal(u, staircase(1275, 0.05, seed=3))


def test_recovers_known_parameters_from_the_twins_own_data(tmp_path):
    truth = config_with(TwinConfig(), TRUTH)  # encoder quantisation stays on
    data = simulate_bench(staircase(300, 0.05, seed=1), 0.05, config=truth)
    res = calibrate(data, max_iters=40)
    for name, v in TRUTH.items():
        # the viscous term trades off against the motor constant in steady state: 3 %
        rel = 0.03 if name == "friction.viscous" else 0.01
        assert res.values[name] == pytest.approx(v, rel=rel), name
        # the truth lies within 3 of the reported 95 % half-widths
        assert abs(res.values[name] - v) <= 3 * res.ci95[name] + 1e-9, name
    assert res.fit_percent > 99.9 > res.fit_percent_nominal
    # written where the twin can load it
    cfg = load_calibrated_config(res.save_config(tmp_path / "calibrated_config.json"))
    assert cfg.driver.deadzone == pytest.approx(res.values["driver.deadzone"])
    assert cfg.friction.static / cfg.friction.coulomb == pytest.approx(0.8 / 0.6)
    json.dumps(res.to_dict())


def test_sampling_period_search_finds_ts():
    truth = config_with(TwinConfig(), {"driver.deadzone": 11.0})
    u = staircase(150, 0.04, levels=(40, 120, 255), seed=2)
    data = simulate_bench(u, 0.04, config=truth)
    unknown = IOData(np.arange(len(u)) * 1.0, data.u, data.y)  # time base lost
    res = calibrate(unknown, fit=("driver.deadzone",), ts_bounds=(0.03, 0.05), max_iters=15)
    assert res.Ts == pytest.approx(0.04, abs=1e-9)
    assert res.values["driver.deadzone"] == pytest.approx(11.0, rel=0.02)


def test_bad_requests():
    data = simulate_bench(staircase(40, 0.05, seed=0), 0.05)
    with pytest.raises(CalibrationError, match="fittable"):
        calibrate(data, fit=("motor.colour",))
    with pytest.raises(ValueError, match="at least 20"):
        calibrate(IOData(data.t[:10], data.u[:10], data.y[:10]))
    with pytest.raises(ValueError, match="constant"):
        calibrate(IOData(data.t, np.zeros(40), data.y))


def test_multiple_shooting_windows():
    from identification.calibration import tick_windows

    assert tick_windows(10, None) == [(0, 10)]
    assert tick_windows(10, 4) == [(0, 4), (4, 8), (6, 10)]  # equal lengths, the last overlaps
    assert tick_windows(8, 4) == [(0, 4), (4, 8)]
    with pytest.raises(CalibrationError, match=">= 3"):
        tick_windows(10, 2)
