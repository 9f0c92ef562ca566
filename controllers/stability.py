"""Stability of a PDC gain set on a TS model (article Eq. 32).

The PDC closed loop is ``x(k+1) = Σ_i Σ_j h_i h_j G_ij x(k)`` with ``G_ij = A_i − B_i K_j`` and
convex weights ``h`` (Eq. 31).  Two analyses:

* :func:`pair_eigenvalues` — the eigenvalues of every ``G_ij``; the diagonal ones are the placed
  poles, the off-diagonal ones show how far apart the rules' gains are.  Stable pairs are
  necessary for nothing and sufficient for nothing: only a diagnostic.
* :func:`common_lyapunov` — the sufficient condition of Tanaka, Ikeda & Wang (IEEE TFS 6(2),
  1998; Tanaka & Wang, *Fuzzy Control Systems Design and Analysis*, 2001, Thm. 2.2 / 4.2 discrete
  form): the closed loop is globally asymptotically stable (for every premise and any way of
  computing ``h``, including the loop-breaking of :mod:`controllers.pdc`) if a common
  ``P = Pᵀ ≻ 0`` exists with

      G_iiᵀ P G_ii − P ≺ 0                                   for all i,
      ((G_ij + G_ji)/2)ᵀ P ((G_ij + G_ji)/2) − P ⪯ 0           for all i < j

  (with Gaussian memberships every pair of rules fires together).  For fixed ``G`` the
  conditions are linear in ``P``: they are LMIs, solved with cvxpy (bundled solver Clarabel,
  SCS as fall-back).  Normalisation ``P ⪰ I`` and a margin ``ε`` make the strict inequalities
  numerical; a solver's "optimal" is not taken on trust — the returned ``P`` is re-checked with
  numpy eigenvalues and the result says ``proven`` only if that check passes.

  The decay-rate variant (``G…ᵀ P G… ⪯ ρ² P``) is solved by bisection on ρ in
  :func:`lyapunov_decay_rate`: ``ρ < 1`` certifies ``‖x(k)‖_P ≤ ρᵏ ‖x(0)‖_P``.

For the article's affine TS model the constant terms ``c_i`` make ``x = 0`` no equilibrium of the
regulation law; the condition is about the error dynamics, which is exactly Eq. 32 for the
feed-forward tracking law of :class:`controllers.pdc.PDCController` on the TS model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LyapunovResult",
    "PairObstruction",
    "blended_closed_loop",
    "closed_loop_matrices",
    "common_lyapunov",
    "linearised_closed_loop",
    "lti_certificate",
    "lyapunov_decay_rate",
    "no_common_lyapunov_pairs",
    "pair_eigenvalues",
    "pdc_synthesis",
    "symmetrised_det_range",
]


def closed_loop_matrices(A: ArrayLike, B: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """All ``G_ij = A_i − B_i K_j``.

    Parameters
    ----------
    A : array_like, shape (r, n, n)
    B : array_like, shape (r, n, 1) or (r, n)
    K : array_like, shape (r, n) or (r, 1, n)

    Returns
    -------
    ndarray, shape (r, r, n, n)
        ``G[i, j] = A_i − B_i K_j``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    K = np.asarray(K, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ValueError(f"A must have shape (r, n, n), got {A.shape}")
    r, n = A.shape[0], A.shape[1]
    B = B.reshape(r, n)
    K = K.reshape(r, n)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(K))):
        raise ValueError("A, B and K must be finite")
    return A[:, None] - B[:, None, :, None] * K[None, :, None, :]


def pair_eigenvalues(A: ArrayLike, B: ArrayLike, K: ArrayLike) -> NDArray[np.complex128]:
    """Eigenvalues of every ``A_i − B_i K_j``, shape (r, r, n).

    See :func:`closed_loop_matrices` for the argument shapes.
    """
    return np.linalg.eigvals(closed_loop_matrices(A, B, K))


