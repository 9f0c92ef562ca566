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

What each test proves — and what it does not:

* :func:`common_lyapunov` and :func:`pdc_synthesis` are the Tanaka–Wang RELAXED conditions: a
  SUFFICIENT test.  Feasible ⇒ quadratic stability of Eq. 32 for every premise; infeasible ⇒
  only that this test fails.  The symmetrised pair ``(G_ij + G_ji)/2`` is never a loop the
  system runs (in ``Σ h_i h_j G_ij`` it carries the weight ``2 h_i h_j ≤ 1/2``), so its failure
  does not exclude a common quadratic Lyapunov function of the blended loop, and says nothing
  about a restricted region of operation.
* :func:`no_common_lyapunov_pairs` — rule pairs whose pair LMI is infeasible for EVERY pole
  choice (``|det((G_ij + G_ji)/2)| > 1`` on the whole admissible box; proof in its docstring):
  the Tanaka–Wang relaxed LMIs of the Eq. 29 PDC on this TS model are infeasible whatever the
  poles.  On the article's model: pairs 2–3, 2–5, 2–7, 3–4, 3–6, 4–5, 4–6, 4–7, 5–6, 6–7.
* :func:`common_lyapunov_region` — the REGION-RESTRICTED check: one ``P`` for the frozen closed
  loops at a set of premise points (:func:`premise_points`: a grid over the states and inputs a
  run visited, plus the visited points; :func:`frozen_loops_inverse`,
  :func:`blended_closed_loop`, :func:`frozen_loops_pid`), with the decay rate ρ as its margin.
  A "holds" proves contraction (rate ρ) of the TS model's error dynamics for any sequence of
  frozen loops from the convex hull of the tested ones (every tested premise point included),
  the premise treated as an exogenous scheduling signal; it does not cover the premise's
  dependence on the state, the affine / exogenous terms, the compensations, saturation, or the
  twin.
* :func:`linearised_closed_loop` — the loop the TS model actually runs (its Jacobian, premise
  slopes included): Table 8 q2 gains radius ≈ 1.05 along the q12 ellipse (the drift of
  ``pdc-article``), Table 6 ≈ 0.96 — although the frozen loops along the same path admit a
  common ``P`` (ρ ≈ 0.75, tested): the frozen check cannot see the premise slopes.
* :func:`blended_closed_loop` and :func:`lti_certificate` — the input-normalised blend removes
  the cross terms; with one pole set for all rules the error dynamics are one LTI matrix and a
  Lyapunov matrix certifies them (for ``ff_scale = 1``).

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
    "RegionResult",
    "blended_closed_loop",
    "closed_loop_matrices",
    "common_lyapunov",
    "common_lyapunov_region",
    "frozen_loops_inverse",
    "frozen_loops_pid",
    "hull_reduction",
    "linearised_closed_loop",
    "lti_certificate",
    "lyapunov_decay_rate",
    "no_common_lyapunov_pairs",
    "pair_eigenvalues",
    "pdc_synthesis",
    "premise_points",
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


