"""Stability analysis of PDC gain sets: pair eigenvalues and the common-Lyapunov LMIs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from controllers.ackermann import rule_gains
from controllers.stability import (
    closed_loop_matrices,
    common_lyapunov,
    lyapunov_decay_rate,
    pair_eigenvalues,
    pdc_synthesis,
)
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S as TS


def _companion(a1: np.ndarray, a2: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = a1.size
    A = np.zeros((r, 2, 2))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = a1, a2, 1.0
    B = np.zeros((r, 2, 1))
    B[:, 0, 0] = b
    return A, B


def _random_close_ts(rng: np.random.Generator, r: int, spread: float):
    """TS systems whose local models differ by ``spread`` around one nominal model."""
    a1 = 1.6 + spread * rng.uniform(-1, 1, r)
    a2 = -0.6 + spread * rng.uniform(-1, 1, r)
    b = 0.1 * (1 + spread * rng.uniform(-1, 1, r))
    return _companion(a1, a2, b)


def test_closed_loop_matrices_by_definition() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 2, 2))
    B = rng.normal(size=(3, 2, 1))
    K = rng.normal(size=(3, 2))
    G = closed_loop_matrices(A, B, K)
    for i in range(3):
        for j in range(3):
            np.testing.assert_allclose(G[i, j], A[i] - B[i] @ K[j][None, :], atol=1e-15)


def test_diagonal_pair_eigenvalues_are_the_placed_poles() -> None:
    rng = np.random.default_rng(1)
    A, B = _random_close_ts(rng, 8, 0.3)
    poles = rng.uniform(0.04, 0.98, (8, 2))
    K = rule_gains(A, B, poles)
    eig = pair_eigenvalues(A, B, K)
    for i in range(8):
        np.testing.assert_allclose(np.sort(eig[i, i].real), np.sort(poles[i]), atol=1e-10)


def test_identical_closed_loops_are_proven_with_a_valid_lyapunov_matrix() -> None:
    # Same local model in every rule -> every G_ij equals one Schur matrix G; a common P exists
    # (the solution of the discrete Lyapunov equation), so the LMIs must be feasible.
    A, B = _companion(np.full(4, 1.5), np.full(4, -0.7), np.full(4, 0.2))
    K = rule_gains(A, B, np.tile([0.6, 0.3], (4, 1)))
    res = common_lyapunov(A, B, K)
    assert res.proven, res
    G = A[0] - B[0] @ K[0][None]
    assert res.P is not None and np.all(np.linalg.eigvalsh(res.P) > 0)
    assert np.linalg.eigvalsh(G.T @ res.P @ G - res.P)[-1] < 0
    Pl = solve_discrete_lyapunov(G.T, np.eye(2))  # independent existence check
    assert np.all(np.linalg.eigvalsh(Pl) > 0)


def test_proven_random_ts_systems_decay_under_random_switching() -> None:
    rng = np.random.default_rng(2)
    n_proven = 0
    for _ in range(6):
        A, B = _random_close_ts(rng, 4, 0.05)
        K = rule_gains(A, B, rng.uniform(0.2, 0.7, (4, 2)))
        res = common_lyapunov(A, B, K)
        if not res.proven:
            continue
        n_proven += 1
        G = closed_loop_matrices(A, B, K)
        for _trial in range(20):  # Eq. 32 with arbitrary convex weights
            x = rng.normal(size=2)
            for _k in range(200):
                h = rng.dirichlet(np.ones(4))
                x = np.einsum("i,j,ijab,b->a", h, h, G, x)
            assert np.linalg.norm(x) < 1e-6
    assert n_proven >= 4


def test_switched_unstable_pair_is_not_proven() -> None:
    # A1, A2 are Schur but A1 A2 has spectral radius > 1: alternating between them diverges, so
    # no common quadratic Lyapunov function exists.
    A1 = np.array([[0.5, 2.0], [0.0, 0.5]])
    A2 = np.array([[0.5, 0.0], [2.0, 0.5]])
    assert np.abs(np.linalg.eigvals(A1 @ A2)).max() > 1
    A = np.stack([A1, A2])
    B = np.stack([np.array([[1.0], [0.0]])] * 2)
    K = np.zeros((2, 2))
    res = common_lyapunov(A, B, K)
    assert not res.proven
    rho, _ = lyapunov_decay_rate(A, B, K, tol=1e-2)
    assert rho > 1


def test_unstable_pair_radius_is_reported() -> None:
    # opposite-sign input gains (as in the article's model): cross terms explode
    A, B = _companion(np.array([1.5, 1.5]), np.array([-0.6, -0.6]), np.array([0.1, -0.1]))
    K = rule_gains(A, B, np.array([[0.5, 0.4], [0.5, 0.4]]))
    res = common_lyapunov(A, B, K)
    assert not res.proven
    assert res.max_pair_radius > 1 and res.diag_radius == pytest.approx(0.5)


def test_decay_rate_of_identical_loops_is_the_spectral_radius() -> None:
    A, B = _companion(np.full(2, 1.2), np.full(2, -0.5), np.full(2, 0.3))
    K = rule_gains(A, B, np.tile([0.5, 0.2], (2, 1)))
    rho, P = lyapunov_decay_rate(A, B, K, tol=1e-3)
    assert P is not None
    assert 0.5 - 1e-6 <= rho <= 0.5 + 2e-2  # distinct real poles: rho -> max |p| = 0.5


def test_pdc_synthesis_certifies_close_rules() -> None:
    rng = np.random.default_rng(4)
    A, B = _random_close_ts(rng, 4, 0.05)
    status, K = pdc_synthesis(A, B)
    assert K is not None, status
    assert common_lyapunov(A, B, K).proven


def test_pdc_synthesis_infeasible_on_article_theta_neg_rules() -> None:
    # Rules 1-4 of the article's model (published consequents, reconstructed signs): the
    # a1/a2 of rules 3-4 (|a| ~ 15) leave no common P for any PDC gains.
    a1 = np.array([1.3429, 2.2161, -14.9584, 14.4779])
    a2 = np.array([-0.3224, -1.2784, 15.6563, -14.9297])
    b = np.array([0.0930, 0.0605, 1.9878, 0.8762])
    A, B = _companion(a1, a2, b)
    status, K = pdc_synthesis(A, B)
    assert K is None and status.startswith("infeasible"), status


# ---------------------------------------------------------------------------- exact statements
def test_det_bound_excludes_any_lyapunov_matrix() -> None:
    """|det M| > 1 => no P > 0 with M^T P M <= P; the LMI search agrees (hand-worked example).

    Rules a1 = 1, a2 = -1.25, b = (1, -1), both placed with pole product q = 0.25:
    k2_j = (a2 + q) / b_j, y_ij = a2 - (b_i / b_j)(a2 + q) = -1.25 + (-1.25 + 0.25) = -2.25,
    det((G_12 + G_21)/2) = -(y_12 + y_21)/2 = 2.25.
    """
    from controllers.stability import closed_loop_matrices, common_lyapunov, symmetrised_det_range

    A = np.array([[[1.0, -1.25], [1.0, 0.0]], [[1.0, -1.25], [1.0, 0.0]]])
    B = np.array([[[1.0], [0.0]], [[-1.0], [0.0]]])
    q = 0.25
    K = np.array([[0.0, -1.25 + q], [0.0, 1.25 - q]])
    G = closed_loop_matrices(A, B, K)
    assert np.linalg.det(0.5 * (G[0, 1] + G[1, 0])) == pytest.approx(2.25)
    lo, hi = symmetrised_det_range(A, B, 0, 1, (q, q))
    assert lo == pytest.approx(2.25) and hi == pytest.approx(2.25)
    assert not common_lyapunov(A, B, K).proven


def test_no_common_lyapunov_pairs_of_the_article_model() -> None:
    """The article's model: 10 rule pairs are obstructed for ANY poles in the unit disc."""
    from controllers.stability import closed_loop_matrices, no_common_lyapunov_pairs

    m = TSModel.article()
    A, B, _ = m.local_models()
    obs = no_common_lyapunov_pairs(A, B)
    pairs = {(o.i + 1, o.j + 1) for o in obs}
    assert pairs == {(2, 3), (2, 5), (2, 7), (3, 4), (3, 6), (4, 5), (4, 6), (4, 7), (5, 6), (6, 7)}
    # independent check: random admissible poles (complex too), det of the actual matrices
    rng = np.random.default_rng(0)
    from controllers.ackermann import rule_gains

    for _ in range(50):
        rad, ang = rng.uniform(0, 0.999, 8), rng.uniform(0, np.pi, 8)
        P = np.stack([rad * np.exp(1j * ang), rad * np.exp(-1j * ang)], axis=1)
        real = rng.random(8) < 0.5
        P[real] = rng.uniform(-0.999, 0.999, (int(real.sum()), 2))
        G = closed_loop_matrices(A, B, rule_gains(A, B, P))
        for o in obs:
            assert abs(np.linalg.det(0.5 * (G[o.i, o.j] + G[o.j, o.i]))) > 1.0


