"""Per-rule PDC gains designed by LMIs on a TS model of the robot (``pdc-lmi``).

The law is :class:`controllers.tracking_pdc.TrackingPDC`'s ``inverse`` law: the command solves
``f_TS(θ(k), θ(k−1), u) = r(k+1) + Σ_j h_j g_j x_a(k)`` with ``g_j`` the first row of rule j's
designed loop ``G_j = A_j − B_j K_j`` on the augmented error state ``x_a = [e, e₁, z]``
(:func:`controllers.tracking_pdc.augmented_models`).  On the TS model (command unsaturated,
``ff_scale = 1``) the error then obeys exactly

    x_a(k+1) = G(h) x_a(k),      G(h) = Σ_j h_j (A_j − B_j K_j),

with the firing ``h`` of the premise the run visits — no cross terms ``G_ij``, so the design
conditions are over the blended loops ``G(h)`` themselves, not over rule pairs.

Design (Tanaka & Wang 2001, §2.5 / §3.2, with ``X = P⁻¹``, ``M_j = K_j X``; cvxpy + Clarabel):

* **decay rate** α (ρ = 1 − α): for every firing vector ``h_n`` of the premise region
  ``[[ρ² X, (Σ_j h_nj (A_j X − B_j M_j))ᵀ], [·, X]] ⪰ ε I``, i.e.
  ``G(h_n)ᵀ P G(h_n) ⪯ ρ² P`` (Schur complement and congruence with ``X``).  The condition is
  convex in ``G``, so it holds on the convex hull of the points' loops.  ``region=None``: the
  eight rule loops themselves (``h`` = the unit vectors), a certificate over the WHOLE premise
  space;
* **the error box**: the invariant ellipsoid ``E = {x : xᵀ P x ≤ 1}`` contains the box
  ``|e|, |e₁| ≤ e_max``, ``|z| ≤ z_ratio · e_max`` (``[[1, vᵀ], [v, X]] ⪰ 0`` at its vertices);
  ``z_ratio`` (ticks) weighs the integral state against the error;
* **input bound**: ``|K_j x| ≤ √γ`` on ``E`` for every rule (``[[γ, M_j], [M_jᵀ, X]] ⪰ 0``;
  the blend of the rules' feedbacks is bounded by the same, norms being convex); minimise γ,
  and refuse ``√γ > u_max`` when an input bound is given.

The returned gains are re-checked in numpy: the largest generalised eigenvalue
``max_n λ_max(P^{-1/2} G(h_n)ᵀ P G(h_n) P^{-1/2})`` is the certified ρ², reported.  A decay rate
no gain can reach (or one the input bound forbids) raises :class:`LMIInfeasible`, whose message
gives the largest feasible decay rate on the same region (bisection): the margin.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.compensation import scale_compensation
from controllers.shipped import check_period, joint_columns, load_shipped
from controllers.tracking_pdc import TrackingPDC, augmented_models
from identification.ts_model import TSModel
from twin.errors import RehabTwinError

__all__ = [
    "LMI_FILE",
    "ROBOT_TS_FILES",
    "LMIDesign",
    "LMIInfeasible",
    "design_lmi",
    "max_decay",
    "premise_firing",
    "robot_ts_model",
    "tuned_pdc_lmi",
]

#: The shipped LMI design (``controllers/data/tuned_pdc_lmi.json``).
LMI_FILE = "data/tuned_pdc_lmi.json"
#: The TS models of this robot, one per joint (``rehabtwin identify ts-model --ship``).
ROBOT_TS_FILES = {"q1": "data/robot_ts_q1.json", "q12": "data/robot_ts_q12.json"}
#: Strictness of the LMIs (ε I).
LMI_EPS = 1e-7


class LMIInfeasible(RehabTwinError, ValueError):
    """No gains satisfy the LMIs (the decay rate or the input bound cannot be reached)."""


@dataclass(frozen=True)
class LMIDesign:
    """Gains of one joint and their certificate.

    Attributes
    ----------
    K : ndarray, shape (r, 3)
        Per-rule gains (counts per deg; integral gain per deg·tick), law ``v = −K x_a``.
    P : ndarray, shape (3, 3)
        The common Lyapunov matrix ``X⁻¹`` (scaled so the error box fits ``xᵀ P x ≤ 1``).
    decay : float
        The requested decay rate α (ρ = 1 − α).
    rho_certified : float
        ``max_n sqrt(λ_max(P^{-1/2} G_nᵀ P G_n P^{-1/2}))`` over the region's loops (≤ 1 − α).
    input_bound : float
        ``√γ``: the largest ``|K_j x|`` (counts) on the ellipsoid (feedback part of the command
        for errors inside the box).
    n_points : int
        Loops the certificate covers (8 = the rules: the whole premise space).
    region : str
        ``"rules"`` (whole premise space) or ``"premise box"``.
    """

    K: NDArray[np.float64]
    P: NDArray[np.float64]
    decay: float
    rho_certified: float
    input_bound: float
    n_points: int
    region: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "gains": self.K.tolist(),
            "P": self.P.tolist(),
            "decay": self.decay,
            "rho_certified": self.rho_certified,
            "input_bound_counts": self.input_bound,
            "loops": self.n_points,
            "region": self.region,
        }


def premise_firing(
    model: TSModel,
    box: dict[str, Sequence[float]] | None = None,
    n_grid: tuple[int, int, int] = (7, 5, 7),
) -> NDArray[np.float64]:
    """Firing strengths ``(N, r)`` on a grid over the model's premise box.

    The box is ``θ(k)`` × ``θ(k) − θ(k−1)`` × ``u(k)`` (θ and θ₁ move together: the box is
    taken in the angle and its one-tick increment), default the one the identification data
    visited (``model.meta["premise_box"]``).
    """
    b = dict(box if box is not None else model.meta.get("premise_box", {}))
    missing = [k for k in ("theta_k", "dtheta_k", "u_k") if k not in b]
    if missing:
        raise ValueError(f"the premise box lacks {missing} (identify the model again)")
    th, d, u = (
        np.linspace(float(b[k][0]), float(b[k][1]), n)
        for k, n in zip(("theta_k", "dtheta_k", "u_k"), n_grid, strict=True)
    )
    G = np.stack(np.meshgrid(th, d, u, indexing="ij"), axis=-1).reshape(-1, 3)
    cols = {"theta_k": G[:, 0], "theta_km1": G[:, 0] - G[:, 1], "u_k": G[:, 2]}
    X = np.column_stack([cols[n] for n in model.input_names])
    return np.asarray(model.firing(X), dtype=float)


def _coef(model: TSModel) -> NDArray[np.float64]:
    A, B, c = model.local_models()
    return np.stack([A[:, 0, 0], A[:, 0, 1], B[:, 0, 0], c[:, 0]], axis=-1)


def _solve(
    coef: NDArray[np.float64],
    H: NDArray[np.float64],
    rho: float,
    z_ratio: float,
    e_max: float,
    u_max: float | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """Gains, P and √γ solving the LMIs at rate ``rho``, or None (infeasible, or a solution that
    fails the numpy re-check).  Solved in box-scaled coordinates ``x̃ = T⁻¹ x``,
    ``T = e_max · diag(1, 1, z_ratio)`` (the box is the unit cube: better conditioned)."""
    import cvxpy as cp

    A0, B0 = augmented_models(coef, integral=True)  # (r, 3, 3), (r, 3)
    T = e_max * np.diag([1.0, 1.0, z_ratio])
    Ti = np.linalg.inv(T)
    A = Ti @ A0 @ T
    B = np.einsum("ij,rj->ri", Ti, B0)
    r, n = A.shape[0], A.shape[-1]
    X = cp.Variable((n, n), symmetric=True)
    M = cp.Variable((r, n))
    g = cp.Variable()
    cons = [X >> LMI_EPS * np.eye(n)]
    AX = [A[j] @ X - np.outer(B[j], np.eye(r)[j]) @ M for j in range(r)]
    for h in H:
        G: Any = sum((float(h[j]) * AX[j] for j in range(r) if h[j] > 1e-9), 0 * AX[0])
        L = cp.bmat([[rho**2 * X, G.T], [G, X]])
        cons.append(0.5 * (L + L.T) >> LMI_EPS * np.eye(2 * n))
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):
            v = np.array([1.0, s1, s2])
            cons.append(cp.bmat([[np.ones((1, 1)), v[None, :]], [v[:, None], X]]) >> 0)
    for j in range(r):
        Lj = cp.bmat([[cp.reshape(g, (1, 1), order="C"), M[j : j + 1, :]], [M[j : j + 1, :].T, X]])
        cons.append(0.5 * (Lj + Lj.T) >> 0)
    if u_max is not None:
        cons.append(g <= u_max**2)
    prob = cp.Problem(cp.Minimize(g), cons)
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the numpy re-check decides
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver="CLARABEL")
    except cp.error.SolverError:  # pragma: no cover - solver specific
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        return None
    Xv = 0.5 * (X.value + X.value.T)
    if not np.all(np.linalg.eigvalsh(Xv) > 0):
        return None
    Kt = np.asarray(M.value, dtype=float) @ np.linalg.inv(Xv)
    K = Kt @ Ti  # v = −K̃ x̃ = −K̃ T⁻¹ x
    P = Ti.T @ np.linalg.inv(Xv) @ Ti  # x̃ᵀ X⁻¹ x̃ = xᵀ P x
    ub = float(math.sqrt(max(float(np.asarray(g.value)), 0.0)))
    if u_max is not None and ub > u_max * (1.0 + 1e-6):
        return None
    if not certified_rho(coef, K, P, H) <= rho * (1.0 + 1e-4):
        return None
    return K, P, ub


def certified_rho(coef: ArrayLike, K: ArrayLike, P: ArrayLike, H: ArrayLike) -> float:
    """``max_n sqrt(λ_max(P^{-1/2} G(h_n)ᵀ P G(h_n) P^{-1/2}))``: the contraction rate of the
    blended loops ``G(h_n) = Σ_j h_nj (A_j − B_j K_j)`` in the norm of ``P`` (numpy re-check)."""
    A, B = augmented_models(np.asarray(coef, dtype=float), integral=True)
    Kd = np.asarray(K, dtype=float)
    Gj = A - B[:, :, None] * Kd[:, None, :]
    G = np.einsum("nj,jkl->nkl", np.asarray(H, dtype=float), Gj)
    Pm = 0.5 * (np.asarray(P) + np.asarray(P).T)
    w, V = np.linalg.eigh(Pm)
    Ph = V @ np.diag(np.sqrt(w)) @ V.T
    Pih = V @ np.diag(1.0 / np.sqrt(w)) @ V.T
    S = Ph @ G @ Pih  # ||P^{1/2} G P^{-1/2}||_2 = sqrt(λ_max(P^{-1/2} Gᵀ P G P^{-1/2}))
    return float(np.linalg.norm(S, ord=2, axis=(1, 2)).max())


def max_decay(
    model: TSModel,
    *,
    region: str = "rules",
    z_ratio: float = 10.0,
    e_max: float = 1.0,
    u_max: float | None = None,
    tol: float = 5e-3,
) -> float:
    """The largest decay rate α the LMIs reach on the region (bisection; 0 if none)."""
    coef, H = _coef(model), _region(model, region)
    if _solve(coef, H, 1.0 - 1e-4, z_ratio, e_max, u_max) is None:
        return 0.0
    lo, hi = 1e-4, 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if _solve(coef, H, 1.0 - mid, z_ratio, e_max, u_max) is None:
            hi = mid
        else:
            lo = mid
    return lo


def _region(model: TSModel, region: str) -> NDArray[np.float64]:
    if region == "rules":
        return np.eye(model.n_rules)
    if region == "box":
        return premise_firing(model)
    raise ValueError(f"unknown region {region!r}; valid: 'box', 'rules'")


def design_lmi(
    model: TSModel,
    *,
    decay: float,
    z_ratio: float = 10.0,
    region: str = "rules",
    e_max: float = 1.0,
    u_max: float | None = None,
) -> LMIDesign:
    """Per-rule gains of one joint from the LMIs (module docstring).

    Parameters
    ----------
    model : TSModel
        The joint's TS model (inputs ``theta_k``, ``theta_km1``, ``u_k``; deg, counts).
    decay : float
        Decay rate α in (0, 1): ``‖x_a(k+1)‖_P ≤ (1 − α) ‖x_a(k)‖_P``.
    z_ratio : float
        The integral state's half-width in the error box, in ticks of ``e_max`` (> 0).
    region : {"box", "rules"}
        ``"box"``: the firing vectors of a grid over the premise box the identification data
        visited (:func:`premise_firing`); ``"rules"``: the rule loops (whole premise space).
    e_max : float
        Error half-width (deg) of the box the ellipsoid contains.
    u_max : float, optional
        Input bound (counts) on the feedback for errors in the box; None: minimised, unbounded.

    Raises
    ------
    LMIInfeasible
        No gains meet the decay rate (and the input bound): the message gives the largest
        feasible decay rate on the region and the margin.
    ValueError
        For values out of range.
    """
    if not (0.0 < decay < 1.0):
        raise ValueError(f"decay must be in (0, 1), got {decay}")
    if not (z_ratio > 0 and math.isfinite(z_ratio)):
        raise ValueError(f"z_ratio must be a positive number of ticks, got {z_ratio}")
    if not (e_max > 0 and math.isfinite(e_max)):
        raise ValueError(f"e_max must be positive (deg), got {e_max}")
    if u_max is not None and not (u_max > 0 and math.isfinite(u_max)):
        raise ValueError(f"u_max must be positive (counts), got {u_max}")
    return _design_cached(
        _model_key(model), float(decay), float(z_ratio), region, float(e_max), u_max
    )


_MODELS: dict[str, TSModel] = {}


def _model_key(model: TSModel) -> str:
    key = json.dumps(model.to_dict(), sort_keys=True, default=str)
    _MODELS.setdefault(key, model)
    return key


@lru_cache(maxsize=4096)
def _design_cached(
    key: str, decay: float, z_ratio: float, region: str, e_max: float, u_max: float | None
) -> LMIDesign:
    model = _MODELS[key]
    coef, H = _coef(model), _region(model, region)
    sol = _solve(coef, H, 1.0 - decay, z_ratio, e_max, u_max)
    if sol is None:
        best = max_decay(model, region=region, z_ratio=z_ratio, e_max=e_max, u_max=u_max)
        bound = "" if u_max is None else f" with |feedback| <= {u_max:g} counts at {e_max:g} deg"
        raise LMIInfeasible(
            f"LMI infeasible for {model.name or 'the model'}: decay rate {decay:g} cannot be "
            f"reached{bound} on the {region} region; the largest feasible decay rate there is "
            f"{best:.3f} (margin {best - decay:+.3f})"
        )
    K, P, ub = sol
    rho = certified_rho(coef, K, P, H)  # <= 1 − decay: _solve re-checked it
    return LMIDesign(
        K=K,
        P=P,
        decay=decay,
        rho_certified=rho,
        input_bound=ub,
        n_points=int(H.shape[0]),
        region=region,
    )


# ---------------------------------------------------------------------------- shipped design
def robot_ts_model(joint: str, path: str | Path | None = None) -> TSModel:
    """The TS model of ``joint`` identified on the coupled twin (shipped data, or ``path``)."""
    if path is not None:
        return TSModel.from_json(path)
    if joint not in ROBOT_TS_FILES:
        raise ValueError(f"no robot TS model for joint {joint!r}; valid: {sorted(ROBOT_TS_FILES)}")
    text = resources.files("controllers").joinpath(ROBOT_TS_FILES[joint]).read_text("utf-8")
    return TSModel.from_dict(json.loads(text))


def tuned_pdc_lmi(
    *,
    Ts: float,
    reference: Any = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    path: str | Path | None = None,
    twin_config: Any = None,
    **overrides: Any,
) -> TrackingPDC:
    """The LMI-designed tracking PDC ``pdc-lmi`` (``controllers/data/tuned_pdc_lmi.json``).

    The file holds the per-rule gains (designed by :func:`design_lmi` on the robot's TS models
    at the tuned decay rates and integral boxes), the certificate, per-joint ``ff_scale`` and the
    compensations (scaled to ``twin_config`` as :func:`controllers.tracking_pdc.tuned_pdc`
    does).  The feed-forward inverts the robot's TS models (not the article's).
    """
    data = load_shipped(
        path, default_file=LMI_FILE, fmt="rehabtwin.tuned_pdc_lmi/1", what="LMI-designed PDC"
    )
    cols = joint_columns(data, joint_names, what="LMI-designed PDC")
    p = data["params"]
    names = [data["joint_names"][c] for c in cols]
    models = [robot_ts_model(n) for n in names]
    for n, m in zip(names, models, strict=True):  # the models first: the design rests on them
        if m.Ts is not None and abs(m.Ts - Ts) > 1e-9 * Ts:
            raise ValueError(
                f"the robot TS model of {n} was identified at Ts = {m.Ts} s, not {Ts:g} s: "
                "re-run `rehabtwin identify ts-model --joint q1|q12 --ship`, then `rehabtwin "
                "tune coupled --designs pdc-lmi --ship` at this period"
            )
    check_period(data, Ts, what="LMI-designed PDC")

    def per_joint(key: str) -> NDArray[np.float64]:
        return np.asarray(p[key], dtype=float)[cols]

    kwargs: dict[str, Any] = dict(
        gains=per_joint("gains"),
        n_joints=len(cols),
        Ts=Ts,
        reference=reference,
        integral=True,
        ff_state="inverse",
        ff_scale=per_joint("ff_scale"),
        deadzone=per_joint("deadzone"),
        coulomb=per_joint("coulomb"),
        deadzone_width=float(p["deadzone_width"]),
        coulomb_velocity=float(p["coulomb_velocity"]),
    )
    kwargs["deadzone"], kwargs["coulomb"] = scale_compensation(
        kwargs["deadzone"], kwargs["coulomb"], twin_config, data["compensation_reference"]
    )
    if reference is not None and tuple(getattr(reference, "joint_names", ())) != tuple(names):
        ref_names = list(getattr(reference, "joint_names", ()))
        kwargs["joint"] = [ref_names.index(j) for j in names]
    if "poles" in overrides:  # Ackermann poles instead of the designed gains
        del kwargs["gains"]
    kwargs.update(overrides)
    return TrackingPDC(models, **kwargs)
