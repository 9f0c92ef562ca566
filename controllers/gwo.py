"""The classical Grey Wolf Optimizer (Mirjalili, Mirjalili & Lewis, Adv. Eng. Softw. 69, 2014).

The pack of ``S`` wolves is a ``(S, d)`` array and the cost is vectorised over it: one call of
``cost(X)`` evaluates the whole pack (a compiled kernel, a process pool, or a plain loop).

Each iteration ``l = 0 … T−1``:

1. evaluate the pack, update the three leaders α, β, δ by one of two rules (``leaders=``):

   * ``"elitist"`` (default, this project's rule): the best three of the previous leaders and the
     current pack together (stable sort, so a previous leader wins ties); a new best demotes the
     old α to β (and β to δ).  The best cost never increases and β, δ are the 2nd and 3rd best
     positions seen so far.
   * ``"reference"``: the rule of the authors' reference code (Mirjalili's ``GWO.m``): the
     scores start at +inf once, then every wolf of the pack, in order, is compared with the
     current leaders: ``f < f_α`` → α = wolf; else-if ``f_α < f < f_β`` → β = wolf; else-if
     ``f_β < f < f_δ`` → δ = wolf (written as three independent ``if`` statements whose
     conditions exclude each other).  A new α does NOT demote the old α to β: the old α is
     simply lost, and β, δ only change when a wolf beats them directly.  Leaders persist across
     iterations (the scores are not reset), so the α cost never increases either, but β and δ
     may be worse than positions already seen.  Leader positions start at zeros, as in the
     MATLAB code (they are replaced by the first finite costs).

2. ``a = 2 − 2 l / T`` (linear from 2 towards 0);
3. for every wolf, every dimension and each leader L ∈ {α, β, δ}:
   ``A = 2 a r₁ − a``, ``C = 2 r₂`` (r₁, r₂ ~ U[0, 1)), ``D = |C·X_L − X|``, ``X_L' = X_L − A·D``;
   the new position is ``(X_α' + X_β' + X_δ') / 3``, clipped to the bounds.

``T`` iterations therefore evaluate the cost ``S·T`` times (the initial pack included, the last
moved pack not evaluated), as in the authors' MATLAB code.  All random numbers come from one
``numpy.random.Generator`` seeded by ``seed``, drawn in a fixed order, so a seed fixes the result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm import tqdm

__all__ = [
    "LEADER_RULES",
    "GWOResult",
    "grey_wolf",
    "sphere",
    "update_leaders_elitist",
    "update_leaders_reference",
]

#: Leader update rules of :func:`grey_wolf`.
LEADER_RULES: tuple[str, ...] = ("elitist", "reference")

CostFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True, kw_only=True)
class GWOResult:
    """Outcome of one GWO run.

    Attributes
    ----------
    x : ndarray, shape (d,)
        Best position found (the α wolf).
    cost : float
        Its cost.
    history : ndarray, shape (T,)
        Best cost after the evaluation of iteration ``l`` (non-increasing).
    a : ndarray, shape (T,)
        The control parameter ``a`` used for the move of iteration ``l``.
    leaders : ndarray, shape (3, d)
        Final α, β, δ positions.
    n_evals : int
        Number of cost evaluations (``S·T``).
    seed : int
        The seed that reproduces the run.
    """

    x: NDArray[np.float64]
    cost: float
    history: NDArray[np.float64]
    a: NDArray[np.float64]
    leaders: NDArray[np.float64]
    n_evals: int
    seed: int


def sphere(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sphere benchmark ``f(x) = Σ xᵢ²`` (Mirjalili et al. F1), vectorised over rows."""
    X = np.asarray(X, dtype=float)
    return np.einsum("ij,ij->i", X, X)


