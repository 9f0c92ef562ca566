"""TSModel and TSPlant: hand-computed values from the article's Table 4 and consequents."""

from __future__ import annotations

import math

import numpy as np
import pytest

from identification.ts_model import TSModel, TSModelError, parse_regressor, rule_indices
from identification.ts_plant import TSPlant
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.protocols import Plant

# Table 4 of the article (centre, sigma) per input, Neg then Pos.
TABLE4 = [
    [(-289.0366, 245.1064), (165.5040, 244.5231)],
    [(-294.3894, 240.4092), (169.8350, 230.1140)],
    [(-156.2638, 173.1065), (167.7756, 199.8454)],
]
# The eight consequents [a1, a2, b, c] with the reconstructed signs (docs/ts_reconstruction.md).
CONS = [
    [1.3429, -0.3224, 0.0930, 28.9315],
    [2.2161, -1.2784, 0.0605, -35.1175],
    [-14.9584, 15.6563, 1.9878, -9.2235],
    [14.4779, -14.9297, 0.8762, -55.4237],
    [15.2692, -13.6119, -1.8353, 20.2845],
    [-7.8124, 9.3320, -0.7844, -67.6131],
    [2.0902, -1.1247, -0.0908, -18.8767],
    [0.3426, 0.4922, -0.0381, 90.6751],
]


def hand_predict(x: tuple[float, float, float]) -> tuple[list[float], float]:
    """Scalar evaluation written out from Eq. 37, Eq. 30 and the article's rule list."""
    mu = [[math.exp(-((x[i] - c) ** 2) / (2 * s**2)) for (c, s) in TABLE4[i]] for i in range(3)]
    # Rules in the article's order: (Neg,Neg,Neg), (Neg,Neg,Pos), (Neg,Pos,Neg), ...
    w = []
    for j1 in (0, 1):
        for j2 in (0, 1):
            for j3 in (0, 1):
                w.append(mu[0][j1] * mu[1][j2] * mu[2][j3])
    total = sum(w)
    h = [wi / total for wi in w]
    y = sum(
        h[r] * (CONS[r][0] * x[0] + CONS[r][1] * x[1] + CONS[r][2] * x[2] + CONS[r][3])
        for r in range(8)
    )
    return h, y


@pytest.mark.parametrize(
    "x", [(0.0, 0.0, 0.0), (10.0, 5.0, 100.0), (-120.0, -118.0, -200.0), (300.0, 280.0, 255.0)]
)
def test_article_model_matches_hand_computation(x):
    m = TSModel.article()
    h_ref, y_ref = hand_predict(x)
    np.testing.assert_allclose(m.firing([x])[0], h_ref, rtol=1e-12, atol=1e-15)
    assert m.predict([x])[0] == pytest.approx(y_ref, rel=1e-12, abs=1e-12)


def test_article_structure_and_rule_order():
    m = TSModel.article()
    assert m.input_names == ("theta_k", "theta_km1", "u_k")
    assert m.n_mf == (2, 2, 2) and m.n_rules == 8
    np.testing.assert_array_equal(m.centers, [[c for c, _ in row] for row in TABLE4])
    np.testing.assert_array_equal(m.sigmas, [[s for _, s in row] for row in TABLE4])
    np.testing.assert_array_equal(m.consequents, CONS)
    # The article's third rule: theta(k) Neg, theta(k-1) Pos, u(k) Neg.
    assert m.rule_labels()[2] == "theta_k is Neg and theta_km1 is Pos and u_k is Neg"
    np.testing.assert_array_equal(rule_indices((2, 3))[:4], [[0, 0], [0, 1], [0, 2], [1, 0]])
    assert m.Ts == pytest.approx(ARTICLE_TS_ASSUMED_S)  # the assumed period (not printed)


def test_firing_is_convex_and_finite_far_outside():
    m = TSModel.article()
    X = np.array([[1e5, -1e5, 1e4], [0.0, 0.0, 0.0]])
    h = m.firing(X)
    assert np.isfinite(h).all() and np.allclose(h.sum(1), 1.0) and (h >= 0).all()
    # Far in the (Pos, Neg, Pos) corner rule 6 takes all the weight.
    assert h[0, 5] == pytest.approx(1.0)


def test_local_models_companion_form():
    A, B, c = TSModel.article().local_models()
    assert A.shape == (8, 2, 2) and B.shape == (8, 2, 1) and c.shape == (8, 2)
    for r in range(8):
        np.testing.assert_array_equal(A[r], [[CONS[r][0], CONS[r][1]], [1.0, 0.0]])
        np.testing.assert_array_equal(B[r], [[CONS[r][2]], [0.0]])
        np.testing.assert_array_equal(c[r], [CONS[r][3], 0.0])


