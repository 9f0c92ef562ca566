"""Kinematics: FK/IK round trip, finite-difference Jacobian, MuJoCo agreement, loop closure."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.pid import JointPID
from twin.batch import BatchedPlant
from twin.kinematics import DEFAULT_GEOMETRY, UnreachableError, forward, inverse, jacobian
from twin.loop import run_closed_loop
from twin.references import EllipseReference


def _random_reachable(rng, n):
    r_min, r_max = DEFAULT_GEOMETRY.reachable_radii()
    r = rng.uniform(r_min, r_max, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    return r * np.cos(phi), r * np.sin(phi)


def test_fk_of_ik_is_identity_within_1e9_m():
    x, y = _random_reachable(np.random.default_rng(0), 5000)
    q = inverse(x, y)
    p = forward(q[:, 0], q[:, 1])
    assert np.max(np.abs(p - np.stack([x, y], axis=1))) < 1e-9


def test_ik_picks_the_article_branch():
    x, y = _random_reachable(np.random.default_rng(1), 1000)
    q = inverse(x, y)
    assert np.all(np.cos(q[:, 1] - q[:, 0]) >= DEFAULT_GEOMETRY.margin - 1e-12)


def test_fk_closed_form_at_zero_angles():
    # q1 = q12 = 0: l1 along +y, coupler along +x (Table 2)
    np.testing.assert_allclose(forward(0.0, 0.0), [DEFAULT_GEOMETRY.reach, DEFAULT_GEOMETRY.l1])


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (50, 2))
    h = 1e-6
    J = jacobian(q[:, 0], q[:, 1])
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = h
        fd = (forward(*(q + dq).T) - forward(*(q - dq).T)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, atol=1e-8)
    det = np.linalg.det(J)
    expected = -DEFAULT_GEOMETRY.l1 * DEFAULT_GEOMETRY.reach * np.cos(q[:, 1] - q[:, 0])
    np.testing.assert_allclose(det, expected, atol=1e-12)


@pytest.mark.parametrize("point", [(0.0, 0.0), (0.6, 0.1), (0.05, 0.05), (np.nan, 0.3)])
def test_unreachable_point_is_named(point):
    with pytest.raises(UnreachableError, match=r"not reachable: IK accepts .* <= \|p\| <="):
        inverse(*point)


@pytest.fixture(scope="module")
def ellipse_run():
    plant = BatchedPlant.from_scene("coupled")
    rec = run_closed_loop(
        plant, JointPID(Ts=0.05), EllipseReference(), duration=6.3, Ts=0.05, single=True
    )
    return rec


def test_mujoco_handle_equals_fk_along_driven_run(ellipse_run):
    q = ellipse_run["q"]
    p = forward(q[:, 0], q[:, 1])
    assert np.max(np.linalg.norm(p - ellipse_run["handle_xy"], axis=1)) < 1e-5


def test_loop_gap_stays_below_1e6_m(ellipse_run):
    assert np.max(ellipse_run["loop_gap"]) <= 1e-6


def test_loop_gap_under_full_scale_random_pwm_is_small():
    """A harsher run than any controller makes: full-scale random PWM, 50 ms segments."""
    plant = BatchedPlant.from_scene("coupled")
    rng = np.random.default_rng(3)
    gaps = []
    for _ in range(40):
        plant.apply(rng.uniform(-255, 255, 2))
        for _ in range(10):
            plant.advance(10)
            gaps.append(plant.loop_gap()[0])
    assert max(gaps) < 2e-5
