"""Start-up self-calibration: the estimator recovers values set on a synthetic record (closed-form
driver law and electrical equation), the motion on a twin whose dead zone and Coulomb friction
are set recovers them, and a dead zone above the test's PWM is reported, not guessed."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.self_calibration import calibrate_twin
from experiments.spec import RunSpec, SpecError
from identification.startup_calibration import estimate_joint
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S


def test_estimator_recovers_a_synthetic_motor_exactly() -> None:
    # u = (R/s) i + (Ke/s) ω + d sign u with s = Vs / (255 − d), torque Ke i = τc sign ω + J α
    rng = np.random.default_rng(0)
    Ts, n = 0.02, 600
    t = np.arange(n) * Ts
    d, R, Kt, N, Vs, tc = 9.0, 2.1, 0.061, 30.0, 24.0, 0.55
    Ke = Kt * N
    w = 0.6 * np.sin(2 * np.pi * 0.5 * t) + 0.3 * np.sign(np.sin(2 * np.pi * 0.2 * t))
    th = np.concatenate([[0.5], 0.5 + np.cumsum(w[1:] * Ts)])
    wg = np.gradient(th, Ts)
    tau = tc * np.sign(wg) + 0.2 * np.gradient(np.convolve(wg, np.ones(5) / 5, "same"), Ts)
    i = tau / Ke + 0.001 * rng.standard_normal(n)
    s = Vs / (255.0 - d)
    V = R * i + Ke * wg
    u = V / s + d * np.sign(V)
    est = estimate_joint(t, u, th, i, supply_voltage=Vs, pwm_max=255.0, gear_ratio=N)
    assert est.value["deadzone"] == pytest.approx(d, abs=0.05)
    assert est.value["resistance"] == pytest.approx(R, rel=0.01)
    assert est.value["motor_constant"] == pytest.approx(Kt, rel=0.01)
    assert est.value["coulomb"] == pytest.approx(tc, rel=0.05)
    assert "viscous" in est.missing  # never guessed from this motion


def test_motion_recovers_a_set_dead_zone_and_coulomb_friction() -> None:
    d = TwinConfig().to_dict()
    d["driver"]["deadzone"], d["friction"]["coulomb"] = 10.0, 0.45
    out = calibrate_twin(TwinConfig.from_dict(d), Ts=ARTICLE_TS_ASSUMED_S, seed=3)
    assert out.estimate["deadzone"] == pytest.approx(10.0, abs=1.0)
    assert out.estimate["coulomb"] == pytest.approx(0.45, rel=0.3)
    assert out.estimate["resistance"] == pytest.approx(d["motor"]["resistance"], rel=0.05)
    assert out.belief.driver.deadzone == pytest.approx(out.estimate["deadzone"])
    assert out.belief.payload.mass == TwinConfig().payload.mass  # not measured: nominal
    assert set(out.fallback) == {"viscous"}
    assert out.duration_s < 10.0


def test_a_dead_zone_above_the_test_pwm_is_flagged_and_falls_back() -> None:
    d = TwinConfig().to_dict()
    d["driver"]["deadzone"] = 60.0
    out = calibrate_twin(TwinConfig.from_dict(d), Ts=ARTICLE_TS_ASSUMED_S, seed=1, pwm_cap=40.0)
    assert (
        "deadzone" in out.fallback
        and "dead zone exceeds the test's PWM" in out.fallback["deadzone"]
    )
    assert out.estimate["deadzone"] == TwinConfig().driver.deadzone  # the nominal value
    assert not out.metrics()["compensation_calibrated"]


def test_calibrate_needs_the_coupled_twin_and_no_told_twin() -> None:
    with pytest.raises(SpecError, match="calibrate"):
        RunSpec(
            plant="coupled",
            controller="pid",
            Ts=0.02,
            calibrate=True,
            controller_twin=TwinConfig().to_dict(),
        )
    spec = RunSpec(plant="coupled", controller="pid", Ts=0.02)
    assert "calibrate" not in spec.to_dict()  # an old spec's hash is unchanged