def test_table8_q2_gains_unstable_on_the_linearised_ts_map() -> None:
    """Jacobian of the full TS map along the q12 ellipse at Ts = 0.02 s: radius about 1.054
    with Table 8 q2 gains, 0.96 with Table 6 (the issue's figures)."""
    from controllers.ackermann import rule_gains
    from controllers.stability import linearised_closed_loop
    from controllers.ts_inverse import TSMap
    from identification.reconstruction import load_printed
    from twin.references import EllipseReference

    m = TSModel.article()
    A, B, _ = m.local_models()
    poles = load_printed()["poles"]
    r = np.degrees(EllipseReference().joint(np.arange(629) * TS))[:, 1]
    tm = TSMap(m)
    rad = {}
    for key in ("table6", "table8_q2"):
        K = rule_gains(A, B, np.asarray(poles[key]))
        G = linearised_closed_loop(tm, K, r[1:], r[:-1], 0.0)
        rad[key] = np.abs(np.linalg.eigvals(G)).max(axis=-1)
    assert 1.04 < rad["table8_q2"].min() and rad["table8_q2"].max() < 1.07
    assert 0.95 < rad["table6"].min() and rad["table6"].max() < 0.97


def test_input_blend_removes_cross_terms_and_is_certified() -> None:
    """Input-normalised blend: A(h) - B(h) Sum h_j b_j K_j / Sum h_j b_j = Sum_j h_j G_jj; with
    shared poles all G_jj are one matrix, so one P certifies every premise."""
    from controllers.ackermann import rule_gains
    from controllers.stability import blended_closed_loop, closed_loop_matrices, lti_certificate

    m = TSModel.article()
    A, B, _ = m.local_models()
    K = rule_gains(A, B, np.tile([0.5, 0.7], (8, 1)))
    h = np.random.default_rng(1).dirichlet(np.ones(8), 20)
    G = closed_loop_matrices(A, B, K)
    Gb = blended_closed_loop(A, B, K, h, blend="input")
    expect = np.einsum("nj,jkl->nkl", h, G[np.arange(8), np.arange(8)])
    np.testing.assert_allclose(Gb, expect, atol=1e-9)
    P = lti_certificate(G[0, 0])
    for M in Gb:
        assert np.linalg.eigvalsh(M.T @ P @ M - P).max() < 0
    with pytest.raises(ValueError, match="Schur"):
        lti_certificate(np.array([[1.1, 0.0], [0.0, 0.2]]))