def update_leaders_elitist(
    lead_x: NDArray[np.float64], lead_f: NDArray[np.float64], X: NDArray[np.float64], f: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """This project's rule: the best three of (previous leaders ∪ pack), old ones first on ties.

    ``lead_x`` may have 0 rows (first iteration).  Returns ``(leaders (3, d), costs (3,))``.
    """
    pool_x = np.vstack([lead_x, X])
    pool_f = np.concatenate([np.asarray(lead_f, dtype=float), np.asarray(f, dtype=float)])
    order = np.argsort(pool_f, kind="stable")[:3]
    return pool_x[order].copy(), pool_f[order].copy()


def update_leaders_reference(
    lead_x: NDArray[np.float64], lead_f: NDArray[np.float64], X: NDArray[np.float64], f: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The authors' reference-code rule (``GWO.m``): wolves in order, no demotion (module doc).

    ``lead_x`` (3, d) and ``lead_f`` (3,) are α, β, δ (start: zeros and +inf).
    """
    lx = np.array(lead_x, dtype=float, copy=True)
    lf = np.array(lead_f, dtype=float, copy=True)
    for x, fi in zip(X, np.asarray(f, dtype=float), strict=True):
        if fi < lf[0]:
            lf[0], lx[0] = fi, x
        if lf[0] < fi < lf[1]:
            lf[1], lx[1] = fi, x
        if lf[0] < fi and lf[1] < fi < lf[2]:
            lf[2], lx[2] = fi, x
    return lx, lf


def _bounds(lower: ArrayLike, upper: ArrayLike, dim: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.broadcast_to(np.asarray(lower, dtype=float), (dim,)).copy()
    hi = np.broadcast_to(np.asarray(upper, dtype=float), (dim,)).copy()
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("bounds must be finite")
    if np.any(hi <= lo):
        raise ValueError(f"every upper bound must exceed its lower bound; got {lo} and {hi}")
    return lo, hi


def grey_wolf(
    cost: CostFn,
    *,
    dim: int,
    lower: ArrayLike,
    upper: ArrayLike,
    n_agents: int,
    n_iter: int,
    seed: int,
    progress: bool = False,
    desc: str = "GWO",
    leaders: str = "elitist",
    init: ArrayLike | None = None,
) -> GWOResult:
    """Minimise ``cost`` over a box with the classical Grey Wolf Optimizer.

    Parameters
    ----------
    cost : callable
        ``cost(X) -> f`` with ``X`` of shape (S, d) and ``f`` of shape (S,); non-finite costs are
        treated as +inf.
    dim : int
        Dimension ``d`` of the search space.
    lower, upper : array_like
        Box bounds, scalars or shape (d,).
    n_agents : int
        Pack size ``S`` (>= 3: α, β and δ must exist).
    n_iter : int
        Number of iterations ``T`` (>= 1).
    seed : int
        Seed of the random generator.
    progress : bool
        Show a tqdm progress bar.
    desc : str
        Label of the progress bar.
    leaders : {"elitist", "reference"}
        Leader update rule (module docstring): this project's elitist best-three, or the
        authors' reference code.
    init : array_like, shape (k, d) or (d,), optional
        A warm start: the first ``k <= n_agents`` wolves of the initial pack (inside the box; the
        other wolves drawn uniformly as without it).  The random numbers are drawn in the same
        order either way, so ``init=None`` reproduces the classical run bit for bit.  With the
        elitist rule the result's cost is at most the best cost of ``init``.

    Returns
    -------
    GWOResult
    """
    if int(dim) != dim or dim < 1:
        raise ValueError(f"dim must be a positive integer, got {dim!r}")
    if int(n_agents) != n_agents or n_agents < 3:
        raise ValueError(f"n_agents must be an integer >= 3 (alpha, beta, delta), got {n_agents!r}")
    if int(n_iter) != n_iter or n_iter < 1:
        raise ValueError(f"n_iter must be a positive integer, got {n_iter!r}")
    if leaders not in LEADER_RULES:
        raise ValueError(f"unknown leaders rule {leaders!r}; valid: {LEADER_RULES}")
    dim, n_agents, n_iter = int(dim), int(n_agents), int(n_iter)
    lo, hi = _bounds(lower, upper, dim)
    rng = np.random.default_rng(seed)
    X = lo + (hi - lo) * rng.random((n_agents, dim))
    if init is not None:
        X0 = np.atleast_2d(np.asarray(init, dtype=float))
        if X0.ndim != 2 or X0.shape[1] != dim or not 1 <= X0.shape[0] <= n_agents:
            raise ValueError(
                f"init must have shape (k, {dim}) with 1 <= k <= n_agents = {n_agents}, "
                f"got {np.shape(init)}"
            )
        if not np.all(np.isfinite(X0)) or np.any(X0 < lo) or np.any(X0 > hi):
            bad = sorted({int(j) for j in np.nonzero(~((X0 >= lo) & (X0 <= hi)))[1]})
            raise ValueError(f"init lies outside the box in dimension(s) {bad}")
        X[: X0.shape[0]] = X0

    if leaders == "elitist":
        lead_x = np.empty((0, dim))
        lead_f = np.empty(0)
    else:
        lead_x = np.zeros((3, dim))
        lead_f = np.full(3, np.inf)
    history = np.empty(n_iter)
    a_hist = np.empty(n_iter)

    bar = None
    if progress:
        bar = tqdm(total=n_iter, desc=desc, leave=False)
    try:
        for it in range(n_iter):
            f = np.asarray(cost(X), dtype=float).reshape(-1)
            if f.shape != (n_agents,):
                raise ValueError(f"cost returned shape {f.shape}, expected ({n_agents},)")
            f = np.where(np.isfinite(f), f, np.inf)
            if leaders == "elitist":
                lead_x, lead_f = update_leaders_elitist(lead_x, lead_f, X, f)
            else:
                lead_x, lead_f = update_leaders_reference(lead_x, lead_f, X, f)
            history[it] = lead_f[0]

            a = 2.0 - it * (2.0 / n_iter)
            a_hist[it] = a
            r1 = rng.random((3, n_agents, dim))
            r2 = rng.random((3, n_agents, dim))
            A = 2.0 * a * r1 - a
            C = 2.0 * r2
            L = lead_x[:, None, :]
            D = np.abs(C * L - X[None])
            X = np.clip((L - A * D).mean(axis=0), lo, hi)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(best=f"{lead_f[0]:.5g}")
    finally:
        if bar is not None:
            bar.close()

    return GWOResult(
        x=lead_x[0].copy(),
        cost=float(lead_f[0]),
        history=history,
        a=a_hist,
        leaders=lead_x.copy(),
        n_evals=n_agents * n_iter,
        seed=int(seed),
    )
