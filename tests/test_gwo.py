"""Grey Wolf Optimizer: sphere benchmark, schedule of a, determinism, bounds, errors."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.gwo import grey_wolf, sphere


def test_sphere_30d_reaches_1e_minus_20_for_most_seeds() -> None:
    # Mirjalili et al. 2014, F1: 30-D sphere on [-100, 100], 30 agents x 500 iterations
    # (reported mean 6.59e-28).
    costs = [
        grey_wolf(sphere, dim=30, lower=-100, upper=100, n_agents=30, n_iter=500, seed=s).cost
        for s in range(10)
    ]
    assert sum(c <= 1e-20 for c in costs) >= 8, costs


def test_a_decreases_linearly_from_two_towards_zero() -> None:
    T = 50
    res = grey_wolf(sphere, dim=3, lower=-1, upper=1, n_agents=5, n_iter=T, seed=0)
    assert res.a[0] == 2.0
    np.testing.assert_allclose(np.diff(res.a), -2.0 / T, rtol=0, atol=1e-14)
    assert res.a[-1] == pytest.approx(2.0 / T)


def test_history_is_non_increasing_and_counts_evaluations() -> None:
    calls = []

    def cost(X: np.ndarray) -> np.ndarray:
        calls.append(X.shape)
        return sphere(X - 0.3)

    res = grey_wolf(cost, dim=4, lower=-1, upper=1, n_agents=7, n_iter=20, seed=1)
    assert len(calls) == 20 and all(s == (7, 4) for s in calls)
    assert res.n_evals == 140
    assert np.all(np.diff(res.history) <= 0)
    assert res.history[-1] == res.cost == pytest.approx(sphere((res.x - 0.3)[None])[0])


def test_same_seed_same_result_and_different_seed_differs() -> None:
    kw = dict(dim=6, lower=0.04, upper=0.98, n_agents=8, n_iter=15)

    def cost(X: np.ndarray) -> np.ndarray:
        return np.sum(np.cos(7 * X) + X**2, axis=1)

    r1 = grey_wolf(cost, seed=42, **kw)
    r2 = grey_wolf(cost, seed=42, **kw)
    r3 = grey_wolf(cost, seed=43, **kw)
    np.testing.assert_array_equal(r1.x, r2.x)
    np.testing.assert_array_equal(r1.history, r2.history)
    assert not np.array_equal(r1.x, r3.x)


def test_positions_stay_within_bounds() -> None:
    lo, hi = np.array([0.04, -2.0]), np.array([0.98, -1.0])
    seen = []

    def cost(X: np.ndarray) -> np.ndarray:
        seen.append(X.copy())
        return -X[:, 0] + X[:, 1]  # optimum at a corner: pushes against the bounds

    res = grey_wolf(cost, dim=2, lower=lo, upper=hi, n_agents=6, n_iter=30, seed=5)
    allx = np.concatenate(seen)
    assert np.all(allx >= lo) and np.all(allx <= hi)
    np.testing.assert_allclose(res.x, [0.98, -2.0], atol=1e-6)


def test_non_finite_costs_are_ranked_last() -> None:
    def cost(X: np.ndarray) -> np.ndarray:
        f = sphere(X)
        f[X[:, 0] > 0] = np.nan
        return f

    res = grey_wolf(cost, dim=2, lower=-1, upper=1, n_agents=10, n_iter=30, seed=2)
    assert np.isfinite(res.cost) and res.x[0] <= 0


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(n_agents=2), "n_agents"),
        (dict(n_iter=0), "n_iter"),
        (dict(lower=1.0, upper=1.0), "upper bound"),
        (dict(dim=0), "dim"),
    ],
)
def test_bad_arguments_are_refused(kw: dict, match: str) -> None:
    args = dict(dim=2, lower=-1.0, upper=1.0, n_agents=5, n_iter=3, seed=0)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        grey_wolf(sphere, **args)


def test_cost_with_wrong_shape_is_refused() -> None:
    with pytest.raises(ValueError, match="cost returned shape"):
        grey_wolf(lambda X: np.zeros(2), dim=2, lower=-1, upper=1, n_agents=5, n_iter=3, seed=0)


# ---------------------------------------------------------------------------- leader rules
def test_elitist_rule_demotes_the_old_alpha() -> None:
    """Hand-worked: leaders (1.0, 2.0, 3.0), pack costs (0.5, 0.8) -> (0.5, 0.8, 1.0)."""
    from controllers.gwo import update_leaders_elitist

    lx = np.array([[1.0], [2.0], [3.0]])
    X = np.array([[10.0], [20.0]])
    x, f = update_leaders_elitist(lx, np.array([1.0, 2.0, 3.0]), X, np.array([0.5, 0.8]))
    np.testing.assert_array_equal(f, [0.5, 0.8, 1.0])
    np.testing.assert_array_equal(x[:, 0], [10.0, 20.0, 1.0])


def test_reference_rule_loses_the_old_alpha_and_keeps_beta_delta() -> None:
    """Mirjalili's GWO.m, by hand: leaders (1.0, 2.0, 3.0), pack (0.5, 0.8).

    wolf 0 (0.5): 0.5 < f_alpha -> alpha = wolf 0; not > f_alpha, so beta/delta untouched.
    wolf 1 (0.8): not < 0.5; 0.5 < 0.8 < 2.0 -> beta = wolf 1; delta: 0.8 > beta(0.8)? no.
    Result (0.5, 0.8, 3.0): the old alpha (1.0) is not demoted, delta stays 3.0.
    """
    from controllers.gwo import update_leaders_reference

    lx = np.array([[1.0], [2.0], [3.0]])
    X = np.array([[10.0], [20.0]])
    x, f = update_leaders_reference(lx, np.array([1.0, 2.0, 3.0]), X, np.array([0.5, 0.8]))
    np.testing.assert_array_equal(f, [0.5, 0.8, 3.0])
    np.testing.assert_array_equal(x[:, 0], [10.0, 20.0, 3.0])


def test_reference_rule_from_scratch_takes_pack_order() -> None:
    """Start (zeros, +inf): pack (3, 1, 2) -> alpha 1 (wolf 1), beta 3 (wolf 0), delta inf.

    wolf 0 (3): alpha = 3.  wolf 1 (1): alpha = 1 (3 is lost, not demoted).  wolf 2 (2):
    1 < 2 < inf -> beta = 2.  Delta never set: a wolf must exceed beta (2) to become delta.
    """
    from controllers.gwo import update_leaders_reference

    X = np.array([[3.0], [1.0], [2.0]])
    x, f = update_leaders_reference(np.zeros((3, 1)), np.full(3, np.inf), X, [3.0, 1.0, 2.0])
    np.testing.assert_array_equal(f, [1.0, 2.0, np.inf])
    np.testing.assert_array_equal(x[:, 0], [1.0, 2.0, 0.0])


@pytest.mark.parametrize("rule", ["elitist", "reference"])
def test_both_rules_solve_the_sphere_and_keep_alpha_monotone(rule: str) -> None:
    res = grey_wolf(
        sphere, dim=10, lower=-100, upper=100, n_agents=20, n_iter=300, seed=3, leaders=rule
    )
    assert res.cost < 1e-10
    assert np.all(np.diff(res.history) <= 0)


def test_rules_differ_and_unknown_rule_refused() -> None:
    kw = dict(dim=5, lower=-5, upper=5, n_agents=6, n_iter=30, seed=0)

    def rastrigin(X: np.ndarray) -> np.ndarray:
        return np.sum(X**2 - 10 * np.cos(2 * np.pi * X) + 10, axis=1)

    a = grey_wolf(rastrigin, leaders="elitist", **kw)
    b = grey_wolf(rastrigin, leaders="reference", **kw)
    assert not np.array_equal(a.history, b.history)
    with pytest.raises(ValueError, match="leaders"):
        grey_wolf(sphere, leaders="best", **kw)


# ---------------------------------------------------------------------------- warm start
def _rastrigin(X: np.ndarray) -> np.ndarray:
    return 10 * X.shape[1] + np.sum(X**2 - 10 * np.cos(2 * np.pi * X), axis=1)


def test_warm_start_never_ends_worse_than_its_start() -> None:
    """Elitist leaders keep the best position seen: starting a wolf at a point whose cost is
    known in closed form (Rastrigin at a lattice point x = 1: f = Σ x² = d), the run ends at or
    below it; cold runs of the same seeds on 12-D Rastrigin end above it."""
    kw = dict(dim=12, lower=-5.12, upper=5.12, n_agents=6, n_iter=4)
    start = np.zeros(12)
    start[0] = 1.0  # f = 1 (a local minimum next to the global one)
    for s in range(3):
        cold = grey_wolf(_rastrigin, seed=s, **kw)
        warm = grey_wolf(_rastrigin, seed=s, init=start, **kw)
        assert cold.cost > 1.0
        assert warm.cost <= 1.0
        assert warm.history[0] <= 1.0  # the start was evaluated in the first pack


def test_warm_start_fills_the_first_wolves_and_draws_the_rest_as_without_it() -> None:
    packs: list[np.ndarray] = []

    def cost(X: np.ndarray) -> np.ndarray:
        packs.append(X.copy())
        return sphere(X)

    grey_wolf(cost, dim=3, lower=-1, upper=1, n_agents=5, n_iter=1, seed=7)
    init = np.array([[0.1, 0.2, 0.3], [-0.5, 0.0, 0.5]])
    grey_wolf(cost, dim=3, lower=-1, upper=1, n_agents=5, n_iter=1, seed=7, init=init)
    cold, warm = packs
    np.testing.assert_array_equal(warm[:2], init)
    np.testing.assert_array_equal(warm[2:], cold[2:])


@pytest.mark.parametrize(
    "init, match",
    [
        (np.zeros((6, 2)), "1 <= k <= n_agents"),
        (np.zeros((1, 3)), r"shape \(k, 2\)"),
        (np.array([[0.0, 1.5]]), r"outside the box in dimension\(s\) \[1\]"),
        (np.array([[np.nan, 0.0]]), "outside the box"),
    ],
)
def test_a_warm_start_outside_the_pack_or_box_is_refused(init: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        grey_wolf(sphere, dim=2, lower=-1, upper=1, n_agents=5, n_iter=2, seed=0, init=init)
