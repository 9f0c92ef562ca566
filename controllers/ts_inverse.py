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
2. **Refinement.** Safeguarded Newton inside the chosen cell, from its midpoint, with the
   analytic derivative ``∂f/∂u`` (premise dependence included, :meth:`TSMap.dfdu`): the cell is
   shrunk to the sub-bracket that keeps the sign change at every iterate, and a Newton step that
   leaves it is replaced by its midpoint (bisection).  It stops when a step is below
   ``1e-13 (1 + |u|)`` counts, the bracket is that narrow, ``g = 0``, or a small Newton step no
   longer decreases ``|g|`` (round-off level; the better iterate is kept).  ``g`` is smooth, so
   the result is the root to round-off (tested: the ``u`` that generated ``y*`` is recovered to
   1e-9 counts where the root is unique), in about four Newton steps on the article's model.
3. **Fallback where the map is not invertible** (no sign change on the grid: ``y*`` is outside
   the range of ``f`` over the bracket, e.g. beyond what full PWM reaches, or ``f`` folds back
   where ``Σ h b`` changes sign): the ``u`` minimising ``|f − y*|`` on the bracket, found as the
   best grid point refined by golden-section search over its two neighbouring cells.  The result
   says where this happened (``invertible`` is False there).

Implementation: one compiled (numba) pass per element, so each twin and joint stops as soon as
it is done and a twin without a root costs only its own fallback.  The grid of step 1 is evaluated
LAZILY, outward from the cell nearest ``u_hint`` in the order of the cells' distance to it (ties:
the lower cell first, as ``argmin`` picks them): the first cell with a sign change met that way is
exactly the cell step 1 chooses, usually after two to four evaluations of ``f`` instead of
``n_grid``; only an element without a root evaluates the whole grid (its fallback starts from the
best grid point).  The whole-grid numpy reference (16 bisections then 4 Newton steps over all
elements, ``tests/pdc_reference.py``) gives the same root to 1e-9 counts where invertible and the
same fallback residual to 1e-9 deg (tested on random states) with about 55 evaluations of ``f``
per element and tick, against about nine here.  ``θ``/``θ₁`` enter every rule's firing
through a factor computed once per element; each evaluation of ``f`` at a new ``u`` costs one
exponential per MF of ``u`` and a few flops per rule.

