"""Ackermann pole placement for the local models of a Takagi–Sugeno fuzzy model.

Two implementations of the same formula (article Eq. 34–35),

    K = [0 … 0 1] · C⁻¹ · αc(A),   C = [B, AB, …, Aⁿ⁻¹B],   αc(z) = ∏ (z − pₖ),

so that ``eig(A − B K)`` equals the requested poles:

* :func:`acker_gain` — any single-input system, the formula itself in numpy (controllability
  matrix, ``α(A)`` by Horner, one linear solve; tested equal to python-control's ``acker`` on
  random systems, without importing python-control: about 1.5 s per process), with the checks
  below;
* :func:`acker_gain_2x2` — a vectorised closed form for two-state single-input systems (the TS
  model's companion form ``x(k) = [θ(k), θ(k−1)]``), for use inside optimisation loops where one
  call computes the gains of a whole pack of candidate pole sets.

For the companion form ``A = [[a₁, a₂], [1, 0]]``, ``B = [[b], [0]]`` the closed form reduces to
``K = [(a₁ − p₁ − p₂) / b, (a₂ + p₁ p₂) / b]`` (:func:`companion_gains`).

Poles are discrete-time (z-plane).  Poles on or outside the unit circle, complex poles that do not
come in conjugate pairs and uncontrollable systems (``b = 0`` for the companion form) are refused
with :class:`PolePlacementError`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import RehabTwinError

__all__ = [
    "PolePlacementError",
    "acker_gain",
    "acker_gain_2x2",
    "check_poles",
    "companion_gains",
    "controllability_matrix",
    "rule_gains",
]

#: Relative threshold on |det C| / (‖B‖ ‖AB‖) below which a system counts as uncontrollable.
CONTROLLABILITY_RTOL: float = 1e-12


class PolePlacementError(RehabTwinError, ValueError):
    """Requested poles are invalid, or the system cannot be pole-placed."""


def check_poles(poles: ArrayLike, *, n: int | None = None) -> NDArray[np.complex128]:
    """Validate discrete-time poles and return them as a complex array.

    Parameters
    ----------
    poles : array_like, shape (..., n)
        Desired closed-loop poles (z-plane), real or complex; the last axis holds one pole set.
    n : int, optional
        Required number of poles per set (the state dimension).

    Returns
    -------
    ndarray of complex, shape (..., n)

    Raises
    ------
    PolePlacementError
        If a pole is not finite, lies on or outside the unit circle (|p| >= 1), a set has the wrong
        size, or complex poles do not come in conjugate pairs.
    """
    p = np.asarray(poles)
    if p.ndim == 0:
        raise PolePlacementError("poles must be an array with one pole set on the last axis")
    if n is not None and p.shape[-1] != n:
        raise PolePlacementError(f"expected {n} poles per set, got {p.shape[-1]}")
    if not np.issubdtype(p.dtype, np.number):
        raise PolePlacementError(f"poles must be numeric, got dtype {p.dtype}")
    p = p.astype(np.complex128)
    if not np.all(np.isfinite(p)):
        raise PolePlacementError("poles must be finite")
    mag = np.abs(p)
    if np.any(mag >= 1.0):
        bad = p[mag >= 1.0].ravel()[:5]
        raise PolePlacementError(
            f"poles must lie in the open unit disc |p| < 1 (discrete-time stability); "
            f"got {bad.tolist()}"
        )
    # Conjugate pairs: the sorted set must equal its conjugate, set by set.
    flat = p.reshape(-1, p.shape[-1])
    for k, row in enumerate(flat):
        if np.any(np.abs(row.imag) > 0):
            a = np.sort_complex(row)
            b = np.sort_complex(row.conj())
            if not np.allclose(a, b, rtol=0, atol=1e-12):
                raise PolePlacementError(
                    f"complex poles must come in conjugate pairs; pole set {k} is {row.tolist()}"
                )
    return p


def acker_gain(A: ArrayLike, B: ArrayLike, poles: ArrayLike) -> NDArray[np.float64]:
    """State-feedback gain by Ackermann's formula, ``K = [0 … 0 1] C⁻¹ αc(A)``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Discrete-time state matrix.
    B : array_like, shape (n, 1)
        Input matrix (single input).
    poles : array_like, shape (n,)
        Desired closed-loop poles, inside the open unit disc.

    Returns
    -------
    ndarray, shape (1, n)
        Gain ``K`` such that ``eig(A − B K)`` equals ``poles`` (law ``u = −K x``).

    Raises
    ------
    PolePlacementError
        Invalid poles (see :func:`check_poles`), wrong shapes, or an uncontrollable pair (A, B).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    n = A.shape[0]
    if A.shape != (n, n):
        raise PolePlacementError(f"A must be square, got shape {A.shape}")
    if B.shape != (n, 1):
        raise PolePlacementError(f"B must have shape ({n}, 1) for single-input A, got {B.shape}")
    p = check_poles(poles, n=n)
    if p.ndim != 1:
        raise PolePlacementError(f"acker_gain takes one pole set of shape ({n},), got {p.shape}")
    ctrb = controllability_matrix(A, B)
    s = np.linalg.svd(ctrb, compute_uv=False)
    if s[-1] <= CONTROLLABILITY_RTOL * max(s[0], np.finfo(float).tiny):
        raise PolePlacementError(
            f"(A, B) is not controllable: controllability matrix singular values {s.tolist()}"
        )
    alpha = np.real(np.poly(p))  # monic characteristic polynomial of the wanted poles
    aA = np.zeros((n, n))
    for c in alpha:  # Horner: alpha(A) = (((A + a1 I) A + a2 I) A ...) + an I
        aA = aA @ A + c * np.eye(n)
    K = np.linalg.solve(ctrb, aA)[-1]  # [0 ... 0 1] C^-1 alpha(A)
    return K.reshape(1, n)