@dataclass(frozen=True, kw_only=True)
class LyapunovResult:
    """Outcome of the common-Lyapunov LMI test.

    Attributes
    ----------
    proven : bool
        A ``P`` was found and passes the numpy re-check: the PDC loop is quadratically stable.
    status : str
        Solver status (``"optimal"``, ``"infeasible"``, …).
    solver : str
        The solver that answered.
    P : ndarray or None
        The Lyapunov matrix (normalised so that ``P ⪰ I``).
    worst : float
        Largest eigenvalue of ``Mᵀ P M − P`` over the tested matrices ``M`` divided by ``λ_min(P)``
        (negative when proven).
    max_pair_radius : float
        Largest spectral radius over all ``G_ij`` (diagnostic).
    diag_radius : float
        Largest spectral radius over the ``G_ii`` (the placed poles).
    messages : list of str
    """

    proven: bool
    status: str
    solver: str
    P: NDArray[np.float64] | None
    worst: float
    max_pair_radius: float
    diag_radius: float
    messages: list[str] = field(default_factory=list)


def _test_matrices(G: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], list[bool]]:
    r = G.shape[0]
    mats, strict = [], []
    for i in range(r):
        mats.append(G[i, i])
        strict.append(True)
    for i in range(r):
        for j in range(i + 1, r):
            mats.append(0.5 * (G[i, j] + G[j, i]))
            strict.append(False)
    return mats, strict


def _solve(
    mats: list[NDArray[np.float64]],
    strict: list[bool],
    rho: float,
    eps: float,
    solver: str | None,
) -> tuple[str, str, NDArray[np.float64] | None]:
    import cvxpy as cp

    n = mats[0].shape[0]
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> np.eye(n)]
    for M, s in zip(mats, strict, strict=True):
        Q = rho**2 * P - M.T @ P @ M
        Qs = 0.5 * (Q + Q.T)
        cons.append(Qs >> (eps * np.eye(n) if s else 0))
    prob = cp.Problem(cp.Minimize(cp.trace(P)), cons)
    solvers = [solver] if solver else ["CLARABEL", "SCS"]
    last = ("error", "none")
    for name in solvers:
        if name not in cp.installed_solvers():
            continue
        try:
            prob.solve(solver=name)
        except cp.error.SolverError as exc:  # pragma: no cover - solver specific
            last = (f"solver error: {exc}", name)
            continue
        if prob.status in ("optimal", "optimal_inaccurate") and P.value is not None:
            return prob.status, name, np.asarray(P.value, dtype=float)
        last = (str(prob.status), name)
        if prob.status in ("infeasible", "infeasible_inaccurate"):
            break
    return last[0], last[1], None


def _worst(mats: list[NDArray[np.float64]], P: NDArray[np.float64], rho: float) -> float:
    P = 0.5 * (P + P.T)
    lmin = float(np.linalg.eigvalsh(P)[0])
    if lmin <= 0:
        return np.inf
    w = -np.inf
    for M in mats:
        Q = M.T @ P @ M - rho**2 * P
        w = max(w, float(np.linalg.eigvalsh(0.5 * (Q + Q.T))[-1]))
    return w / lmin


