"""The article twin: physical bounds, the selection rule and the profile worked by hand, a bounded
fit recovering known parameters within its interval, refusals."""

from __future__ import annotations

import math

import pytest

from experiments.article_twin import CHI2_95, identifiability, select
from identification.calibration import PHYSICAL_BOUNDS, CalibrationError, calibrate, config_with
from identification.excitation import staircase
from twin.config import TwinConfig


def _pt(c: float, d: float, e: float, s44: float) -> dict:
    return {"held": {"friction.coulomb": c, "driver.deadzone": d}, "rmse_w": e, "s44": s44}


def test_selection_rule_and_front_by_hand() -> None:
    pts = [
        _pt(0.1, 1, 2.0, 0.10),
        _pt(0.4, 1, 2.2, 0.40),
        _pt(1.0, 1, 4.0, 0.45),
        _pt(2.0, 1, 2.1, 0.05),
    ]
    # scores: |ln(e/2.0)| + |ln(s44/0.3979)|
    score = [abs(math.log(p["rmse_w"] / 2.0)) + abs(math.log(p["s44"] / 0.3979)) for p in pts]
    assert score.index(min(score)) == 1  # 0.0953 + 0.0053 beats 0 + 1.381
    k, front = select(pts)
    assert k == 1
    # front: 0 (best e), 1 (best s44); 2 is beaten by 1 on both; 3 by 0 on both
    assert front == [True, True, False, False]


def test_profile_likelihood_by_hand() -> None:
    n = 100
    pts = [
        _pt(0.1, 1, 1.00, 0.4),
        _pt(0.1, 4, 1.02, 0.4),
        _pt(2.0, 1, 1.30, 0.4),
        _pt(2.0, 4, 1.01, 0.4),
    ]
    out = identifiability(pts, n, {"friction.coulomb": (0.1, 2.0), "driver.deadzone": (1, 4)})
    c = out["friction.coulomb"]["profile"]
    assert c[0.1] == 0.0
    assert c[2.0] == pytest.approx(n * math.log(1.01**2 / 1.0), rel=1e-12)  # 1.99 < 3.84
    assert out["friction.coulomb"]["set95"] == [0.1, 2.0]
    assert not out["friction.coulomb"]["identifiable"]  # the whole range fits
    d = out["driver.deadzone"]["profile"]
    assert d[4] == pytest.approx(n * math.log(1.01**2), rel=1e-12)
    pts[3]["rmse_w"] = 1.03  # now dz = 4's best is 1.02: LR = 100 ln 1.0404 = 3.96 > 3.84
    out = identifiability(pts, n, {"friction.coulomb": (0.1, 2.0), "driver.deadzone": (1, 4)})
    assert out["driver.deadzone"]["profile"][4] > CHI2_95
    assert out["driver.deadzone"]["set95"] == [1] and out["driver.deadzone"]["identifiable"]


def test_bounded_fit_recovers_known_parameters_within_its_interval() -> None:
    """The twin's own data with a physical friction and dead zone held at their truth: the
    motor constant and viscous friction come back within 3 of their 95 % half-widths."""
    from identification.calibration import simulate_bench

    truth = {
        "friction.coulomb": 0.4,
        "driver.deadzone": 4.0,
        "motor.motor_constant": 0.070,
        "friction.viscous": 0.03,
    }
    import numpy as np

    from identification.data_io import IOData

    cfg = config_with(TwinConfig(), truth)
    clean = simulate_bench(staircase(120, 0.05, seed=1), 0.05, config=cfg)
    # seeded white measurement noise (0.5°): the residual the Wald interval assumes
    noise = np.radians(0.5) * np.random.default_rng(7).standard_normal(len(clean))
    data = IOData(clean.t, clean.u, clean.y + noise, "noisy twin")
    base = config_with(TwinConfig(), {k: truth[k] for k in ("friction.coulomb", "driver.deadzone")})
    fit = ("motor.motor_constant", "friction.viscous")
    res = calibrate(
        data,
        base_config=base,
        fit=fit,
        max_iters=8,
        bounds={"friction.viscous": PHYSICAL_BOUNDS["friction.viscous"]},
    )
    for name in fit:
        assert abs(res.values[name] - truth[name]) <= 3 * res.ci95[name] + 1e-9, name
        assert res.ci95[name] < truth[name], name  # identifiable by the stated rule
    lo, hi = PHYSICAL_BOUNDS["friction.viscous"]
    assert lo <= res.values["friction.viscous"] <= hi