# ---------------------------------------------------------------------- region-restricted check
def test_region_lmi_diagonal_pair_rate_is_the_largest_entry() -> None:
    """diag(0.5, 0.8) and diag(0.7, 0.3): P = I gives rho = 0.8, and no P can do better than the
    largest spectral radius, so the answer is rho = 0.8 (closed form)."""
    from controllers.stability import common_lyapunov_region

    res = common_lyapunov_region([np.diag([0.5, 0.8]), np.diag([0.7, 0.3])], tol=1e-3)
    assert res.holds
    assert 0.8 - 1e-9 <= res.rho <= 0.8 + 2e-3
    assert res.margin == pytest.approx(1 - res.rho)


def test_region_lmi_finds_a_non_identity_P_with_the_closed_form_rate() -> None:
    """M_i = T D_i T^-1 (T not orthogonal): the spectral norms exceed 1, so P = I proves nothing,
    but P = T^-T T^-1 gives rho = max |d| = 0.9 exactly, which is also the lower bound."""
    from controllers.stability import common_lyapunov_region

    T = np.array([[1.0, 3.0], [0.0, 1.0]])
    Ti = np.linalg.inv(T)
    mats = [T @ np.diag(d) @ Ti for d in ([0.9, 0.2], [0.3, 0.6])]
    assert max(np.linalg.norm(M, 2) for M in mats) > 1.0
    res = common_lyapunov_region(mats, tol=1e-3)
    assert res.holds and 0.9 - 1e-9 <= res.rho <= 0.9 + 2e-3
    P = res.P
    for M in mats:  # independent re-check of the certificate
        assert np.linalg.eigvalsh(M.T @ P @ M - res.rho**2 * P).max() <= 1e-9


