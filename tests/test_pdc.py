"""Fuzzy PDC controller and its compiled batch simulation."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.ackermann import rule_gains
from controllers.pdc import PDCController, ts_arrays
from controllers.pdc_kernel import pdc_rmse_batch, pdc_simulate
from identification.ts_model import TSModel
from identification.ts_plant import TSPlant
from twin.loop import run_closed_loop
from twin.metrics import joint_rmse_deg
from twin.references import SinusoidReference, StepReference
from twin.units import deg_to_rad, rad_to_deg

TS = TSModel.article().Ts  # the model's own period (the TS plant runs only at it)
# the article's Table 6 poles (intact in the text extraction)
TABLE6 = np.array(
    [
        [0.2676, 0.6735],
        [0.2180, 0.3513],
        [0.1654, 0.4146],
        [0.3994, 0.2308],
        [0.6410, 0.2691],
        [0.2778, 0.3491],
        [0.8130, 0.3941],
        [0.9900, 0.5299],
    ]
)


@pytest.fixture(scope="module")
def article() -> TSModel:
    return TSModel.article()


def _linear_model(a1: float, a2: float, b: float, c: float = 0.0) -> TSModel:
    """A TS model whose 8 rules are all the same linear model (so it is that linear model)."""
    cons = np.tile([a1, a2, b, c], (8, 1))
    return TSModel(
        input_names=("theta_k", "theta_km1", "u_k"),
        centers=[[-100.0, 100.0], [-100.0, 100.0], [-100.0, 100.0]],
        sigmas=[[80.0, 80.0], [80.0, 80.0], [80.0, 80.0]],
        consequents=cons,
        Ts=TS,
    )


@pytest.mark.parametrize("law", ["article", "feedforward"])
@pytest.mark.parametrize("premise", ["previous", "fixed_point"])
def test_kernel_equals_controller_on_ts_plant(article: TSModel, law: str, premise: str) -> None:
    ts = ts_arrays(article)
    K = rule_gains(ts.A, ts.B, TABLE6)
    ref = SinusoidReference()
    n = 400
    ctrl = PDCController(article, K, law=law, premise_u=premise, Ts=TS, preview=ref)
    rec = run_closed_loop(TSPlant(article), ctrl, ref, duration=n * TS, Ts=TS)
    r_deg = rad_to_deg(ref.joint(np.arange(n + 1) * TS)[:, 0])
    traj = pdc_simulate(ts, K, r_deg, law=law, premise_u=premise)
    np.testing.assert_allclose(traj[:n], rad_to_deg(rec["q_meas"][:, 0]), rtol=0, atol=1e-9)
    rmse = pdc_rmse_batch(ts, K[None], r_deg, law=law, premise_u=premise)[0]
    assert rmse == pytest.approx(joint_rmse_deg(rec)["q1"], rel=1e-9)


def test_batch_is_independent_per_agent(article: TSModel) -> None:
    ts = ts_arrays(article)
    rng = np.random.default_rng(0)
    Ks = np.stack([rule_gains(ts.A, ts.B, rng.uniform(0.04, 0.98, (8, 2))) for _ in range(5)])
    r = 45 * np.sin(2 * np.pi * 0.005 * np.arange(301) * TS)
    batch = pdc_rmse_batch(ts, Ks, r, law="article")
    single = [pdc_rmse_batch(ts, Ks[i : i + 1], r, law="article")[0] for i in range(5)]
    np.testing.assert_array_equal(batch, single)
    np.testing.assert_array_equal(batch[::-1], pdc_rmse_batch(ts, Ks[::-1], r, law="article"))


def test_feedforward_pdc_regulates_article_model_to_set_point(article: TSModel) -> None:
    ts = ts_arrays(article)
    K = rule_gains(ts.A, ts.B, TABLE6)
    ref = StepReference(times=(0.0,), values=((float(deg_to_rad(30.0)),),))
    ctrl = PDCController(article, K, law="feedforward", Ts=TS, preview=ref)
    rec = run_closed_loop(TSPlant(article), ctrl, ref, duration=20.0, Ts=TS, q0=np.zeros(1))
    err = rad_to_deg(rec["q_ref"][:, 0] - rec["q_meas"][:, 0])
    assert abs(err[0]) == pytest.approx(30.0)
    assert np.all(np.abs(err[-100:]) < 1e-3)
    assert np.all(np.abs(rec["pwm"]) <= 255)


def test_article_law_on_linear_model_follows_placed_poles() -> None:
    # One linear model, c = 0, reference 0: e(k) = (A - B K)^k e(0) exactly (Eq. 32 with r = 1).
    model = _linear_model(1.6, -0.6, 0.05)
    ts = ts_arrays(model)
    poles = np.tile([0.7, 0.4], (8, 1))
    K = rule_gains(ts.A, ts.B, poles)
    th0 = 5.0
    traj = pdc_simulate(ts, K, np.zeros(41), theta0_deg=th0, law="article")
    G = ts.A[0] - ts.B[0] @ K[0][None]
    x = np.array([th0, th0])
    expected = [x[0]]
    for _ in range(40):
        x = G @ x
        expected.append(x[0])
    np.testing.assert_allclose(traj, expected, atol=1e-10)
    # closed form of the modes: theta(k) = alpha 0.7^k + beta 0.4^k
    k = np.arange(41)
    M = np.stack([0.7 ** k[:2], 0.4 ** k[:2]], axis=1)
    ab = np.linalg.solve(M, [th0, expected[1]])
    np.testing.assert_allclose(traj, ab[0] * 0.7**k + ab[1] * 0.4**k, atol=1e-10)


def test_saturation_limits_command(article: TSModel) -> None:
    ts = ts_arrays(article)
    K = 100 * rule_gains(ts.A, ts.B, TABLE6)
    ctrl = PDCController(article, K, law="article", pwm_limit=100.0)
    u = ctrl.compute(0.0, np.array([1.0]), np.array([0.0]))
    assert abs(u[0]) == 100.0


def test_two_joints_have_independent_gains(article: TSModel) -> None:
    ts = ts_arrays(article)
    K1 = rule_gains(ts.A, ts.B, TABLE6)
    K2 = rule_gains(ts.A, ts.B, np.full((8, 2), 0.5))
    both = PDCController(article, np.stack([K1, K2]), law="article")
    one = PDCController(article, K1, law="article")
    two = PDCController(article, K2, law="article")
    m, r = np.array([0.1, 0.1]), np.array([0.3, 0.3])
    u = both.compute(0.0, m, r)
    assert u[0] == pytest.approx(one.compute(0.0, m[:1], r[:1])[0])
    assert u[1] == pytest.approx(two.compute(0.0, m[1:], r[1:])[0])


def test_from_poles_equals_gains(article: TSModel) -> None:
    ts = ts_arrays(article)
    a = PDCController.from_poles(article, TABLE6, law="article")
    np.testing.assert_allclose(a.K[0], rule_gains(ts.A, ts.B, TABLE6))
    b = PDCController.from_poles(article, np.stack([TABLE6, TABLE6]).reshape(2, 16))
    assert b.n_joints == 2


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(law="lqr"), "unknown law"),
        (dict(premise_u="future"), "unknown premise_u"),
        (dict(n_fixed_point=0), "n_fixed_point"),
        (dict(pwm_limit=-1.0), "pwm_limit"),
        (dict(preview=SinusoidReference()), "Ts"),
    ],
)
def test_bad_options_refused(article: TSModel, kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PDCController(article, np.zeros((8, 2)), **kw)


def test_bad_shapes_refused(article: TSModel) -> None:
    with pytest.raises(ValueError, match="rules"):
        PDCController(article, np.zeros((4, 2)))
    c = PDCController(article, np.zeros((8, 2)))
    with pytest.raises(ValueError, match="shape"):
        c.compute(0.0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="gains must have shape"):
        pdc_rmse_batch(ts_arrays(article), np.zeros((8, 2)), np.zeros(10))
