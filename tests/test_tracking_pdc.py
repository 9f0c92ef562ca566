"""Tracking PDC: the full TS-map inverse, augmented Ackermann gains, compensation, batching."""

from __future__ import annotations

import control
import numpy as np
import pytest

from controllers.ackermann import PolePlacementError
from controllers.tracking_pdc import (
    TrackingPDC,
    augmented_gains,
    augmented_models,
    deadzone_inverse,
)
from controllers.ts_inverse import TSMap, invert_input
from identification.ts_model import TSModel
from twin.config import DriverConfig
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.driver import pwm_to_voltage
from twin.references import EllipseReference


@pytest.fixture(scope="module")
def model() -> TSModel:
    m = TSModel.article()
    m.Ts = None  # the tests below run the model at several periods on purpose
    return m


def test_ts_map_equals_the_model_prediction(model: TSModel) -> None:
    rng = np.random.default_rng(1)
    X = np.column_stack(
        [rng.uniform(-200, 200, 300), rng.uniform(-200, 200, 300), rng.uniform(-255, 255, 300)]
    )
    tm = TSMap(model)
    names = model.input_names
    cols = [names.index(n) for n in ("theta_k", "theta_km1", "u_k")]
    Xm = np.empty_like(X)
    Xm[:, cols] = X
    np.testing.assert_allclose(
        tm(X[:, :1], X[:, 1:2], X[:, 2:])[:, 0], model.predict(Xm), rtol=0, atol=1e-10
    )


def test_dfdu_is_the_derivative_with_the_premise(model: TSModel) -> None:
    rng = np.random.default_rng(2)
    th, th1, u = (
        rng.uniform(-150, 150, 200),
        rng.uniform(-150, 150, 200),
        rng.uniform(-250, 250, 200),
    )
    tm = TSMap(model)
    h = 1e-5
    fd = (
        tm(th[:, None], th1[:, None], u[:, None] + h)
        - tm(th[:, None], th1[:, None], u[:, None] - h)
    ) / (2 * h)
    np.testing.assert_allclose(tm.dfdu(th[:, None], th1[:, None], u[:, None]), fd, atol=1e-7)


def _unique_root(tm: TSMap, th: float, th1: float, y: float) -> bool:
    """Exactly one sign change of f(u) - y on a dense grid of [-255, 255]."""
    g = tm(np.full((4001, 1), th), th1, np.linspace(-255, 255, 4001)[:, None])[:, 0] - y
    return int(np.count_nonzero(np.sign(g[:-1]) * np.sign(g[1:]) <= 0)) == 1


def test_inverse_reproduces_u_to_1e9_where_invertible(model: TSModel) -> None:
    """y = f(theta, theta1, u_true); solving f = y gives u_true back (unique roots only)."""
    rng = np.random.default_rng(3)
    tm = TSMap(model)
    n = 400
    th = rng.uniform(-100, 160, n)
    th1 = th + rng.uniform(-4, 4, n)
    u_true = rng.uniform(-250, 250, n)
    y = tm(th[:, None], th1[:, None], u_true[:, None])[:, 0]
    res = invert_input(tm, th[:, None], th1[:, None], y[:, None])
    unique = np.array([_unique_root(tm, a, b, c) for a, b, c in zip(th, th1, y, strict=True)])
    assert unique.sum() > 300  # most random points have one root
    assert np.all(res.invertible[unique, 0])
    np.testing.assert_allclose(res.u[unique, 0], u_true[unique], rtol=0, atol=1e-9)


def test_not_invertible_falls_back_to_the_closest_output(model: TSModel) -> None:
    """A target beyond full PWM: the fallback minimises |f - y| over the bracket (brute force)."""
    tm = TSMap(model)
    th = np.array([[30.0], [-40.0]])
    th1 = th - 1.0
    grid = np.linspace(-255, 255, 20001)
    reach = tm(np.repeat(th, grid.size, 1)[..., None], th1[..., None], grid[None, :, None])[..., 0]
    y = reach.max(axis=1, keepdims=True) + 50.0  # unreachable
    res = invert_input(tm, th, th1, y)
    assert not res.invertible.any()
    best = np.abs(reach - y).min(axis=1)
    assert np.all(np.abs(res.residual[:, 0]) <= best + 1e-6)