def test_region_lmi_refuses_a_pair_that_switches_unstably() -> None:
    """A1 = [[0.5, 2], [0, 0.5]], A2 = A1^T: each Schur (radius 0.5), but A1 A2 =
    [[4.25, 1], [1, 0.25]] has eigenvalue (4.5 + sqrt(20)) / 2 = 4.486 > 1; a common P with
    M^T P M <= P for both would make A1 A2 contract in P: none exists."""
    from controllers.stability import common_lyapunov_region

    A1 = np.array([[0.5, 2.0], [0.0, 0.5]])
    lam = np.abs(np.linalg.eigvals(A1 @ A1.T)).max()
    assert lam == pytest.approx((4.5 + np.sqrt(20.0)) / 2)
    res = common_lyapunov_region([A1, A1.T])
    assert not res.holds and res.P is None and res.rho == np.inf
    assert res.max_radius == pytest.approx(0.5)
    bad = common_lyapunov_region([np.diag([1.2, 0.1])])
    assert not bad.holds and "not Schur" in bad.status


def test_hull_reduction_keeps_the_cube_corners() -> None:
    """First rows: the 8 corners of a cube and 60 points inside; the hull's vertices are the
    corners, and the LMIs on them hold for every matrix (convexity of M -> M^T P M)."""
    from itertools import product

    from controllers.stability import common_lyapunov_region, hull_reduction

    rng = np.random.default_rng(3)
    corners = np.array(list(product([-0.2, 0.2], [-0.1, 0.1], [0.0, 0.3])))
    inner = corners.min(0) + (corners.max(0) - corners.min(0)) * rng.uniform(0.05, 0.95, (60, 3))
    rows = np.vstack([inner[:30], corners, inner[30:]])
    mats = np.zeros((rows.shape[0], 3, 3))
    mats[:, 0, :] = rows
    mats[:, 1, 0] = mats[:, 2, 1] = 1.0  # companion shift
    idx = hull_reduction(mats)
    np.testing.assert_array_equal(np.sort(idx), np.arange(30, 38))
    res = common_lyapunov_region(mats)
    assert res.holds and res.n_tested == 8
    for w in rng.dirichlet(np.ones(8), 50):  # convex combinations of the corners' loops
        M = np.einsum("i,ijk->jk", w, mats[30:38])
        assert np.linalg.eigvalsh(M.T @ res.P @ M - res.rho**2 * res.P).max() <= 1e-9


def test_frozen_inverse_loop_is_one_step_of_the_frozen_model() -> None:
    """Hand-built step: frozen TS model a(h), b(h), c(h); the inverse law's command u* solves
    a1 th + a2 th1 + b u* + c = r(k+1) + g x_a, the plant gets s u*; the error that results
    minus the exogenous part is M x_a."""
    from controllers.stability import frozen_loops_inverse
    from controllers.tracking_pdc import augmented_gains

    m = TSModel.article()
    coef = np.column_stack(
        [*m.local_models()[0][:, 0, :].T, m.local_models()[1][:, 0, 0], m.local_models()[2][:, 0]]
    )
    rng = np.random.default_rng(5)
    poles = rng.uniform(0.1, 0.9, (8, 3))
    K = augmented_gains(coef, poles)
    h = rng.dirichlet(np.ones(8))
    s = 1.3
    x = np.array([0.4, -0.2, 1.5])  # e, e1, z
    r, r1, rn = 40.0, 39.6, 40.3  # reference at k, k-1, k+1
    a1, a2, b, c = h @ coef
    g = np.zeros(3)
    for j in range(8):  # first row of A_a,j - B_a,j K_j
        g += h[j] * (np.array([coef[j, 0], coef[j, 1], 0.0]) - coef[j, 2] * K[j])
    th, th1 = r + x[0], r1 + x[1]
    u_star = (rn + g @ x - a1 * th - a2 * th1 - c) / b
    e_next = a1 * th + a2 * th1 + b * s * u_star + c - rn
    w = (1 - s) * (a1 * r + a2 * r1 + c - rn)  # exogenous part
    M = frozen_loops_inverse(coef, K, h[None], ff_scale=s)[0]
    assert M[0] @ x + w == pytest.approx(e_next, abs=1e-9)
    np.testing.assert_allclose(M[1:], [[1, 0, 0], [1, 0, 1]])
    # s = 1 with one pole set for all rules: every frozen loop has exactly the placed poles
    K1 = augmented_gains(coef, np.tile([0.3, 0.5, 0.7], (8, 1)))
    M1 = frozen_loops_inverse(coef, K1, rng.dirichlet(np.ones(8), 5), ff_scale=1.0)
    for Mi in M1:
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(Mi).real), [0.3, 0.5, 0.7], atol=1e-6)


