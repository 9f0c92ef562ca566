"""experiments.verdict_tail: the error's split by frequency and by time, the drivers' fit,
against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.verdict_tail import band_rms, drivers, main, near_reversals


def test_band_rms_splits_two_sines_by_parseval() -> None:
    # whole periods in 4 s at Ts = 0.025: 0.5 Hz (2 periods) below 1 Hz, 2.5 Hz (10) above
    Ts, t = 0.025, np.arange(160) * 0.025
    e = 0.05 * np.sin(2 * np.pi * 0.5 * t) + 0.08 * np.sin(2 * np.pi * 2.5 * t) + 0.01
    rms, lo, hi, peak = band_rms(e, Ts, 1.0)
    assert lo == pytest.approx(math.sqrt(0.05**2 / 2 + 0.01**2), rel=1e-12)  # the mean is below
    assert hi == pytest.approx(0.08 / math.sqrt(2), rel=1e-12)
    assert rms == pytest.approx(float(np.sqrt(np.mean(e**2))), rel=1e-12)
    assert peak == pytest.approx(2.5)
    # odd length and a Nyquist component: still rms^2 = lo^2 + hi^2 = mean(e^2)
    x = np.cos(np.pi * np.arange(161))
    rms, lo, hi, _ = band_rms(x, Ts, 1.0)
    assert rms**2 == pytest.approx(lo**2 + hi**2) and rms == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(ValueError, match="split_hz > 0"):
        band_rms(e, Ts, 0.0)


def test_near_reversals_counts_the_energy_around_each_turn() -> None:
    Ts = 0.01
    ref = np.abs(np.arange(201) - 100.0)  # one reversal, at sample 100
    e = np.zeros(201)
    e[100] = 3.0  # all the energy at the turn
    e[0] = 1.0  # a little far from it
    share, cover = near_reversals(e, ref, Ts, 0.05)
    assert share == pytest.approx(9.0 / 10.0)
    assert cover == pytest.approx(11 / 201)  # samples 95..105
    assert near_reversals(np.ones(201), np.arange(201.0), Ts, 0.05) == (0.0, 0.0)  # no turn
    with pytest.raises(ValueError, match="one shape"):
        near_reversals(e, ref[:-1], Ts, 0.05)


def test_drivers_recovers_per_sd_slopes() -> None:
    rng = np.random.default_rng(1)
    X = rng.uniform(0.0, 3.0, size=(400, 3))
    X[:, 2] = 7.0  # a constant column gets 0
    r = 0.1 + 0.02 * X[:, 0] - 0.5 * X[:, 1]
    coef, r2 = drivers(X, r)
    assert coef[0] == pytest.approx(0.02 * X[:, 0].std(), rel=1e-9)
    assert coef[1] == pytest.approx(-0.5 * X[:, 1].std(), rel=1e-9)
    assert coef[2] == 0.0 and r2 == pytest.approx(1.0)


def test_bad_input_exits_2(tmp_path, capsys) -> None:
    assert main(["--verdict", str(tmp_path), "--design", "pdc"]) == 2
    assert "no mc/ folder" in capsys.readouterr().err
    (tmp_path / "mc").mkdir()
    (tmp_path / "mc" / "pid_1_told.json").write_text("{}")
    assert main(["--verdict", str(tmp_path), "--design", "pdc"]) == 2
    assert "0 Monte-Carlo files of 'pdc' 'self-calibrated'" in capsys.readouterr().err