def common_lyapunov(
    A: ArrayLike,
    B: ArrayLike,
    K: ArrayLike,
    *,
    eps: float = 1e-7,
    solver: str | None = None,
) -> LyapunovResult:
    """Search a common quadratic Lyapunov function for the PDC closed loop (Eq. 32).

    Parameters
    ----------
    A : array_like, shape (r, n, n)
        Local state matrices.
    B : array_like, shape (r, n, 1)
        Local input matrices.
    K : array_like, shape (r, n)
        PDC gains (law ``u = −Σ h_j K_j x``).
    eps : float
        Margin of the strict inequalities (relative to ``P ⪰ I``).
    solver : str, optional
        A cvxpy solver name; default Clarabel then SCS.

    Returns
    -------
    LyapunovResult
    """
    G = closed_loop_matrices(A, B, K)
    r = G.shape[0]
    radii = np.abs(np.linalg.eigvals(G)).max(axis=-1)
    diag_radius = float(max(radii[i, i] for i in range(r)))
    max_pair = float(radii.max())
    mats, strict = _test_matrices(G)
    msgs: list[str] = []
    if diag_radius >= 1.0:
        msgs.append(f"a rule's own loop A_i - B_i K_i is unstable (radius {diag_radius:.4g})")
        return LyapunovResult(
            proven=False, status="infeasible (unstable G_ii)", solver="none", P=None,
            worst=np.inf, max_pair_radius=max_pair, diag_radius=diag_radius, messages=msgs,
        )  # fmt: skip
    # necessary condition for the relaxed LMIs: every (G_ij + G_ji)/2 must be Schur (<= 1)
    sym_rad = max(float(np.abs(np.linalg.eigvals(M)).max()) for M in mats)
    if sym_rad > 1.0 + 1e-12:
        msgs.append(
            f"a symmetrised pair (G_ij + G_ji)/2 has spectral radius {sym_rad:.4g} > 1: "
            "no common P can exist"
        )
        return LyapunovResult(
            proven=False, status="infeasible (pair radius > 1)", solver="none", P=None,
            worst=np.inf, max_pair_radius=max_pair, diag_radius=diag_radius, messages=msgs,
        )  # fmt: skip
    status, name, P = _solve(mats, strict, 1.0, eps, solver)
    if P is None:
        return LyapunovResult(
            proven=False, status=status, solver=name, P=None, worst=np.inf,
            max_pair_radius=max_pair, diag_radius=diag_radius, messages=msgs,
        )  # fmt: skip
    # strict inequalities for G_ii, non-strict for pairs: accept pairs at <= 0 within round-off
    worst_diag = _worst(mats[:r], P, 1.0)
    worst_pair = _worst(mats[r:], P, 1.0) if len(mats) > r else -np.inf
    worst = max(worst_diag, worst_pair)  # = _worst(mats, P, 1.0): same P, same λ_min(P)
    proven = bool(worst_diag < 0 and worst_pair <= 1e-9)
    if not proven:
        msgs.append(f"solver returned P but the re-check fails (worst {worst:.3g})")
    return LyapunovResult(
        proven=proven, status=status, solver=name, P=P, worst=worst,
        max_pair_radius=max_pair, diag_radius=diag_radius, messages=msgs,
    )  # fmt: skip


def lyapunov_decay_rate(
    A: ArrayLike,
    B: ArrayLike,
    K: ArrayLike,
    *,
    tol: float = 1e-3,
    solver: str | None = None,
) -> tuple[float, NDArray[np.float64] | None]:
    """Smallest ρ (to ``tol``) with a common P: ``MᵀPM ⪯ ρ²P`` for all tested M, by bisection.

    Returns ``(rho, P)``; ``rho < 1`` proves exponential stability of Eq. 32 with that rate,
    ``(inf, None)`` when even ρ = 2 is infeasible.
    """
    G = closed_loop_matrices(A, B, K)
    mats, _ = _test_matrices(G)
    lo = max(float(np.abs(np.linalg.eigvals(M)).max()) for M in mats)  # necessary: rho >= radii
    hi = max(2.0, lo * 1.01)

    def feasible(rho: float) -> NDArray[np.float64] | None:
        _, _, P = _solve(mats, [False] * len(mats), rho, 0.0, solver)
        if P is None or _worst(mats, P, rho) > 1e-7:
            return None
        return P

    P_hi = feasible(hi)
    if P_hi is None:
        return np.inf, None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        P = feasible(mid)
        if P is None:
            lo = mid
        else:
            hi, P_hi = mid, P
    return hi, P_hi