def test_local_models_rejects_other_structures():
    m = TSModel(
        ("theta_k", "u_k"), [[0.0, 1.0], [0.0, 1.0]], [[1.0, 1.0], [1.0, 1.0]], np.zeros((4, 3))
    )
    with pytest.raises(TSModelError, match="theta_km1"):
        m.local_models()


def test_simulate_equals_recursive_predict():
    m = TSModel.article()
    rng = np.random.default_rng(0)
    u = rng.uniform(-255, 255, 30)
    y = m.simulate(u, [1.0, 2.0])
    assert y.shape == (31,) and y[0] == 2.0
    prev, cur = 1.0, 2.0
    for k in range(30):
        nxt = m.predict([[cur, prev, u[k]]])[0]
        assert y[k + 1] == pytest.approx(nxt, rel=1e-12)
        prev, cur = cur, nxt


def test_json_roundtrip_ragged(tmp_path):
    m = TSModel(
        input_names=("theta_k", "u_k"),
        centers=[[-1.0, 0.0, 1.0], [-2.0, 2.0, np.nan]],
        sigmas=[[1.0, 1.0, 1.0], [1.5, 1.5, np.nan]],
        consequents=np.arange(18.0).reshape(6, 3),
        Ts=0.02,
    )
    assert m.n_mf == (3, 2)
    m2 = TSModel.from_json(m.to_json(tmp_path / "m.json"))
    assert m2.n_mf == (3, 2) and m2.Ts == 0.02
    X = np.array([[0.3, -0.7], [2.0, 1.0]])
    np.testing.assert_array_equal(m.predict(X), m2.predict(X))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigmas": [[1.0, -1.0]]}, "sigmas must be > 0"),
        ({"consequents": np.zeros((3, 2))}, "consequents must be"),
        ({"centers": [[0.0, 1.0], [0.0, 1.0]]}, "centers"),
    ],
)
def test_bad_models_are_rejected(kwargs, match):
    base = {
        "input_names": ("x",),
        "centers": [[0.0, 1.0]],
        "sigmas": [[1.0, 1.0]],
        "consequents": np.zeros((2, 2)),
    }
    base.update(kwargs)
    with pytest.raises(TSModelError, match=match):
        TSModel(**base)


def test_bad_X_is_rejected():
    m = TSModel.article()
    with pytest.raises(TSModelError, match=r"shape \(N, 3\)"):
        m.predict(np.zeros((4, 2)))
    with pytest.raises(TSModelError, match="NaN"):
        m.predict([[np.nan, 0.0, 0.0]])


def test_parse_regressor():
    assert parse_regressor("theta_k") == ("theta", 0)
    assert parse_regressor("u_km3") == ("u", 3)
    assert parse_regressor("x1") is None


def test_ts_plant_protocol_units_and_saturation():
    plant = TSPlant()
    assert isinstance(plant, Plant)
    assert plant.timestep == pytest.approx(ARTICLE_TS_ASSUMED_S)
    plant.reset(np.array([math.radians(10.0)]))
    plant.apply(np.array([1000.0]))  # saturates at 255
    plant.advance(1)
    _, y_ref = hand_predict((10.0, 10.0, 255.0))
    assert plant.measure()[0] == pytest.approx(math.radians(y_ref), rel=1e-12)
    r = plant.readouts()
    assert set(r) == {"q", "q_meas", "pwm"} and r["pwm"][0] == 255.0
    with pytest.raises(ValueError, match="pwm"):
        plant.apply(np.array([np.nan]))


def test_ts_plant_in_the_twin_loop_equals_free_run():
    from twin.control_utils import PlaybackController
    from twin.loop import run_closed_loop
    from twin.references import ArrayReference

    u = np.linspace(-100.0, 150.0, 20)
    Ts = ARTICLE_TS_ASSUMED_S
    ref = ArrayReference(t=np.arange(20) * Ts, q=np.zeros((20, 1)))
    rec = run_closed_loop(
        TSPlant(), PlaybackController(u), ref, duration=20 * Ts, Ts=Ts, q0=np.zeros(1)
    )
    y = TSModel.article().simulate(u, 0.0)
    np.testing.assert_allclose(np.degrees(rec["q_meas"][:, 0]), y[:-1], atol=1e-9)