def test_physical_bounds_lie_inside_the_fittable_ranges_and_bad_bounds_are_refused() -> None:
    from identification.calibration import FITTABLE

    for k, (lo, hi) in PHYSICAL_BOUNDS.items():
        assert FITTABLE[k][0] <= lo < hi <= FITTABLE[k][1]
    assert PHYSICAL_BOUNDS["friction.coulomb"][0] > 0 and PHYSICAL_BOUNDS["driver.deadzone"][0] > 0
    data = __import__("identification.calibration", fromlist=["x"]).simulate_bench(
        staircase(40, 0.05, seed=0), 0.05
    )
    with pytest.raises(CalibrationError, match=r"bounds for 'friction\.viscous'"):
        calibrate(data, fit=("friction.viscous",), bounds={"friction.viscous": (0.0, 9.0)})


def test_from_article_refuses_a_fit_list_before_any_work(tmp_path, capsys) -> None:
    from experiments.cli import main

    out = tmp_path / "a"
    argv = [
        "identify",
        "calibrate",
        "--from-article",
        "--fit",
        "driver.deadzone",
        "--out",
        str(out),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len([x for x in err.splitlines() if x.strip()]) == 1 and "--fit" in err
    assert not out.exists()


def test_profile_interval_of_a_quadratic_log_likelihood_is_its_wald_interval() -> None:
    """Linear regression y = θ x + e: the cost Σ (y − θ x)² is exactly quadratic in θ, so the
    profile set n ln(S(θ) / S0) ≤ 3.841 has the closed-form half-width
    sqrt(S0 (e^(3.841 / n) − 1) / Σ x²), which for large n is the Wald half-width
    1.96 sqrt(S0 / n / Σ x²); an end beyond a bound is the bound."""
    import numpy as np

    from identification.calibration import CHI2_1_95, profile_interval

    rng = np.random.default_rng(5)
    n = 2000
    x = rng.uniform(-1.0, 1.0, n)
    y = 0.7 * x + rng.normal(0.0, 0.1, n)
    sxx = float(x @ x)
    th = float(x @ y) / sxx

    def cost(t: float) -> float:
        return float(np.sum((y - t * x) ** 2))

    s0 = cost(th)
    half = math.sqrt(s0 * (math.exp(CHI2_1_95 / n) - 1.0) / sxx)
    wald = 1.959964 * math.sqrt(s0 / n / sxx)
    lo, hi = profile_interval(cost, th, n, scale=1e-4)
    assert lo == pytest.approx(th - half, abs=1e-10) and hi == pytest.approx(th + half, abs=1e-10)
    assert half == pytest.approx(wald, rel=1e-3)
    lo, hi = profile_interval(cost, th, n, scale=1e-4, bounds=(th - half / 2, math.inf))
    assert lo == th - half / 2 and hi == pytest.approx(th + half, abs=1e-10)
    with pytest.raises(ValueError, match="scale"):
        profile_interval(cost, th, n, scale=0.0)


def test_motor_constant_profile_of_the_article_twin_matches_its_wald_interval() -> None:
    """The shipped article preset on its own record (the TS model's staircase, seed 0): the
    motor constant's profile interval (the cost re-simulated at each value) contains the fit
    and has the Wald half-width of mujoco.sysid's Jacobian within 10 % (the cost is nearly
    quadratic there)."""
    from experiments.identification_runs import excite
    from identification.calibration import profile_likelihood
    from twin import presets
    from twin.constants import ARTICLE_TS_ASSUMED_S as TS

    d = presets.describe("article")
    st = d["fit"]["identifiability"]["motor.motor_constant"]
    cfg = presets.load("article")
    v = cfg.motor.motor_constant
    data = excite("article", staircase(640, TS, seed=0), TS, "seed0")
    prof = profile_likelihood(
        data, "motor.motor_constant", v, base_config=cfg, Ts=TS, chunk=20, scale=st["ci95"]
    )
    lo, hi = prof["interval"]
    assert lo < v < hi and prof["n"] == 576
    assert (hi - lo) / 2 == pytest.approx(st["ci95"], rel=0.10)
    assert st["profile95"] == pytest.approx([lo, hi], rel=1e-6)  # the preset records it