def pdc_synthesis(
    A: ArrayLike,
    B: ArrayLike,
    *,
    eps: float = 1e-6,
    solver: str | None = None,
) -> tuple[str, NDArray[np.float64] | None]:
    """Search PDC gains that the common-Lyapunov condition proves stable (LMI design).

    Tanaka & Wang (2001), discrete PDC design: with ``X = P⁻¹`` and ``M_i = K_i X``, the
    conditions of :func:`common_lyapunov` are equivalent (Schur complement, congruence with
    ``X``) to the LMIs

        [[X, (A_i X − B_i M_i)ᵀ], [A_i X − B_i M_i, X]] ≻ 0                      for all i,
        [[X, Ŝ_ijᵀ], [Ŝ_ij, X]] ⪰ 0,  Ŝ_ij = (A_i X − B_i M_j + A_j X − B_j M_i) / 2   for i < j,

    in ``X ≻ 0`` and ``M_i``.  Infeasibility means that NO set of PDC gains for this TS model can
    be certified by a common quadratic Lyapunov function.

    Returns
    -------
    status : str
        Solver status.
    K : ndarray, shape (r, n), or None
        Certified gains ``K_i = M_i X⁻¹`` when feasible (re-checked with
        :func:`common_lyapunov`; ``None`` if the re-check fails).
    """
    import cvxpy as cp

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    r, n = A.shape[0], A.shape[1]
    B = B.reshape(r, n, 1)
    X = cp.Variable((n, n), symmetric=True)
    M = [cp.Variable((1, n)) for _ in range(r)]
    cons = [X >> eps * np.eye(n)]

    def block(S: Any, strict: bool) -> Any:
        L = cp.bmat([[X, S.T], [S, X]])
        Ls = 0.5 * (L + L.T)
        return Ls >> (eps * np.eye(2 * n) if strict else 0)

    for i in range(r):
        cons.append(block(A[i] @ X - B[i] @ M[i], True))
    for i in range(r):
        for j in range(i + 1, r):
            S = 0.5 * (A[i] @ X - B[i] @ M[j] + A[j] @ X - B[j] @ M[i])
            cons.append(block(S, False))
    prob = cp.Problem(cp.Minimize(0), cons)
    status = "error"
    for name in [solver] if solver else ["CLARABEL", "SCS"]:
        if name not in cp.installed_solvers():
            continue
        try:
            prob.solve(solver=name)
        except cp.error.SolverError as exc:  # pragma: no cover - solver specific
            status = f"solver error: {exc}"
            continue
        status = str(prob.status)
        if status in ("optimal", "optimal_inaccurate") or status.startswith("infeasible"):
            break
    if status not in ("optimal", "optimal_inaccurate") or X.value is None:
        return status, None
    Xv = np.asarray(X.value, dtype=float)
    K = np.vstack([np.asarray(m.value, dtype=float) @ np.linalg.inv(Xv) for m in M])
    if not common_lyapunov(A, B, K).proven:
        return status + " (re-check failed)", None
    return status, K


# ---------------------------------------------------------------------------- exact statements
@dataclass(frozen=True, kw_only=True)
class PairObstruction:
    """A pair of rules for which NO common quadratic Lyapunov function exists.

    Attributes
    ----------
    i, j : int
        Rule indices (0-based; the article numbers rules from 1).
    det_range : tuple of float
        Range of ``det((G_ij + G_ji)/2)`` over the admissible pole products (both signs of the
        affine function's corner values; ``|det| > 1`` on the whole range).
    """

    i: int
    j: int
    det_range: tuple[float, float]