def test_frozen_pid_loop_matches_the_pid_class_on_a_frozen_plant() -> None:
    """controllers.pid.PID (no feed-forward, no compensation) on the frozen linear plant
    th(k+1) = a1 th + a2 th1 + b u (deg, counts), reference 0: its error sequence is the
    matrix iteration of frozen_loops_pid from x(0) = [e0, e0, 0, 0]."""
    from controllers.pid import PID
    from controllers.stability import frozen_loops_pid

    coef = np.array([[1.6, -0.62, 0.05, 0.0]])
    kp, ki, kd, Ts = 300.0, 900.0, 4.0, 0.02
    pid = PID(Ts=Ts, kp=kp, ki=ki, kd=kd, n_joints=1)
    M = frozen_loops_pid(coef, np.ones((1, 1)), kp=kp, ki=ki, kd=kd, tf=pid.tf, Ts=Ts)[0]
    th = th1 = 0.7  # deg
    x = np.array([th, th, 0.0, 0.0])
    for _ in range(40):
        u = pid.compute(0.0, np.radians([th]), np.zeros(1))[0]
        th, th1 = 1.6 * th - 0.62 * th1 + 0.05 * u, th
        x = M @ x
        assert x[0] == pytest.approx(th, abs=1e-9)


def test_region_check_of_the_shipped_pdc_along_the_reference() -> None:
    """Shipped pdc, q1: premise points along the ellipse reference (PWM -40..40); one P for all
    frozen loops with rho < 1; then x(k+1) = M(k) x(k) under a random sequence of those loops
    contracts ||x||_P by rho per step (independent of the solver)."""
    from controllers.stability import common_lyapunov_region, premise_points
    from controllers.tracking_pdc import tuned_pdc
    from experiments.tuning.region import frozen_loops_of
    from twin.references import EllipseReference

    ref = EllipseReference()
    ctrl = tuned_pdc(Ts=TS, reference=ref)
    r = np.degrees(ref.joint(np.arange(629) * TS))[:, 0]
    Z = premise_points(r[1:], r[:-1], np.linspace(-40, 40, 628), n_grid=(5, 3, 5))
    mats, _ = frozen_loops_of(ctrl, 0, TSModel.article().firing(Z))
    res = common_lyapunov_region(mats)
    assert res.holds and res.max_radius <= res.rho < 1
    rng = np.random.default_rng(0)
    x = rng.normal(size=3)
    nP = lambda v: float(np.sqrt(v @ res.P @ v))  # noqa: E731
    for i in rng.integers(0, len(mats), 200):
        x_new = mats[i] @ x
        assert nP(x_new) <= res.rho * nP(x) * (1 + 1e-7)
        x = x_new


def test_frozen_region_certificate_holds_where_the_linearised_loop_is_unstable() -> None:
    """What the region check does NOT prove: along the q12 ellipse (u = 0) the Table 8 q2 gains'
    frozen Eq. 32 loops share one P (rho < 1), while the Jacobian of the full TS map there (the
    premise slopes included) has spectral radius > 1.04: the frozen check treats the premise as
    exogenous."""
    from controllers.stability import common_lyapunov_region, linearised_closed_loop, premise_points
    from controllers.tracking_pdc import former_article_pdc
    from controllers.ts_inverse import TSMap
    from experiments.tuning.region import frozen_loops_of
    from twin.references import EllipseReference

    ref = EllipseReference()
    ctrl = former_article_pdc(Ts=TS, reference=ref)  # Eq. 29, Table 6 / Table 8 q2 gains
    r = np.degrees(ref.joint(np.arange(629) * TS))[:, 1]
    Z = premise_points(r[1:], r[:-1], np.zeros(628), n_grid=(7, 3, 1))
    mats, _ = frozen_loops_of(ctrl, 1, TSModel.article().firing(Z))
    res = common_lyapunov_region(mats)
    assert res.holds and res.rho < 0.8
    G = linearised_closed_loop(TSMap(TSModel.article()), ctrl.K[1], r[1:], r[:-1], 0.0)
    assert np.abs(np.linalg.eigvals(G)).max(axis=-1).min() > 1.04
