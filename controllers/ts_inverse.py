"""The full TS map of the article's actuator model and its inverse for the command ``u``.

The TS model predicts ``θ(k+1) = f(θ(k), θ(k−1), u(k)) = Σ_i h_i(z) (a₁ᵢ θ(k) + a₂ᵢ θ(k−1) +
bᵢ u(k) + cᵢ)`` with the premise ``z = (θ(k), θ(k−1), u(k))``: the firing strengths depend on
``u`` too, so ``f`` is NOT affine in ``u`` and ``u = (y − Σ h (a₁θ + a₂θ₁ + c)) / Σ h b`` with
``h`` frozen is no inverse (on the article's model ``Σ h b`` changes sign between the θ-Neg and
θ-Pos rules).  :func:`invert_input` solves the 1-D equation

    f(θ, θ₁, u) = y*                     for u in [u_lo, u_hi] (default ±255 counts)

per joint and per tick, vectorised over any leading axes (twins of a batch, joints):

1. **Bracketing.** ``g(u) = f(θ, θ₁, u) − y*`` is evaluated on a uniform grid of ``n_grid``
   points over the bracket.  Every grid cell whose end values differ in sign (or touch zero)
   holds a root.  If several cells do, the one nearest ``u_hint`` (the previous tick's command:
   continuity of the command) is taken.
2. **Refinement.** Bisection inside the chosen cell (``n_bisect`` halvings), then Newton steps
   with the analytic derivative ``∂f/∂u`` (premise dependence included, :meth:`TSMap.dfdu`),
   each kept inside the current bracket.  ``g`` is smooth, so the result is the root to round-off
   (tested: the ``u`` that generated ``y*`` is recovered to 1e-9 counts where the root is unique).
3. **Fallback where the map is not invertible** (no sign change on the grid: ``y*`` is outside
   the range of ``f`` over the bracket, e.g. beyond what full PWM reaches, or ``f`` folds back
   where ``Σ h b`` changes sign): the ``u`` minimising ``|f − y*|`` on the bracket, found as the
   best grid point refined by golden-section search over its two neighbouring cells.  The result
   says where this happened (``invertible`` is False there).

Units: degrees and PWM counts, the model's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from identification.ts_model import TSModel

__all__ = ["InverseResult", "TSMap", "invert_input"]

_GOLDEN = 0.5 * (np.sqrt(5.0) - 1.0)


class TSMap:
    """The TS prediction ``f(θ, θ₁, u)`` of one model per joint, vectorised over leading axes.

    Parameters
    ----------
    models : TSModel or sequence of TSModel
        One model per joint (the last axis of every argument); all must have the inputs
        ``theta_k``, ``theta_km1``, ``u_k`` (any order), the same number of rules and of MFs.
    n_joints : int, optional
        Number of joints when one model is shared.
    """

    def __init__(self, models: TSModel | Sequence[TSModel], *, n_joints: int | None = None):
        ms = [models] if isinstance(models, TSModel) else list(models)
        if len(ms) == 1 and n_joints is not None:
            ms = ms * int(n_joints)
        if n_joints is not None and len(ms) != n_joints:
            raise ValueError(f"{len(ms)} TS models for {n_joints} joints")
        self.models = ms
        cen, sig, rules, coef = [], [], [], []
        for m in ms:
            A, B, c = m.local_models()  # raises unless inputs are theta_k, theta_km1, u_k
            names = m.input_names
            order = [
                names.index(f"{m.output_signal}_k"),
                names.index(f"{m.output_signal}_km1"),
                names.index(f"{m.input_signal}_k"),
            ]
            cen.append(m.centers[order])
            sig.append(m.sigmas[order])
            rules.append(m.rules[:, order])
            coef.append(np.stack([A[:, 0, 0], A[:, 0, 1], B[:, 0, 0], c[:, 0]], axis=-1))
        shapes = {(c.shape, r.shape) for c, r in zip(cen, rules, strict=True)}
        if len(shapes) != 1:
            raise ValueError("the joints' TS models must have the same rule and MF structure")
        if any(np.isnan(c).any() for c in cen):
            raise ValueError("TSMap needs models without ragged MF counts")
        self.centers = np.stack(cen)  # (nj, 3, m)
        self.inv_var = 1.0 / np.stack(sig) ** 2  # (nj, 3, m)
        self.rules = np.stack(rules)  # (nj, r, 3)
        self.coef = np.stack(coef)  # (nj, r, 4): a1, a2, b, c
        self.n_joints = len(ms)
        self.n_rules = int(self.rules.shape[1])
        # per rule: centre and 1/sigma^2 of its MF on each premise variable, (nj, r)
        j = np.arange(self.n_joints)[:, None]
        self._rc = [self.centers[j, v, self.rules[:, :, v]] for v in range(3)]
        self._rw = [self.inv_var[j, v, self.rules[:, :, v]] for v in range(3)]

    # ------------------------------------------------------------------ evaluation
    def _logw(self, theta, theta1, u):
        """Unnormalised log firing ``(..., nj, r)``; arguments broadcast to ``(..., nj)``."""
        out = 0.0
        for v, x in enumerate((theta, theta1, u)):
            d = np.asarray(x, dtype=float)[..., None] - self._rc[v]
            out = out - 0.5 * d * d * self._rw[v]
        return out

    def firing(self, theta: ArrayLike, theta1: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """Normalised firing ``h`` (Eq. 30), shape ``(..., nj, r)``; inputs in deg and counts."""
        lw = self._logw(theta, theta1, u)
        w = np.exp(lw - lw.max(axis=-1, keepdims=True))
        return w / w.sum(axis=-1, keepdims=True)

    def rule_outputs(self, theta, theta1, u) -> NDArray[np.float64]:
        """Consequent of every rule ``a₁θ + a₂θ₁ + bu + c``, shape ``(..., nj, r)``."""
        a1, a2, b, c = (self.coef[..., i] for i in range(4))
        t, t1, uu = (np.asarray(x, dtype=float)[..., None] for x in (theta, theta1, u))
        return a1 * t + a2 * t1 + b * uu + c

    def __call__(self, theta: ArrayLike, theta1: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``f(θ, θ₁, u)`` in deg, shape of the broadcast arguments ``(..., nj)``."""
        return np.sum(self.firing(theta, theta1, u) * self.rule_outputs(theta, theta1, u), -1)

    def dfdu(self, theta: ArrayLike, theta1: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """``∂f/∂u`` (deg per count) with the premise's dependence on ``u``.

        ``∂f/∂u = Σ hᵢ bᵢ + Σ hᵢ (yᵢ − f) ∂log wᵢ/∂u``, ``∂log wᵢ/∂u = −(u − c_{u,i}) / σ²_{u,i}``.
        """
        h = self.firing(theta, theta1, u)
        y = self.rule_outputs(theta, theta1, u)
        f = np.sum(h * y, -1, keepdims=True)
        dlw = -(np.asarray(u, dtype=float)[..., None] - self._rc[2]) * self._rw[2]
        return np.sum(h * self.coef[..., 2], -1) + np.sum(h * (y - f) * dlw, -1)

    def blended(self, theta, theta1, u):
        """Blended coefficients ``Σ h (a₁, a₂, b, c)``, shape ``(..., nj, 4)`` (premise at u)."""
        h = self.firing(theta, theta1, u)
        return np.einsum("...r,...rk->...k", h, np.broadcast_to(self.coef, (*h.shape, 4)))


@dataclass(frozen=True)
class InverseResult:
    """Outcome of :func:`invert_input` (arrays of the broadcast shape ``(..., nj)``).

    Attributes
    ----------
    u : ndarray
        The command (counts) in the bracket.
    invertible : ndarray of bool
        True where a root of ``f = y*`` was found (``u`` solves it to round-off); False where the
        fallback (``u`` minimising ``|f − y*|`` on the bracket) was used.
    residual : ndarray
        ``f(θ, θ₁, u) − y*`` (deg).
    """

    u: NDArray[np.float64]
    invertible: NDArray[np.bool_]
    residual: NDArray[np.float64]


def invert_input(
    tsmap: TSMap,
    theta: ArrayLike,
    theta1: ArrayLike,
    target: ArrayLike,
    *,
    u_hint: ArrayLike = 0.0,
    lower: float = -255.0,
    upper: float = 255.0,
    n_grid: int = 33,
    n_bisect: int = 16,
    n_newton: int = 4,
    n_golden: int = 40,
) -> InverseResult:
    """Solve ``f(θ, θ₁, u) = target`` for ``u`` in ``[lower, upper]`` (module docstring).

    Parameters
    ----------
    tsmap : TSMap
    theta, theta1, target : array_like, broadcast to ``(..., nj)``
        ``θ(k)``, ``θ(k−1)`` and the wanted ``θ(k+1)`` (deg).
    u_hint : array_like
        Where several roots exist, the one nearest this (the previous command) is taken.
    lower, upper : float
        Bracket (counts), ``lower < upper``.
    n_grid, n_bisect, n_newton, n_golden : int
        Grid size, bisection halvings, Newton steps and golden-section steps.

    Returns
    -------
    InverseResult
    """
    if not (np.isfinite(lower) and np.isfinite(upper) and lower < upper):
        raise ValueError(f"bracket must be finite with lower < upper, got [{lower}, {upper}]")
    if n_grid < 2:
        raise ValueError(f"n_grid must be >= 2, got {n_grid}")
    th, th1, y = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (theta, theta1, target)))
    shape = np.broadcast_shapes(th.shape, (tsmap.n_joints,))
    th, th1, y = (np.broadcast_to(x, shape) for x in (th, th1, y))
    hint = np.broadcast_to(np.asarray(u_hint, dtype=float), shape)
    grid = np.linspace(lower, upper, n_grid)
    # g on the grid: (..., nj, G) -> evaluate with the grid as a leading axis
    gv = tsmap(th[None], th1[None], grid.reshape((-1,) + (1,) * len(shape))) - y[None]
    gv = np.moveaxis(gv, 0, -1)  # (..., nj, G)
    sc = (gv[..., :-1] * gv[..., 1:]) <= 0.0
    mid = 0.5 * (grid[:-1] + grid[1:])
    dist = np.where(sc, np.abs(mid - hint[..., None]), np.inf)
    cell = np.argmin(dist, axis=-1)
    has_root = np.isfinite(np.take_along_axis(dist, cell[..., None], -1)[..., 0])
    lo = grid[cell]
    hi = grid[cell + 1]
    glo = np.take_along_axis(gv, cell[..., None], -1)[..., 0]
    # --- bisection keeping the sign change
    for _ in range(n_bisect):
        m = 0.5 * (lo + hi)
        gm = tsmap(th, th1, m) - y
        left = glo * gm <= 0.0
        hi = np.where(left, m, hi)
        lo = np.where(left, lo, m)
        glo = np.where(left, glo, gm)
    u = 0.5 * (lo + hi)
    # --- Newton, safeguarded in [lo, hi]
    for _ in range(n_newton):
        g = tsmap(th, th1, u) - y
        d = tsmap.dfdu(th, th1, u)
        with np.errstate(divide="ignore", invalid="ignore"):
            un = u - g / d
        ok = np.isfinite(un) & (un >= lo) & (un <= hi)
        u = np.where(ok, un, u)
    # --- fallback: minimise |g| near the best grid point (golden section)
    if not np.all(has_root):
        best = np.argmin(np.abs(gv), axis=-1)
        a = grid[np.maximum(best - 1, 0)]
        b = grid[np.minimum(best + 1, n_grid - 1)]
        for _ in range(n_golden):  # plain golden-section bracketing, both points re-evaluated
            c = b - _GOLDEN * (b - a)
            d = a + _GOLDEN * (b - a)
            left = np.abs(tsmap(th, th1, c) - y) < np.abs(tsmap(th, th1, d) - y)
            b = np.where(left, d, b)
            a = np.where(left, a, c)
        u_fb = 0.5 * (a + b)
        gb = np.abs(np.take_along_axis(gv, best[..., None], -1)[..., 0])
        better = np.abs(tsmap(th, th1, u_fb) - y) <= gb
        u_fb = np.where(better, u_fb, grid[best])
        u = np.where(has_root, u, u_fb)
    return InverseResult(u=u, invertible=has_root, residual=tsmap(th, th1, u) - y)