def symmetrised_det_range(
    A: ArrayLike, B: ArrayLike, i: int, j: int, q_range: tuple[float, float] = (-1.0, 1.0)
) -> tuple[float, float]:
    """Range of ``det((G_ij + G_ji)/2)`` over every admissible pole choice of rules i and j.

    For companion-form rules ``A_r = [[a₁, a₂], [1, 0]]``, ``B_r = [b, 0]ᵀ`` (and their
    integral augmentation ``[[a₁, a₂, 0], [1, 0, 0], [1, 0, 1]]``) with Ackermann gains, the
    determinant of ``M = (G_ij + G_ji)/2`` depends on the poles only through the product ``Q_r``
    of each rule's poles (proof in :func:`no_common_lyapunov_pairs`) and is affine in
    ``(Q_i, Q_j)``, so its range over the box ``q_range²`` is spanned by the four corners.

    Parameters
    ----------
    A : array_like, shape (r, 2, 2)
        Local state matrices of the TS model (companion form).
    B : array_like, shape (r, 2, 1)
    i, j : int
        The two rules.
    q_range : (float, float)
        Admissible products of a rule's poles: ``(−1, 1)`` for any poles in the open unit disc
        (``|Q| = Π|p| < 1``); ``(lo**n, hi**n)`` for ``n`` real poles in a box ``[lo, hi]``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    a2 = A[:, 0, 1]
    b = B[:, 0]
    if b[i] == 0 or b[j] == 0:
        raise ValueError("rules with b = 0 are not controllable")
    vals = []
    for qi in q_range:
        for qj in q_range:
            y_ij = a2[i] - b[i] / b[j] * (a2[j] + qj)
            y_ji = a2[j] - b[j] / b[i] * (a2[i] + qi)
            vals.append(-0.5 * (y_ij + y_ji))
    return float(min(vals)), float(max(vals))


def no_common_lyapunov_pairs(
    A: ArrayLike, B: ArrayLike, q_range: tuple[float, float] = (-1.0, 1.0)
) -> list[PairObstruction]:
    """Pairs of rules for which no PDC gain set has a common quadratic Lyapunov function.

    Statement.  Let ``G_ij = A_i − B_i K_j`` with per-rule Ackermann gains ``K_j`` for ANY
    admissible poles (products ``Q_j ∈ q_range``).  If ``|det((G_ij + G_ji)/2)| > 1`` for every
    admissible ``(Q_i, Q_j)``, no ``P ≻ 0`` satisfies the pair condition
    ``((G_ij + G_ji)/2)ᵀ P ((G_ij + G_ji)/2) − P ⪯ 0`` of :func:`common_lyapunov` (even
    non-strictly), whatever the poles: the quadratic-stability certificate of Tanaka & Wang
    cannot exist for this TS model and this control law.

    Proof.  (1) If ``MᵀPM ⪯ P`` with ``P ≻ 0``, then ``det(MᵀPM) ≤ det P`` (for
    ``0 ⪯ X ⪯ Y``, ``det X ≤ det Y``: ``Y^{-1/2} X Y^{-1/2} ⪯ I`` has eigenvalues in [0, 1]), so
    ``det(M)² det P ≤ det P`` and ``|det M| ≤ 1``.  (2) In companion form
    ``G_ij = [[x_ij, y_ij], [1, 0]]`` with ``y_ij = a₂ᵢ − bᵢ k₂ⱼ``; Ackermann on rule j gives
    ``k₂ⱼ = (a₂ⱼ + Q_j)/bⱼ`` (the constant coefficient of ``det(zI − G_jj) = Π(z − p)``), so
    ``y_ij = a₂ᵢ − (bᵢ/bⱼ)(a₂ⱼ + Q_j)``.  ``M = (G_ij + G_ji)/2`` has the same companion
    structure and ``det M = −(y_ij + y_ji)/2``: affine in ``(Q_i, Q_j)``, independent of the first
    gains.  The same holds for the integral augmentation (``det [[x, y, w], [1, 0, 0],
    [1, 0, 1]] = −y``, ``Q`` = product of the three poles).  (3) An affine function exceeds 1 in
    magnitude on a box iff all four corner values lie on the same side beyond ±1.  ∎

    Returns
    -------
    list of PairObstruction
        The obstructed pairs ``i < j``.
    """
    A = np.asarray(A, dtype=float)
    r = A.shape[0]
    out = []
    for i in range(r):
        for j in range(i + 1, r):
            lo, hi = symmetrised_det_range(A, B, i, j, q_range)
            if lo > 1.0 or hi < -1.0:
                out.append(PairObstruction(i=i, j=j, det_range=(lo, hi)))
    return out


def blended_closed_loop(
    A: ArrayLike, B: ArrayLike, K: ArrayLike, h: ArrayLike, *, blend: str = "pdc"
) -> NDArray[np.float64]:
    """The PDC closed loop at firing strengths ``h``: ``Σ_i Σ_j h_i h_j G_ij`` (``blend="pdc"``,
    Eq. 32) or, for the input-normalised blend of :class:`controllers.tracking_pdc.TrackingPDC`,
    ``A(h) − B(h) (Σ_j h_j b_j K_j) / Σ_j h_j b_j = Σ_j h_j G_jj`` (the cross terms vanish).

    Parameters
    ----------
    A : (r, n, n), B : (r, n, 1) or (r, n), K : (r, n), h : (..., r)

    Returns
    -------
    ndarray, shape (..., n, n)
    """
    A = np.asarray(A, dtype=float)
    r, n = A.shape[0], A.shape[1]
    B = np.asarray(B, dtype=float).reshape(r, n)
    K = np.asarray(K, dtype=float).reshape(r, n)
    h = np.asarray(h, dtype=float)
    Ah = np.einsum("...i,ikl->...kl", h, A)
    Bh = np.einsum("...i,ik->...k", h, B)
    if blend == "pdc":
        Kh = np.einsum("...j,jl->...l", h, K)
    elif blend == "input":
        b = B[:, 0]
        Kh = np.einsum("...j,jl->...l", h * b, K) / np.einsum("...j,j->...", h, b)[..., None]
    else:
        raise ValueError(f"unknown blend {blend!r}; valid: 'pdc', 'input'")
    return Ah - Bh[..., :, None] * Kh[..., None, :]


def lti_certificate(G: ArrayLike) -> NDArray[np.float64]:
    """A Lyapunov matrix ``P ≻ 0`` with ``Gᵀ P G − P = −I`` for a Schur matrix ``G``.

    Solved with ``scipy.linalg.solve_discrete_lyapunov`` and re-checked (``P`` symmetric positive
    definite, residual ≤ 1e-8 relative).  Raises ``ValueError`` when ``G`` is not Schur.

    This is the certificate of the input-blended tracking PDC on its TS model: with the same
    poles for every rule, every ``G_jj`` equals one matrix (the companion form is fixed by its
    characteristic polynomial), so the closed loop ``Σ_j h_j G_jj`` (:func:`blended_closed_loop`,
    premise evaluated consistently) is that one LTI matrix for every ``h``; a quadratic Lyapunov
    function then exists for all premises at once.
    """
    from scipy.linalg import solve_discrete_lyapunov

    G = np.asarray(G, dtype=float)
    rho = float(np.abs(np.linalg.eigvals(G)).max())
    if rho >= 1.0:
        raise ValueError(f"G is not Schur (spectral radius {rho:.6g} >= 1): no certificate")
    n = G.shape[0]
    P = solve_discrete_lyapunov(G.T, np.eye(n))
    P = 0.5 * (P + P.T)
    res = G.T @ P @ G - P + np.eye(n)
    if np.linalg.eigvalsh(P)[0] <= 0 or np.abs(res).max() > 1e-8 * max(1.0, np.abs(P).max()):
        raise ValueError("discrete Lyapunov solution failed its re-check")
    return P


def linearised_closed_loop(
    tsmap: Any, K: ArrayLike, theta: ArrayLike, theta1: ArrayLike, u: ArrayLike, *,
    step: float = 1e-4,
) -> NDArray[np.float64]:  # fmt: skip
    """Closed loop of the blended PDC law on the JACOBIAN of the full TS map (one joint).

    The TS map ``θ(k+1) = f(θ, θ₁, u)`` linearised at a premise point, the firing strengths'
    own dependence on ``θ``, ``θ₁`` and ``u`` included: ``f_θ``, ``f_θ₁`` (central differences
    of step ``step`` deg) and ``f_u`` (:meth:`controllers.ts_inverse.TSMap.dfdu`), with the
    article's law ``u = −K(h) e``, ``K(h) = Σ_j h_j K_j``:

        G = [[f_θ − f_u k₁(h), f_θ₁ − f_u k₂(h)], [1, 0]].

    Unlike Eq. 32's ``Σ h_i h_j G_ij`` (which freezes ``h`` and so uses the local consequents
    ``a₁ᵢ, a₂ᵢ, bᵢ`` as if they were the model's slopes), this is the loop the model actually
    runs near that point.  On the article's model along the ellipse at Ts = 0.02 s the Table 8
    q2 gains give a spectral radius of 1.048–1.062 (unstable: the drift of ``pdc-article`` on
    q12), the Table 6 gains 0.959–0.962 (stable), while Eq. 32's frozen blend reports 0.70–0.74
    for both.

    Parameters
    ----------
    tsmap : controllers.ts_inverse.TSMap
        One-joint TS map.
    K : array_like, shape (r, 2)
        PDC gains (counts per deg).
    theta, theta1, u : array_like, shape (N,)
        Premise points (deg, counts).
    step : float
        Finite-difference step (deg).

    Returns
    -------
    ndarray, shape (N, 2, 2)
    """
    th = np.asarray(theta, dtype=float).reshape(-1, 1)
    th1 = np.asarray(theta1, dtype=float).reshape(-1, 1)
    uu = np.broadcast_to(np.asarray(u, dtype=float).reshape(-1, 1), th.shape)
    K = np.asarray(K, dtype=float)
    f1 = (tsmap(th + step, th1, uu) - tsmap(th - step, th1, uu))[:, 0] / (2 * step)
    f2 = (tsmap(th, th1 + step, uu) - tsmap(th, th1 - step, uu))[:, 0] / (2 * step)
    fu = tsmap.dfdu(th, th1, uu)[:, 0]
    Kh = tsmap.firing(th, th1, uu)[:, 0] @ K
    G = np.zeros((th.shape[0], 2, 2))
    G[:, 0, 0] = f1 - fu * Kh[:, 0]
    G[:, 0, 1] = f2 - fu * Kh[:, 1]
    G[:, 1, 0] = 1.0
    return G