def test_augmented_gains_place_the_poles_and_match_control_acker(model: TSModel) -> None:
    tm = TSMap(model)
    coef = tm.coef[0]
    rng = np.random.default_rng(4)
    for poles in ([0.5, 0.6, 0.7], [0.2, 0.5 + 0.3j, 0.5 - 0.3j], list(rng.uniform(-0.9, 0.9, 3))):
        K = augmented_gains(coef, np.asarray(poles))
        A, B = augmented_models(coef)
        for i in range(coef.shape[0]):
            eig = np.linalg.eigvals(A[i] - np.outer(B[i], K[i]))
            np.testing.assert_allclose(
                np.sort_complex(eig), np.sort_complex(np.asarray(poles)), atol=1e-8
            )
            pp = np.real(poles) if np.all(np.imag(poles) == 0) else np.asarray(poles)
            Kc = np.asarray(control.acker(A[i], B[i][:, None], pp), dtype=float).ravel()
            np.testing.assert_allclose(K[i], Kc, rtol=1e-8, atol=1e-10)
    # without integrator: the article's companion closed form k = [(a1 - s)/b, (a2 + q)/b]
    K2 = augmented_gains(coef, np.array([0.3, 0.6]), integral=False)
    a1, a2, b = coef[:, 0], coef[:, 1], coef[:, 2]
    np.testing.assert_allclose(K2, np.stack([(a1 - 0.9) / b, (a2 + 0.18) / b], 1), rtol=1e-10)


def test_uncontrollable_rule_and_bad_poles_refused(model: TSModel) -> None:
    coef = TSMap(model).coef[0].copy()
    coef[3, 2] = 0.0  # b = 0
    with pytest.raises(PolePlacementError, match="controllable"):
        augmented_gains(coef, np.array([0.5, 0.6, 0.7]))
    with pytest.raises(PolePlacementError):
        augmented_gains(TSMap(model).coef[0], np.array([0.5, 0.6, 1.2]))


def test_deadzone_inverse_undoes_the_driver_dead_zone() -> None:
    """Through twin.driver: V(deadzone_inverse(u), dead zone d) = V(u, no dead zone), |u| >= w."""
    d = 8.0
    u = np.concatenate([np.linspace(-255, -1, 200), np.linspace(1, 255, 200)])
    v_comp = pwm_to_voltage(deadzone_inverse(u, d, 1.0, 255.0), DriverConfig(deadzone=d))
    v_ideal = pwm_to_voltage(u, DriverConfig(deadzone=0.0))
    np.testing.assert_allclose(v_comp, v_ideal, rtol=0, atol=1e-12)


@pytest.mark.parametrize("x0", [0.0, 0.5])
def test_inverse_law_gives_the_placed_error_dynamics_on_the_ts_model(
    model: TSModel, x0: float
) -> None:
    """On the TS model the error obeys e(k+1) = x e + y e1 + w z EXACTLY (closed form).

    Poles p: char. poly of [[x, y, w], [1, 0, 0], [1, 0, 1]] is z^3 - (1+x) z^2 + (x-y-w) z + y,
    so x = s1 - 1, y = -s3, w = s1 - 1 + s3 - s2 (s_k: elementary symmetric functions of p).
    """
    Ts = TS
    p = np.array([0.5, 0.6, 0.7])
    s1, s2, s3 = p.sum(), p[0] * p[1] + p[0] * p[2] + p[1] * p[2], p.prod()
    x, y, w = s1 - 1, -s3, s1 - 1 + s3 - s2
    ref = EllipseReference()
    ctrl = TrackingPDC(model, p, Ts=Ts, reference=ref, ff_state="inverse")
    tm = TSMap(model, n_joints=2)
    n = 150
    r = np.degrees(ref.joint(np.arange(n + 1) * Ts))
    th = r[0] + x0
    th1 = th.copy()
    e, e1, z = th - r[0], th1 - r[0], np.zeros(2)
    for k in range(n):
        u = ctrl.compute(k * Ts, np.radians(th), np.radians(r[k]))
        th, th1 = tm(th, th1, u), th
        e_pred = x * e + y * e1 + w * z
        z, e1, e = z + e, e, e_pred
        np.testing.assert_allclose(th - r[k + 1], e_pred, rtol=0, atol=1e-7)
    assert ctrl.fallback == 0


