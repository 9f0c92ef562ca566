"""Start-up self-calibration: the estimator recovers values set on a synthetic record (the motor,
its inertia and friction integrated on a fine grid, independently of the estimator's closed form),
the motion on a twin whose dead zone and Coulomb friction are set recovers them — without the
payload-driven bias of a static fit — and a dead zone above the test's PWM is reported, not
guessed."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.self_calibration import calibrate_twin
from experiments.spec import RunSpec, SpecError
from identification.startup_calibration import estimate_joint, predict_tick
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S

# the synthetic motor: dead zone (counts), R (Ω), Kt (N·m/A), gear, supply (V), J (kg·m²),
# Coulomb (N·m), viscous (N·m·s/rad), compute delay (s)
D, R, KT, N, VS, J, TC, B, DELAY = 9.0, 2.1, 0.061, 30.0, 24.0, 0.12, 0.55, 0.06, 0.001


def _synthetic_record(n: int = 400, Ts: float = 0.025, sub: int = 200, seed: int = 0):
    """Duty, encoder angle, current at the samples of a motor integrated with explicit Euler on
    ``sub`` substeps per tick: V = R i + Ke ω, J ω' = Ke i − τc sign ω − b ω."""
    rng = np.random.default_rng(seed)
    Ke = KT * N
    k = np.arange(n)
    cmd = np.rint(45 * np.sin(2 * np.pi * 0.4 * k * Ts) + 12 * rng.standard_normal(n))

    def volts(u: float) -> float:
        return VS * np.sign(u) * max(min(abs(u), 255.0) - D, 0.0) / (255.0 - D)

    dt = Ts / sub
    lat = round(DELAY / dt)
    w, th, u_eff = 0.0, 0.0, 0.0
    U, TH, I = np.zeros(n), np.zeros(n), np.zeros(n)
    for j in range(n):
        V = volts(u_eff)
        U[j], TH[j], I[j] = u_eff, th, (V - Ke * w) / R  # the sample, before the new duty
        for s in range(sub):
            if s == lat:
                u_eff = cmd[j]
                V = volts(u_eff)
            i = (V - Ke * w) / R
            w += dt * (Ke * i - TC * np.sign(w) - B * w) / J
            th += dt * w
    return k * Ts, U, TH, I


def test_predict_tick_matches_a_fine_integration() -> None:
    _, u, th, i = _synthetic_record(n=60)
    p = [D, R, KT * N, J, TC, B, 0.0]
    dth, i_next = predict_tick(
        p, u[:-1], u[1:], i[:-1], Ts=0.025, delay=DELAY, supply_voltage=VS, pwm_max=255.0
    )
    w = np.diff(th) / 0.025
    slide = (np.abs(w) > 0.3) & (np.sign(np.roll(w, 1)) == np.sign(w))
    assert slide.sum() > 20
    np.testing.assert_allclose(dth[slide], np.diff(th)[slide], rtol=2e-3, atol=2e-5)
    np.testing.assert_allclose(i_next[slide], i[1:][slide], atol=2e-3)


def test_estimator_recovers_a_synthetic_motor() -> None:
    t, u, th, i = _synthetic_record()
    rng = np.random.default_rng(1)
    res = 2 * np.pi / 60000  # the encoder's count (rad)
    th_meas = np.round(th / res) * res
    i_meas = i + 0.01 * rng.standard_normal(i.size)
    est = estimate_joint(
        t, u, th_meas, i_meas, supply_voltage=VS, pwm_max=255.0, gear_ratio=N, compute_delay=DELAY
    )
    assert est.value["deadzone"] == pytest.approx(D, abs=0.2)
    assert est.value["resistance"] == pytest.approx(R, rel=0.01)
    assert est.value["motor_constant"] == pytest.approx(KT, rel=0.005)
    assert est.value["coulomb"] == pytest.approx(TC, abs=0.03)
    assert est.value["viscous"] == pytest.approx(B, abs=0.02)
    assert est.nuisance["inertia"] == pytest.approx(J, rel=0.05)
    for p, true in (("coulomb", TC), ("motor_constant", KT)):
        assert abs(est.value[p] - true) <= 3 * est.se[p]  # the stated uncertainty covers it


def test_motion_recovers_friction_without_the_payload_bias() -> None:
    # a static fit (K_e i against sign ω and a filtered acceleration) put the 3 kg payload's
    # inertia into the Coulomb estimate: +0.36 / +0.58 N·m on this twin, and the motor constant
    # +3 / +1 %; the tick model recovers both
    d = TwinConfig().to_dict()
    d["payload"]["mass"] = 3.0
    truth = TwinConfig.from_dict(d)
    out = calibrate_twin(truth, Ts=ARTICLE_TS_ASSUMED_S, seed=3)
    for j, e in out.joints.items():
        assert e.value["coulomb"] == pytest.approx(truth.friction.coulomb, abs=0.08), j
        assert e.value["motor_constant"] == pytest.approx(truth.motor.motor_constant, rel=0.01)
    assert out.estimate["coulomb"] == pytest.approx(truth.friction.coulomb, abs=0.05)


def test_motion_recovers_a_set_dead_zone_and_coulomb_friction() -> None:
    d = TwinConfig().to_dict()
    d["driver"]["deadzone"], d["friction"]["coulomb"] = 10.0, 0.45
    out = calibrate_twin(TwinConfig.from_dict(d), Ts=ARTICLE_TS_ASSUMED_S, seed=3)
    assert out.estimate["deadzone"] == pytest.approx(10.0, abs=0.3)
    assert out.estimate["coulomb"] == pytest.approx(0.45, abs=0.05)
    assert out.estimate["resistance"] == pytest.approx(d["motor"]["resistance"], rel=0.02)
    assert out.belief.driver.deadzone == pytest.approx(out.estimate["deadzone"])
    assert out.belief.payload.mass == TwinConfig().payload.mass  # not measured: nominal
    assert not {"deadzone", "coulomb", "motor_constant"} & set(out.fallback)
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


def test_a_motion_too_slow_to_separate_the_friction_keeps_nothing() -> None:
    # 20 counts barely move the joint past the dead zone (one slow speed): Coulomb and viscous
    # are collinear and a fit there would put the friction into R, K_t and b (R −28 %, b 34×)
    out = calibrate_twin(TwinConfig(), Ts=ARTICLE_TS_ASSUMED_S, seed=1, pwm_cap=20.0)
    assert set(out.fallback) == {"deadzone", "resistance", "motor_constant", "coulomb", "viscous"}
    assert "does not separate" in out.fallback["coulomb"]
    assert out.belief == TwinConfig()  # every value nominal


def test_a_bad_compute_delay_is_refused() -> None:
    t = np.arange(10) * 0.025
    with pytest.raises(ValueError, match="compute_delay"):
        estimate_joint(
            t, t, t, t, supply_voltage=VS, pwm_max=255.0, gear_ratio=N, compute_delay=0.03
        )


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
