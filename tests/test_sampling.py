"""Sampling-period evidence: closed forms on synthetic models, and the settled constant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from identification.calibration import simulate_bench
from identification.excitation import staircase
from identification.sampling import (
    assumed_period,
    combine_bounds,
    estimate_ts,
    free_run_evidence,
    rated_speed_evidence,
    time_constant_evidence,
    velocity_arx,
)
from identification.ts_model import TSModel
from twin import constants as C
from twin.config import DriverConfig, EncoderConfig, FrictionConfig, MotorConfig, TwinConfig
from twin.supervisor import SupervisorConfig, schedule


def test_velocity_arx_recovers_a_known_velocity_model():
    rng = np.random.default_rng(3)
    u = rng.uniform(-255, 255, 400)
    p, b, c = 0.55, 0.03, -0.2
    v, th = 0.0, [0.0]
    for k in range(u.size):
        v = p * v + b * u[k] + c if k else b * u[k] + c
        th.append(th[-1] + v)
    assert velocity_arx(np.array(th), u) == pytest.approx((p, b, c), abs=1e-9)


def _one_rule_integrator(p: float, b: float) -> TSModel:
    """theta(k+1) = (1 + p) theta(k) - p theta(k-1) + b u(k): an integrator with pole p."""
    return TSModel(
        input_names=("theta_k", "theta_km1", "u_k"),
        centers=[[0.0], [0.0], [0.0]],
        sigmas=[[100.0], [100.0], [100.0]],
        consequents=[[1.0 + p, -p, b, 0.0]],
        Ts=None,
    )


def test_rated_speed_estimate_is_the_closed_form_on_a_linear_model():
    p = 0.6
    ts_true = 0.025  # full PWM must move 720 deg/s * Ts = 18 deg per sample
    b = 720.0 * ts_true * (1 - p) / 255.0
    a = rated_speed_evidence(_one_rule_integrator(p, b), excitation_ts=(0.02,), seeds=(0,))
    assert a["Ts"] == pytest.approx(ts_true, rel=1e-9)
    assert a["p"] == pytest.approx(p, abs=1e-9)


def test_settled_constant_is_the_article_models_estimate_on_the_physics_grid():
    e = estimate_ts(with_twin=False)
    assert e.Ts == pytest.approx(C.ARTICLE_TS_ASSUMED_S, abs=1e-12)
    assert e.interval == pytest.approx(C.ARTICLE_TS_RATED_SPEED_S, abs=1e-12)
    assert C.ARTICLE_TS_LOWER_BOUND_S == C.ARTICLE_TS_RATED_SPEED_S[0]
    # the interval follows from the evidence table by the stated rule
    (lo, hi), _ = combine_bounds(C.ARTICLE_TS_EVIDENCE_S)
    assert (lo, hi) == C.ARTICLE_TS_INTERVAL_S
    assert all(
        lo <= v[1] and v[2] <= hi for v in C.ARTICLE_TS_EVIDENCE_S.values() if v[0] == "estimate"
    )
    # the assumed period is flagged when the evidence excludes it (it did at 0.02 < 0.021 s)
    inside = lo <= C.ARTICLE_TS_ASSUMED_S <= hi
    assert inside is not C.ARTICLE_TS_ASSUMED_OUTSIDE_INTERVAL
    # the rule: on the physics step and the supervisor's period, above every nominal lower bound
    sup = SupervisorConfig().period
    assert C.ARTICLE_TS_ASSUMED_S == pytest.approx(
        assumed_period(C.ARTICLE_TS_EVIDENCE_S, (C.PHYSICS_TIMESTEP, sup)), abs=1e-12
    )
    assert e.interval[1] < e.Ts  # above the rated-speed evidence A (a lower bound)
    steps = C.ARTICLE_TS_ASSUMED_S / C.PHYSICS_TIMESTEP
    assert steps == pytest.approx(round(steps), abs=1e-9)
    for dt in (C.PHYSICS_TIMESTEP, C.PHYSICS_TIMESTEP / 2):  # the supervisor runs at this Ts
        assert schedule(sup, C.ARTICLE_TS_ASSUMED_S, round(C.ARTICLE_TS_ASSUMED_S / dt)) == (1, 5)
    lo, hi = e.detail["rated_speed"]["spread"]
    assert 0.018 < lo < hi < 0.022  # rule 1 alone gave 0.048 s: the blended model is 2.4x slower
    assert "assumed" in e.markdown() and "0.0210 – 0.0500" in e.markdown()


def test_assumed_period_by_hand() -> None:
    """The smallest whole multiple of the periods' lcm at or above the largest NOMINAL lower
    bound (each lower entry's high value): 0.0231 s -> 47 x 0.5 ms = 0.0235 s on the physics
    step alone, 5 x 5 ms = 0.025 s with the supervisor's 5 ms; a bound on the grid is kept;
    estimates do not count."""
    ev = {
        "a": ("lower", 0.0210, 0.0231),
        "b": ("lower", 0.017, 0.0225),
        "e": ("estimate", 0.03, 0.05),
    }
    assert assumed_period(ev, (0.0005,)) == pytest.approx(0.0235, abs=1e-15)
    assert assumed_period(ev, (0.0005, 0.005)) == pytest.approx(0.025, abs=1e-15)
    assert assumed_period(ev, (0.00025, 0.005)) == pytest.approx(0.025, abs=1e-15)
    assert assumed_period({"x": ("lower", 0.0, 0.025)}, (0.0005, 0.005)) == pytest.approx(0.025)
    assert assumed_period(ev | {"x": ("estimate", 0.0, 0.09)}, (0.0005,)) == pytest.approx(0.0235)
    with pytest.raises(ValueError, match="no lower bound"):
        assumed_period({"e": ("estimate", 0.03, 0.05)}, (0.0005,))
    with pytest.raises(ValueError, match="multiple_of"):
        assumed_period(ev, (0.0,))


def test_linear_bench_is_the_zoh_discretisation_of_its_electromechanical_time_constant():
    """Friction, dead zone, quantisation, inductance off: theta'' = (g V - theta') / tau with
    tau = J R / K^2, g = 1 / K; ZOH at Ts: v(k+1) = p v(k) + b0 u(k) + b1 u(k-1), p = e^(-Ts/tau),
    b0 + b1 = g' Ts (1 - p) (g' = g * 24 V / 255 counts, in deg/s/count)."""
    cfg = TwinConfig(
        motor=MotorConfig(inductance=0.0, thermal_resistance=0.0),
        friction=FrictionConfig(enabled=False),
        driver=DriverConfig(deadzone=0.0),
        encoder=EncoderConfig(counts_per_rev=0),
    )
    Ts = 0.02
    ev = time_constant_evidence(0.5, 0.02, config=cfg, grid=(Ts,))
    K, R = cfg.motor.output_constant, cfg.motor.resistance
    tau = ev["inertia"] * R / K**2
    assert ev["tau"] == pytest.approx(tau, rel=1e-12)
    assert ev["Ts_pole_closed_form"] == pytest.approx(-tau * math.log(0.5), rel=1e-12)
    u = staircase(400, Ts, seed=0)
    th = simulate_bench(u, Ts, config=cfg).y_deg  # th[k] measured before u[k]
    v = np.diff(th)  # v[k] responds to u[k]
    Phi = np.column_stack([v[1:-1], u[2:-1], u[1:-2]])
    (p, b0, b1), *_ = np.linalg.lstsq(Phi, v[2:], rcond=None)
    p_true = math.exp(-Ts / tau)
    assert p == pytest.approx(p_true, abs=3e-3)
    # the integrator's exact number: implicit Euler per 0.5 ms step, (1 + dt / tau)^(-Ts / dt)
    dt = cfg.physics.timestep
    assert p == pytest.approx((1 + dt / tau) ** (-round(Ts / dt)), abs=5e-4)
    g = math.degrees(24.0 / 255.0 / K)
    assert b0 + b1 == pytest.approx(g * Ts * (1 - p_true), rel=1e-2)
    # the article's structure (no u(k-1)) sees a slower pole: evidence B fits the twin that way
    assert ev["grid"][0]["p_twin"] > p_true


def test_bounds_combine_as_bounds_largest_lower_smallest_upper():
    ev = {
        "a": ("lower", 0.017, 0.0225),
        "b": ("lower", 0.021, 0.023),
        "c": ("lower", 0.012, 0.013),
        "d": ("estimate", 0.026, 0.044),
        "e": ("estimate", 0.05, 0.05),
    }
    (lo, hi), why = combine_bounds(ev)
    assert (lo, hi) == (0.021, 0.05)  # no upper bound: the largest estimate closes it
    assert "b" in why["lower"] and "no upper bound" in why["upper"]
    (lo, hi), why = combine_bounds(ev | {"u1": ("upper", 0.0, 0.04), "u2": ("upper", 0.0, 0.03)})
    assert (lo, hi) == (0.021, 0.03) and "u2" in why["upper"]
    with pytest.raises(ValueError, match="excludes every Ts"):
        combine_bounds(ev | {"u": ("upper", 0.0, 0.02)})
    with pytest.raises(ValueError, match="no lower bound"):
        combine_bounds({"d": ("estimate", 0.02, 0.03)})
    with pytest.raises(ValueError, match="unknown evidence kind"):
        combine_bounds(ev | {"x": ("bound", 0.01, 0.02)})


def test_free_run_bound_is_the_steady_speed_over_the_rated_speed():
    """The one-rule integrator at full PWM settles at b 255 / (1 - p) deg/sample (closed form);
    Ts >= that over 720 deg/s, and over 792 deg/s with the rating's +10 %."""
    p, b = 0.2, 0.04  # a fast pole: steady within the staircase's universe
    a = free_run_evidence(_one_rule_integrator(p, b), excitation_ts=(0.02,), seeds=(0,))
    v = b * 255 / (1 - p)  # 12.75 deg/sample
    for key in ("+255", "-255"):
        assert a[key]["v_max"] == pytest.approx(v, rel=1e-6)
        assert a[key]["bound_nominal"] == pytest.approx(v / 720.0, rel=1e-6)
        assert a[key]["bound"] == pytest.approx(v / 792.0, rel=1e-6)


def test_the_article_models_free_run_sets_the_lower_end():
    a = free_run_evidence()
    low, high = C.ARTICLE_TS_EVIDENCE_S[
        "free run at -255: 16.6 deg per sample vs 720 deg/s (+10 %: 792)"
    ][1:]
    assert a["-255"]["bound"] == pytest.approx(low, abs=5e-5)
    assert a["-255"]["bound_nominal"] == pytest.approx(high, abs=5e-5)
    assert a["-255"]["v_max"] == pytest.approx(16.6, abs=0.05)
    assert C.ARTICLE_TS_INTERVAL_S[0] == low