def test_measured_inverse_plus_pdc_feedback_is_unstable_on_the_model(model: TSModel) -> None:
    """The literal reading (measured-state inverse + PDC feedback) amplifies round-off."""
    Ts = TS
    ref = EllipseReference()
    ctrl = TrackingPDC(model, [0.5, 0.6, 0.7], Ts=Ts, reference=ref, ff_state="measured")
    tm = TSMap(model, n_joints=2)
    n = 200
    r = np.degrees(ref.joint(np.arange(n + 1) * Ts))
    th, th1 = r[0].copy(), r[0].copy()
    err = []
    for k in range(n):
        u = ctrl.compute(k * Ts, np.radians(th), np.radians(r[k]))
        th, th1 = tm(th, th1, u), th
        err.append(np.abs(th - r[k + 1]).max())
    assert err[0] < 1e-12 and max(err) > 1e-3


def test_batched_controller_equals_one_per_twin(model: TSModel) -> None:
    rng = np.random.default_rng(5)
    ref = EllipseReference()
    poles = rng.uniform(0.3, 0.8, (3, 2, 3))
    kw = dict(Ts=TS, reference=ref, ff_state="reference")
    batch = TrackingPDC(
        model,
        poles,
        ff_scale=[[0.9], [1.0], [1.1]],
        coulomb=[[1, 2], [0, 0], [3, 1]],
        deadzone=[[0], [4], [8]],
        **kw,
    )
    singles = [
        TrackingPDC(
            model,
            poles[i],
            ff_scale=[0.9, 1.0, 1.1][i],
            coulomb=[[1, 2], [0, 0], [3, 1]][i],
            deadzone=[0, 4, 8][i],
            **kw,
        )
        for i in range(3)
    ]
    for k in range(30):
        t = k * TS
        y = ref.joint(np.array([t]))[0] + rng.normal(0, 0.01, (3, 2))
        ub = batch.compute(t, y, ref.joint(np.array([t]))[0])
        for i in range(3):
            np.testing.assert_allclose(
                ub[i], singles[i].compute(t, y[i], ref.joint([t])[0]), rtol=1e-12, atol=1e-9
            )


def test_model_period_must_match_the_run() -> None:
    m = TSModel.article()
    m.Ts = TS
    with pytest.raises(ValueError, match="identified at Ts"):
        TrackingPDC(m, [0.5, 0.6, 0.7], Ts=0.05)


@pytest.mark.parametrize(
    "kw",
    [
        dict(ff_state="future"),
        dict(blend="max"),
        dict(deadzone=-1.0),
        dict(b_min=0.0),
        dict(coulomb_velocity=0.0),
    ],
)
def test_bad_settings_refused(model: TSModel, kw: dict) -> None:
    with pytest.raises(ValueError):
        TrackingPDC(model, [0.5, 0.6, 0.7], Ts=TS, **kw)


def test_batchable_article_pdc_equals_pdc_controller_article_law(model: TSModel) -> None:
    """Two implementations of Eq. 29 on the tracking error (premise u(k-1)) agree tick by tick."""
    from controllers.pdc import PDCController
    from controllers.tracking_pdc import former_article_pdc

    ref = EllipseReference()
    new = former_article_pdc(Ts=TS, reference=ref, model=model)
    old = PDCController(model, new.K, law="article", Ts=TS, preview=ref)
    rng = np.random.default_rng(7)
    for k in range(40):
        t = TS * k
        r = ref.joint([t])[0]
        y = r + rng.normal(0, 0.02, 2)
        np.testing.assert_allclose(
            new.compute(t, y, r), old.compute(t, y, r), rtol=1e-10, atol=1e-9
        )