def controllability_matrix(A: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
    """``[B, AB, …, Aⁿ⁻¹B]`` of ``x(k+1) = A x(k) + B u(k)``, shape ``(n, n·m)``."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    cols = [B]
    for _ in range(A.shape[0] - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def acker_gain_2x2(A: ArrayLike, B: ArrayLike, poles: ArrayLike) -> NDArray[np.float64]:
    """Vectorised closed-form Ackermann gains for two-state single-input systems.

    ``K = [0 1] C⁻¹ (A² − s A + p I)`` with ``C = [B, AB]``, ``s = p₁ + p₂`` and ``p = p₁ p₂``;
    the 2×2 inverse is written out, so a whole batch costs a few array operations.

    Parameters
    ----------
    A : array_like, shape (..., 2, 2)
        State matrices.
    B : array_like, shape (..., 2, 1) or (..., 2)
        Input vectors.
    poles : array_like, shape (..., 2)
        Pole pairs (real, or a complex-conjugate pair), inside the open unit disc; broadcast
        against the batch shape of ``A``.

    Returns
    -------
    ndarray, shape (..., 2)
        Gain rows ``K`` (law ``u = −K x``).

    Raises
    ------
    PolePlacementError
        Invalid poles, or a system whose controllability matrix is singular.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape[-2:] != (2, 2):
        raise PolePlacementError(f"A must have shape (..., 2, 2), got {A.shape}")
    if B.shape[-1] == 1 and B.ndim >= 2 and B.shape[-2] == 2:
        B = B[..., 0]
    if B.shape[-1] != 2:
        raise PolePlacementError(f"B must have shape (..., 2, 1) or (..., 2), got {B.shape}")
    p = check_poles(poles, n=2)
    s = (p[..., 0] + p[..., 1]).real
    q = (p[..., 0] * p[..., 1]).real
    b1, b2 = B[..., 0], B[..., 1]
    a11, a12, a21, a22 = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    # AB and det C
    ab1 = a11 * b1 + a12 * b2
    ab2 = a21 * b1 + a22 * b2
    det = b1 * ab2 - b2 * ab1
    scale = np.hypot(b1, b2) * np.hypot(ab1, ab2)
    bad = ~(np.abs(det) > CONTROLLABILITY_RTOL * scale) | (scale == 0)
    if np.any(bad):
        raise PolePlacementError(
            f"{int(np.count_nonzero(bad))} system(s) not controllable (det [B, AB] = 0); "
            "for the companion form this means b = 0"
        )
    # Last row of C^{-1}: [-b2, b1] / det
    r1, r2 = -b2 / det, b1 / det
    # alpha_c(A) = A^2 - s A + q I
    m11 = a11 * a11 + a12 * a21 - s * a11 + q
    m12 = a11 * a12 + a12 * a22 - s * a12
    m21 = a21 * a11 + a22 * a21 - s * a21
    m22 = a21 * a12 + a22 * a22 - s * a22 + q
    return np.stack([r1 * m11 + r2 * m21, r1 * m12 + r2 * m22], axis=-1)


def companion_gains(
    a1: ArrayLike, a2: ArrayLike, b: ArrayLike, poles: ArrayLike
) -> NDArray[np.float64]:
    """Closed-form Ackermann gains for ``θ(k+1) = a₁θ(k) + a₂θ(k−1) + b·u(k) + c``.

    With ``x(k) = [θ(k), θ(k−1)]``, ``A = [[a₁, a₂], [1, 0]]``, ``B = [b, 0]ᵀ`` and ``u = −K x``,
    the closed-loop characteristic polynomial is ``z² − (a₁ − b k₁) z − (a₂ − b k₂)``; matching it
    to ``z² − (p₁ + p₂) z + p₁ p₂`` gives ``k₁ = (a₁ − p₁ − p₂) / b`` and
    ``k₂ = (a₂ + p₁ p₂) / b``.

    Parameters
    ----------
    a1, a2, b : array_like, shape (...)
        Consequent coefficients per rule (the article's units: deg/deg and deg/PWM count).
    poles : array_like, shape (..., 2)
        Pole pairs inside the open unit disc, broadcast against the coefficients.

    Returns
    -------
    ndarray, shape (..., 2)
        Gains ``[k₁, k₂]`` in PWM counts per degree.

    Raises
    ------
    PolePlacementError
        Invalid poles, or ``b = 0`` (the rule is not controllable).
    """
    a1 = np.asarray(a1, dtype=float)
    a2 = np.asarray(a2, dtype=float)
    b = np.asarray(b, dtype=float)
    p = check_poles(poles, n=2)
    if np.any(b == 0) or not np.all(np.isfinite(b)):
        raise PolePlacementError(
            f"input coefficient b must be finite and non-zero (b = 0: rule not controllable); "
            f"got b = {np.asarray(b).ravel().tolist()}"
        )
    s = (p[..., 0] + p[..., 1]).real
    q = (p[..., 0] * p[..., 1]).real
    return np.stack([(a1 - s) / b, (a2 + q) / b], axis=-1)


def rule_gains(
    A: ArrayLike, B: ArrayLike, poles: ArrayLike, *, method: str = "closed_form"
) -> NDArray[np.float64]:
    """Per-rule gains of a TS model's local models.

    Parameters
    ----------
    A : array_like, shape (r, 2, 2)
        Local state matrices (``TSModel.local_models()[0]``).
    B : array_like, shape (r, 2, 1)
        Local input matrices.
    poles : array_like, shape (r, 2) or (2 r,)
        One pole pair per rule; the flat form is the article's decision vector
        ``[p₁,₁, p₂,₁, …, p₁,₈, p₂,₈]``.
    method : {"closed_form", "control"}
        ``"closed_form"`` uses :func:`acker_gain_2x2`, ``"control"`` the general
        :func:`acker_gain` rule by rule.

    Returns
    -------
    ndarray, shape (r, 2)
        Gain rows ``K_i`` in PWM counts per degree.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    r = A.shape[0]
    p = np.asarray(poles)
    if p.shape == (2 * r,):
        p = p.reshape(r, 2)
    if p.shape != (r, 2):
        raise PolePlacementError(f"expected poles of shape ({r}, 2) or ({2 * r},), got {p.shape}")
    if method == "closed_form":
        return acker_gain_2x2(A, B, p)
    if method == "control":
        return np.vstack([acker_gain(A[i], B[i], p[i]) for i in range(r)])
    raise ValueError(f"unknown method {method!r}; valid: 'closed_form', 'control'")