Units: degrees and PWM counts, the model's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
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
        self.coef = np.ascontiguousarray(self.coef)
        #: what the compiled kernels take: MF centres and 1/σ² (nj, 3, m), rules (nj, r, 3) as
        #: MF indices, coefficients (nj, r, 4)
        self.kernel_arrays = (
            np.ascontiguousarray(self.centers, dtype=float),
            np.ascontiguousarray(self.inv_var, dtype=float),
            np.ascontiguousarray(self.rules, dtype=np.int64),
            self.coef,
        )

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
    n_grid, n_golden : int
        Grid size and golden-section steps of the fallback.

    Returns
    -------
    InverseResult
    """
    if not (np.isfinite(lower) and np.isfinite(upper) and lower < upper):
        raise ValueError(f"bracket must be finite with lower < upper, got [{lower}, {upper}]")
    if n_grid < 2:
        raise ValueError(f"n_grid must be >= 2, got {n_grid}")
    th, th1, y, hint = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (theta, theta1, target, u_hint))
    )
    shape = np.broadcast_shapes(th.shape, (tsmap.n_joints,))
    flat = [np.ascontiguousarray(np.broadcast_to(x, shape)).reshape(-1) for x in (th, th1, y, hint)]
    n = flat[0].size
    u = np.empty(n)
    res = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    grid = np.linspace(lower, upper, n_grid)
    # numba: a Dispatcher's __call__ is typed without the kernel's arguments
    _invert_all(*tsmap.kernel_arrays, *flat, grid, int(n_golden), u, ok, res)  # type: ignore[call-arg]
    return InverseResult(
        u=u.reshape(shape), invertible=ok.reshape(shape), residual=res.reshape(shape)
    )


# ---------------------------------------------------------------------------- compiled kernels
# One element = one (twin, joint) pair.  A rule's firing is the product of its memberships, so
# exp(log w_r) = exp(A_r) exp(B_m(u)) with A_r the (θ, θ₁) part (once per element) and B_m the
# u-membership m of the rule: an evaluation of f at a new u costs one exp per u-MF (2 on the
# article's model), each factor scaled by its own maximum (no overflow); should the product
# underflow everywhere (a sparse rule base far from every centre) the firing is recomputed in the
# log domain as TSMap does.


@numba.njit(cache=True, inline="always")
def prepare(cen, ivar, rules, coef, j, th, th1, EA, Y0):  # pragma: no cover - compiled
    """Fill the u-independent parts of joint ``j``'s rules at ``(θ, θ₁)``: ``EA[r] = exp(A_r −
    max A)`` and ``Y0[r] = a₁θ + a₂θ₁``."""
    m = -np.inf
    for r in range(EA.shape[0]):
        d0 = th - cen[j, 0, rules[j, r, 0]]
        d1 = th1 - cen[j, 1, rules[j, r, 1]]
        EA[r] = (0.0 - 0.5 * d0 * d0 * ivar[j, 0, rules[j, r, 0]]) - (
            0.5 * d1 * d1 * ivar[j, 1, rules[j, r, 1]]
        )
        if EA[r] > m:
            m = EA[r]
        Y0[r] = coef[j, r, 0] * th + coef[j, r, 1] * th1
    for r in range(EA.shape[0]):
        EA[r] = math.exp(EA[r] - m)


@numba.njit(cache=True, inline="always")
def firing(cen, ivar, rules, j, EA, u, h, eu):  # pragma: no cover - compiled
    """Normalised firing ``h`` at the command ``u`` (``eu``: scratch of the u-MF count)."""
    m = -np.inf
    for k in range(eu.shape[0]):
        d = u - cen[j, 2, k]
        eu[k] = -0.5 * d * d * ivar[j, 2, k]
        if eu[k] > m:
            m = eu[k]
    for k in range(eu.shape[0]):
        eu[k] = math.exp(eu[k] - m)
    s = 0.0
    for r in range(h.shape[0]):
        h[r] = EA[r] * eu[rules[j, r, 2]]
        s += h[r]
    if not s > 0.0:  # every product underflowed: log domain (EA holds exp(A - max A))
        mm = -np.inf
        for r in range(h.shape[0]):
            d = u - cen[j, 2, rules[j, r, 2]]
            h[r] = math.log(EA[r]) - 0.5 * d * d * ivar[j, 2, rules[j, r, 2]]
            if h[r] > mm:
                mm = h[r]
        s = 0.0
        for r in range(h.shape[0]):
            h[r] = math.exp(h[r] - mm)
            s += h[r]
    for r in range(h.shape[0]):
        h[r] /= s


@numba.njit(cache=True, inline="always")
def fval(cen, ivar, rules, coef, j, EA, Y0, u, h, eu):  # pragma: no cover - compiled
    """``f(θ, θ₁, u)`` (deg); leaves the firing at ``u`` in ``h``."""
    firing(cen, ivar, rules, j, EA, u, h, eu)
    f = 0.0
    for r in range(h.shape[0]):
        f += h[r] * ((Y0[r] + coef[j, r, 2] * u) + coef[j, r, 3])
    return f


@numba.njit(cache=True, inline="always")
def fval_dfdu(cen, ivar, rules, coef, j, EA, Y0, u, h, eu):  # pragma: no cover - compiled
    """``(f, ∂f/∂u)`` at ``u``: ``∂f/∂u = Σ hᵢ bᵢ + Σ hᵢ (yᵢ − f) ∂log wᵢ/∂u`` (TSMap.dfdu)."""
    f = fval(cen, ivar, rules, coef, j, EA, Y0, u, h, eu)
    d = 0.0
    for r in range(h.shape[0]):
        k = rules[j, r, 2]
        y = (Y0[r] + coef[j, r, 2] * u) + coef[j, r, 3]
        d += h[r] * coef[j, r, 2] + h[r] * (y - f) * (-(u - cen[j, 2, k]) * ivar[j, 2, k])
    return f, d


@numba.njit(cache=True)
def invert_one(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, hint, grid, gv, n_golden):
    """One element of :func:`invert_input`: ``(u, invertible, residual)``.

    The cell: the module docstring's step 1, evaluated lazily outward from the hint.  The root:
    safeguarded Newton inside the cell (a Newton step that leaves the shrinking bracket is
    replaced by bisection), until the step is below ``1e-13 (1 + |u|)`` counts or ``|f − y*|``
    stops decreasing (round-off level).  ``gv``: scratch of the grid's size.
    """  # pragma: no cover - compiled
    G = grid.shape[0]
    for g in range(G):
        gv[g] = np.nan
    cell = -1
    if math.isfinite(hint):  # a NaN hint: no cell, as argmin over NaN distances gives
        cell = _find_cell(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, hint, grid, gv)
    if cell >= 0:
        u = _root_in_cell(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, grid, gv, cell)
        return u, True, fval(cen, ivar, rules, coef, j, EA, Y0, u, h, eu) - y
    u = _golden_fallback(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, grid, gv, n_golden)
    return u, False, fval(cen, ivar, rules, coef, j, EA, Y0, u, h, eu) - y


@numba.njit(cache=True)
def _find_cell(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, hint, grid, gv):
    """The grid cell (index of its left node) where ``f - y*`` changes sign, searched outward
    from the cell nearest the hint (counts), nearer side first; -1 when none.  ``gv`` caches
    ``f - y*`` at the nodes evaluated."""  # pragma: no cover - compiled
    nc = grid.shape[0] - 1
    i0 = 0
    best = np.inf
    for i in range(nc):
        dd = abs(0.5 * (grid[i] + grid[i + 1]) - hint)
        if dd < best:
            best = dd
            i0 = i
    left = i0 - 1
    right = i0 + 1
    i = i0
    while True:
        if math.isnan(gv[i]):
            gv[i] = fval(cen, ivar, rules, coef, j, EA, Y0, grid[i], h, eu) - y
        if math.isnan(gv[i + 1]):
            gv[i + 1] = fval(cen, ivar, rules, coef, j, EA, Y0, grid[i + 1], h, eu) - y
        if gv[i] * gv[i + 1] <= 0.0:
            return i
        if left < 0 and right >= nc:
            return -1
        if left < 0:
            i = right
            right += 1
        elif right >= nc:
            i = left
            left -= 1
        else:
            dl = abs(0.5 * (grid[left] + grid[left + 1]) - hint)
            dr = abs(0.5 * (grid[right] + grid[right + 1]) - hint)
            if dl <= dr:
                i = left
                left -= 1
            else:
                i = right
                right += 1


@numba.njit(cache=True)
def _root_in_cell(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, grid, gv, cell):
    """The root of ``f - y*`` in a sign-changing cell, counts: safeguarded Newton (bisection
    when a step leaves the shrinking bracket) from the cell's middle."""  # pragma: no cover
    lo = grid[cell]
    hi = grid[cell + 1]
    glo = gv[cell]
    if glo == 0.0:
        return lo
    if gv[cell + 1] == 0.0:
        return hi
    u = 0.5 * (lo + hi)
    g_prev = np.inf
    u_prev = u
    small = False  # the last step was a Newton step below 1e-9 (1 + |u|) counts
    for _ in range(200):
        g, d = fval_dfdu(cen, ivar, rules, coef, j, EA, Y0, u, h, eu)
        g -= y
        if g == 0.0:
            break
        if small and abs(g) >= g_prev:  # round-off level: keep the better previous u
            u = u_prev
            break
        g_prev = abs(g)
        u_prev = u
        if glo * g < 0.0:
            hi = u
        else:
            lo = u
            glo = g
        un = u - g / d if d != 0.0 else np.nan
        small = abs(un - u) <= 1e-9 * (1.0 + abs(u))
        if not (math.isfinite(un) and un >= lo and un <= hi):
            un = 0.5 * (lo + hi)
            small = False
        done = abs(un - u) <= 1e-13 * (1.0 + abs(u)) or hi - lo <= 1e-13 * (1.0 + abs(u))
        u = un
        if done:
            break
    return u