def pair_eigenvalues(A: ArrayLike, B: ArrayLike, K: ArrayLike) -> NDArray[np.inexact[Any]]:
    """Eigenvalues of every ``A_i − B_i K_j``, shape (r, r, n) (complex; real when every one
    is real, as :func:`numpy.linalg.eigvals` returns them).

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
            proven=False,
            status="infeasible (unstable G_ii)",
            solver="none",
            P=None,
            worst=np.inf,
            max_pair_radius=max_pair,
            diag_radius=diag_radius,
            messages=msgs,
        )
    # necessary condition for the relaxed LMIs: every (G_ij + G_ji)/2 must be Schur (<= 1)
    sym_rad = max(float(np.abs(np.linalg.eigvals(M)).max()) for M in mats)
    if sym_rad > 1.0 + 1e-12:
        msgs.append(
            f"a symmetrised pair (G_ij + G_ji)/2 has spectral radius {sym_rad:.4g} > 1: "
            "the Tanaka-Wang LMIs have no solution (a sufficient test fails)"
        )
        return LyapunovResult(
            proven=False,
            status="infeasible (pair radius > 1)",
            solver="none",
            P=None,
            worst=np.inf,
            max_pair_radius=max_pair,
            diag_radius=diag_radius,
            messages=msgs,
        )
    status, name, P = _solve(mats, strict, 1.0, eps, solver)
    if P is None:
        return LyapunovResult(
            proven=False,
            status=status,
            solver=name,
            P=None,
            worst=np.inf,
            max_pair_radius=max_pair,
            diag_radius=diag_radius,
            messages=msgs,
        )
    # strict inequalities for G_ii, non-strict for pairs: accept pairs at <= 0 within round-off
    worst_diag = _worst(mats[:r], P, 1.0)
    worst_pair = _worst(mats[r:], P, 1.0) if len(mats) > r else -np.inf
    worst = max(worst_diag, worst_pair)  # = _worst(mats, P, 1.0): same P, same λ_min(P)
    proven = bool(worst_diag < 0 and worst_pair <= 1e-9)
    if not proven:
        msgs.append(f"solver returned P but the re-check fails (worst {worst:.3g})")
    return LyapunovResult(
        proven=proven,
        status=status,
        solver=name,
        P=P,
        worst=worst,
        max_pair_radius=max_pair,
        diag_radius=diag_radius,
        messages=msgs,
    )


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

    in ``X ≻ 0`` and ``M_i``.  Infeasibility means that no set of PDC gains for this TS model
    passes the Tanaka–Wang relaxed test (a sufficient condition over every premise, through the
    symmetrised pairs); it does not mean that no common quadratic Lyapunov function of the
    blended loop exists, nor anything about a restricted operating region
    (:func:`common_lyapunov_region`).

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
    """A pair of rules whose Tanaka–Wang pair LMI is infeasible for every pole choice.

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
    """Pairs of rules whose Tanaka–Wang pair LMI no PDC gain set satisfies.

    Statement.  Let ``G_ij = A_i − B_i K_j`` with per-rule Ackermann gains ``K_j`` for ANY
    admissible poles (products ``Q_j ∈ q_range``).  If ``|det((G_ij + G_ji)/2)| > 1`` for every
    admissible ``(Q_i, Q_j)``, no ``P ≻ 0`` satisfies the pair condition
    ``((G_ij + G_ji)/2)ᵀ P ((G_ij + G_ji)/2) − P ⪯ 0`` of :func:`common_lyapunov` (even
    non-strictly), whatever the poles: the Tanaka–Wang RELAXED LMIs (a sufficient test) are
    infeasible for this TS model and the Eq. 29 law.  This is no statement that a common
    quadratic Lyapunov function of the blended loop ``Σ h_i h_j G_ij`` does not exist: the pair
    matrix is never a loop the system runs (weight ``2 h_i h_j ≤ 1/2``), and over the premise
    region a run visits a common ``P`` may well exist (:func:`common_lyapunov_region`).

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
    tsmap: Any,
    K: ArrayLike,
    theta: ArrayLike,
    theta1: ArrayLike,
    u: ArrayLike,
    *,
    step: float = 1e-4,
) -> NDArray[np.float64]:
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


# ------------------------------------------------------------------ region-restricted check
@dataclass(frozen=True, kw_only=True)
class RegionResult:
    """Outcome of :func:`common_lyapunov_region`: one ``P`` for a finite set of frozen loops.

    Attributes
    ----------
    holds : bool
        A ``P ⪰ I`` was found with ``Mᵀ P M ⪯ ρ² P − ε I`` for every tested ``M`` and some
        ``ρ < 1``, and it passes the numpy re-check.
    rho : float
        The smallest decay-rate bound found by bisection (to ``tol``); ``inf`` when not even
        ``ρ = 1`` is feasible.  ``‖x(k+1)‖_P ≤ ρ ‖x(k)‖_P`` for every tested loop.
    margin : float
        ``1 − rho`` (negative or ``-inf`` when it fails).
    P : ndarray or None
        The Lyapunov matrix at ``rho`` (normalised ``P ⪰ I``).
    max_radius : float
        Largest spectral radius of the tested matrices: a lower bound of any ``rho``.
    n_matrices : int
        Matrices given.
    n_tested : int
        Matrices the LMIs were imposed on: the convex-hull vertices of the given set when only
        the first row varies (:func:`hull_reduction`), else all of them.
    worst : float
        Re-check at ``rho``: largest eigenvalue of ``Mᵀ P M − ρ² P`` over the given matrices,
        divided by ``λ_min(P)`` (negative when it holds).
    status : str
        ``"holds"``, or why not.
    solver : str
    """

    holds: bool
    rho: float
    margin: float
    P: NDArray[np.float64] | None
    max_radius: float
    n_matrices: int
    n_tested: int
    worst: float
    status: str
    solver: str


def hull_reduction(mats: ArrayLike) -> NDArray[np.intp]:
    """Indices of a subset of ``mats`` whose convex hull contains every matrix of ``mats``.

    The condition ``Mᵀ P M ⪯ ρ² P`` is convex in ``M`` for a fixed ``P`` (Schur complement:
    ``[[ρ² P, Mᵀ P], [P M, P]] ⪰ 0`` is linear in ``M``), so it holds on the convex hull of a
    set as soon as it holds on the set's extreme points.  Every frozen loop of this module
    (companion form, integral augmentation, the PID loop) differs from the others in its FIRST
    ROW only (the other rows are the shift / integrator structure, the same for all); the first
    rows are then points in ``Rⁿ``, projected onto their affine span (SVD) and reduced to the
    vertices of their convex hull (``scipy.spatial.ConvexHull``; 1-D: the two ends).  When the
    other rows differ, or the hull cannot be computed, every index is returned.

    Parameters
    ----------
    mats : array_like, shape (N, n, n)

    Returns
    -------
    ndarray of int
    """
    M = np.asarray(mats, dtype=float)
    N = M.shape[0]
    if N <= 2 or not np.allclose(M[:, 1:, :], M[0, 1:, :], rtol=0, atol=1e-12):
        return np.arange(N)
    rows = M[:, 0, :]
    c = rows.mean(axis=0)
    _, s, vt = np.linalg.svd(rows - c, full_matrices=False)
    scale = max(1.0, float(np.abs(rows).max()))
    if s.size == 0 or s[0] <= 1e-10 * scale:  # one matrix up to round-off
        return np.array([0])
    k = int(np.sum(s > 1e-10 * scale))
    proj = (rows - c) @ vt[:k].T
    if k == 1:
        return np.unique([int(np.argmin(proj[:, 0])), int(np.argmax(proj[:, 0]))])
    try:
        from scipy.spatial import ConvexHull

        return np.sort(ConvexHull(proj).vertices)
    except Exception:
        return np.arange(N)


def common_lyapunov_region(
    mats: ArrayLike,
    *,
    tol: float = 2e-3,
    eps: float = 1e-7,
    solver: str | None = None,
    reduce: bool = True,
) -> RegionResult:
    """One quadratic Lyapunov function for a finite set of frozen closed loops, with its margin.

    Searches ``P ⪰ I`` with ``ρ² P − Mᵀ P M ⪰ ε I`` for every ``M`` (LMIs in ``P``, cvxpy with
    Clarabel, SCS as fall-back, imported when called), bisecting ``ρ`` between the largest
    spectral radius (necessary) and 1.  Each solver answer is re-checked with numpy eigenvalues
    on ALL given matrices before it counts.

    What it proves when it holds: the switched / parameter-varying linear system
    ``x(k+1) = M(k) x(k)`` with ``M(k)`` anywhere in the convex hull of the given set, in any
    order, contracts ``‖x‖_P`` by ``ρ`` per step; with an exogenous term
    ``x(k+1) = M(k) x(k) + w(k)``, ``‖x(k)‖_P ≤ ρᵏ ‖x(0)‖_P + sup ‖w‖_P / (1 − ρ)``.  Nothing
    outside the set, nothing about how the premise depends on the state (the premise is treated
    as an exogenous scheduling signal).

    Parameters
    ----------
    mats : array_like, shape (N, n, n)
    tol : float
        Bisection tolerance on ``ρ``.
    eps : float
        Margin of the strict inequalities (relative to ``P ⪰ I``).
    solver : str, optional
        A cvxpy solver name (default Clarabel, then SCS).
    reduce : bool
        Impose the LMIs on the hull vertices only (:func:`hull_reduction`; exact by convexity).

    Returns
    -------
    RegionResult
    """
    M = np.asarray(mats, dtype=float)
    if M.ndim != 3 or M.shape[1] != M.shape[2] or M.shape[0] < 1:
        raise ValueError(f"mats must have shape (N, n, n) with N >= 1, got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError("mats must be finite")
    idx = hull_reduction(M) if reduce else np.arange(M.shape[0])
    test = [M[i] for i in idx]
    every = list(M)
    rad = float(np.abs(np.linalg.eigvals(M)).max())
    common = dict(max_radius=rad, n_matrices=M.shape[0], n_tested=len(test))
    if rad >= 1.0:
        return RegionResult(
            holds=False,
            rho=np.inf,
            margin=-np.inf,
            P=None,
            worst=np.inf,
            status=f"a frozen loop is not Schur (spectral radius {rad:.4g})",
            solver="none",
            **common,
        )
    used = "none"

    def feasible(rho: float) -> NDArray[np.float64] | None:
        nonlocal used
        _, name, P = _solve(test, [True] * len(test), rho, eps, solver)
        used = name
        if P is None or not _worst(every, P, rho) < 0:
            return None
        return P

    P1 = feasible(1.0)
    if P1 is None:
        return RegionResult(
            holds=False,
            rho=np.inf,
            margin=-np.inf,
            P=None,
            worst=np.inf,
            status="no common P at rho = 1 (LMIs infeasible or re-check failed)",
            solver=used,
            **common,
        )
    lo, hi, P_hi = rad, 1.0, P1
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        P = feasible(mid)
        if P is None:
            lo = mid
        else:
            hi, P_hi = mid, P
    worst = _worst(every, P_hi, hi)
    holds = bool(hi < 1.0 and worst < 0)
    return RegionResult(
        holds=holds,
        rho=float(hi),
        margin=float(1.0 - hi),
        P=P_hi,
        worst=float(worst),
        status="holds" if holds else "rho not below 1",
        solver=used,
        **common,
    )


def premise_points(
    theta: ArrayLike,
    theta1: ArrayLike,
    u: ArrayLike,
    *,
    n_grid: tuple[int, int, int] = (9, 5, 9),
    max_visited: int = 400,
) -> NDArray[np.float64]:
    """Premise points ``(θ(k), θ(k−1), u)`` covering the states and inputs of a run (one joint).

    A grid over the visited box in ``(θ, θ − θ₁, u)`` (θ and θ₁ move together along a
    trajectory, so the box is taken in the angle and its one-tick increment) of
    ``n_grid`` points per axis, plus the visited points themselves (every
    ``⌈N / max_visited⌉``-th).

    Parameters
    ----------
    theta, theta1 : array_like, shape (N,)
        Angles (deg) at k and k − 1.
    u : array_like, shape (N,)
        Command (counts) of the premise.
    n_grid : tuple of int
        Grid points along θ, θ − θ₁ and u.
    max_visited : int
        At most this many visited points are kept.

    Returns
    -------
    ndarray, shape (M, 3)
        Columns θ, θ₁ (deg), u (counts).
    """
    th = np.asarray(theta, dtype=float).ravel()
    th1 = np.asarray(theta1, dtype=float).ravel()
    uu = np.asarray(u, dtype=float).ravel()
    if not (th.shape == th1.shape == uu.shape) or th.size == 0:
        raise ValueError("theta, theta1 and u must be non-empty and of one length")
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(th1)) and np.all(np.isfinite(uu))):
        raise ValueError("premise samples must be finite")
    d = th - th1
    axes = [np.linspace(x.min(), x.max(), n) for x, n in zip((th, d, uu), n_grid, strict=True)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = np.column_stack([G[:, 0], G[:, 0] - G[:, 1], G[:, 2]])
    step = max(1, int(np.ceil(th.size / max_visited)))
    visited = np.column_stack([th, th1, uu])[::step]
    return np.vstack([grid, visited])


def frozen_loops_inverse(
    coef: ArrayLike, K: ArrayLike, h: ArrayLike, *, ff_scale: float = 1.0, integral: bool = True
) -> NDArray[np.float64]:
    """Frozen error loops of the ``inverse`` law of :class:`controllers.tracking_pdc.TrackingPDC`.

    On the TS model with the premise frozen at ``h`` (local models ``A_a,i``, ``B_a,i`` of the
    augmented error state ``x_a = [e, e₁, z]``), the command solving
    ``f = r(k+1) + Σ_j h_j g_j x_a`` and scaled by ``s = ff_scale`` gives

        x_a(k+1) = (s Σ_j h_j G_jj + (1 − s) Σ_j h_j A_a,j) x_a(k) + w(k),

    ``G_jj = A_a,j − B_a,j K_j`` (the designed loop of rule j), ``w`` the exogenous part
    ``(1 − s)(model's free response on the reference − r(k+1))`` (zero for ``s = 1``).  The
    compensations are taken to cancel the dead zone and friction they are built for, and the
    command unsaturated.

    Parameters
    ----------
    coef : array_like, shape (r, 4)
        Rule coefficients ``(a₁, a₂, b, c)`` of one joint.
    K : array_like, shape (r, n)
        Per-rule gains.
    h : array_like, shape (N, r)
        Firing strengths.
    ff_scale : float
    integral : bool

    Returns
    -------
    ndarray, shape (N, n, n)
    """
    from controllers.tracking_pdc import augmented_models

    coef = np.asarray(coef, dtype=float)
    Aa, Ba = augmented_models(coef, integral=integral)
    K = np.asarray(K, dtype=float).reshape(Aa.shape[0], Aa.shape[-1])
    G = Aa - Ba[:, :, None] * K[:, None, :]
    h = np.atleast_2d(np.asarray(h, dtype=float))
    s = float(ff_scale)
    return s * np.einsum("nj,jkl->nkl", h, G) + (1.0 - s) * np.einsum("nj,jkl->nkl", h, Aa)


def frozen_loops_pid(
    coef: ArrayLike, h: ArrayLike, *, kp: float, ki: float, kd: float, tf: float, Ts: float
) -> NDArray[np.float64]:
    """Frozen loops of :class:`controllers.pid.PID` (its linear part) on the TS model, one joint.

    Plant frozen at ``h``: ``θ(k+1) = a₁(h) θ + a₂(h) θ₁ + b(h) u + c(h)`` (deg, counts).  The
    PID acts on ``r − y`` in rad (``c = π/180`` rad per deg).  With ``e = θ − r`` (deg), state
    ``x = [e(k), e(k−1), I(k), D(k−1)]`` (I, D in counts), ``α = tf/(tf + Ts)``,
    ``β = kd c/(tf + Ts)``:

        D(k) = α D(k−1) − β (e(k) − e(k−1)),    u = −kp c e + I + D(k),
        e(k+1) = a₁ e + a₂ e₁ + b u,    I(k+1) = I − Ts ki c e,

    (saturation inactive; velocity / Coulomb feed-forward, the dead-zone compensation and the
    reference's own motion are exogenous).

    Returns
    -------
    ndarray, shape (N, 4, 4)
    """
    coef = np.asarray(coef, dtype=float)
    h = np.atleast_2d(np.asarray(h, dtype=float))
    a1, a2, b = (h @ coef[:, i] for i in range(3))
    c = np.pi / 180.0
    al, be = tf / (tf + Ts), kd * c / (tf + Ts)
    N = h.shape[0]
    M = np.zeros((N, 4, 4))
    # u = (-kp c - be) e + be e1 + I + al D1
    M[:, 0, 0] = a1 + b * (-kp * c - be)
    M[:, 0, 1] = a2 + b * be
    M[:, 0, 2] = b
    M[:, 0, 3] = b * al
    M[:, 1, 0] = 1.0
    M[:, 2, 0] = -Ts * ki * c
    M[:, 2, 2] = 1.0
    M[:, 3, 0] = -be
    M[:, 3, 1] = be
    M[:, 3, 3] = al
    return M