@numba.njit(cache=True)
def _golden_fallback(cen, ivar, rules, coef, j, EA, Y0, h, eu, y, grid, gv, n_golden):
    """No sign change: the best grid node, then a golden-section search of ``|f - y*|`` around
    it (kept only when it improves on the node), counts."""  # pragma: no cover - compiled
    G = grid.shape[0]
    for g in range(G):
        if math.isnan(gv[g]):
            gv[g] = fval(cen, ivar, rules, coef, j, EA, Y0, grid[g], h, eu) - y
    ib = 0
    for g in range(1, G):
        if abs(gv[g]) < abs(gv[ib]):
            ib = g
    a = grid[max(ib - 1, 0)]
    b = grid[min(ib + 1, G - 1)]
    for _ in range(n_golden):
        c = b - _GOLDEN * (b - a)
        d = a + _GOLDEN * (b - a)
        fc = abs(fval(cen, ivar, rules, coef, j, EA, Y0, c, h, eu) - y)
        if fc < abs(fval(cen, ivar, rules, coef, j, EA, Y0, d, h, eu) - y):
            b = d
        else:
            a = c
    u = 0.5 * (a + b)
    if not abs(fval(cen, ivar, rules, coef, j, EA, Y0, u, h, eu) - y) <= abs(gv[ib]):
        u = grid[ib]
    return u


@numba.njit(cache=True)
def _invert_all(cen, ivar, rules, coef, th, th1, y, hint, grid, n_golden, u, ok, res):
    nj = coef.shape[0]  # pragma: no cover - compiled
    EA = np.empty(coef.shape[1])
    Y0 = np.empty(coef.shape[1])
    h = np.empty(coef.shape[1])
    eu = np.empty(cen.shape[2])
    gv = np.empty(grid.shape[0])
    for e in range(th.shape[0]):
        j = e % nj
        prepare(cen, ivar, rules, coef, j, th[e], th1[e], EA, Y0)
        u[e], ok[e], res[e] = invert_one(
            cen, ivar, rules, coef, j, EA, Y0, h, eu, y[e], hint[e], grid, gv, n_golden
        )
