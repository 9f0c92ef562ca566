"""ANFIS: first-order Sugeno, grid partition, Gaussian MFs, Jang's hybrid learning rule.

Jang, J.-S. R. (1993), "ANFIS: Adaptive-network-based fuzzy inference system", IEEE Trans. SMC
23(3), 665–685.  One epoch of the hybrid rule:

1. **Forward pass.** With the premise (centres, sigmas) fixed, the output is linear in the
   consequents: ``y = Phi theta`` with ``Phi[n, r*(d+1) + j] = h_r(x_n) [x_n, 1]_j``.  The
   consequents are the least-squares solution.  MATLAB's ``anfis`` computes it with the sequential
   (Kalman-filter) LSE started from covariance ``gamma I`` (``gamma = 1e6``); that recursion ends
   exactly at the ridge solution ``(Phi' Phi + I / gamma)^-1 Phi' y``, which is what is solved here
   (Cholesky), so rank-deficient data (rules that never fire) stay well posed in the same way.
2. The training RMSE of this (premise, consequents) pair is the epoch's error; the pair is the
   epoch's model.
3. **Backward pass.** Gradient of ``E = sum (y - y_hat)^2`` with respect to every centre and sigma;
   the premise moves by a step of fixed length ``eta`` along ``-grad / ||grad||``.
4. **Step size.** MATLAB's rule (``anfisOptions``: initial 0.01, decrease rate 0.9, increase rate
   1.1): after four straight decreases of the training error the step grows by 1.1; after two
   straight up–down oscillations (error pattern down, up, down, up, down) it shrinks by 0.9; at
   least four epochs separate two increases (and two decreases).

Training stops at the epoch count or when the training RMSE reaches the error goal.  With checking
data the returned model is the one with the lowest checking RMSE, otherwise the one with the lowest
training RMSE (MATLAB's behaviour).  Everything is vectorised over samples and rules.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from identification.ts_model import TSModel, TSModelError, rule_indices
from twin.errors import ConfigError

__all__ = [
    "AnfisOptions",
    "AnfisResult",
    "anfis_gradient",
    "grid_initial_model",
    "train_anfis",
]

#: Initial covariance scale of MATLAB's sequential LSE; the ridge is ``1 / LSE_GAMMA``.
LSE_GAMMA = 1.0e6
#: Smallest sigma allowed after a premise step, as a fraction of the input's data range.
MIN_SIGMA_FRACTION = 1.0e-6


@dataclass(kw_only=True)
class AnfisOptions:
    """Training options (MATLAB ``anfisOptions`` names in brackets).

    Parameters
    ----------
    epochs : int
        Maximum number of epochs [EpochNumber].
    error_goal : float
        Stop once the training RMSE is at or below it [ErrorGoal].
    initial_step : float
        Initial premise step length [InitialStepSize] (0.01).
    step_decrease, step_increase : float
        Step-size factors [StepSizeDecreaseRate 0.9, StepSizeIncreaseRate 1.1].
    lse_gamma : float
        Initial covariance scale of the sequential LSE (ridge ``1/lse_gamma``).
    """

    epochs: int = 10
    error_goal: float = 0.0
    initial_step: float = 0.01
    step_decrease: float = 0.9
    step_increase: float = 1.1
    lse_gamma: float = LSE_GAMMA

    def __post_init__(self) -> None:
        if int(self.epochs) != self.epochs or self.epochs < 1:
            raise ValueError(f"epochs must be a positive integer, got {self.epochs}")
        if not (self.error_goal >= 0):
            raise ValueError(f"error_goal must be >= 0, got {self.error_goal}")
        if not (self.initial_step > 0):
            raise ValueError(f"initial_step must be > 0, got {self.initial_step}")
        if not (0 < self.step_decrease <= 1):
            raise ValueError(f"step_decrease must be in (0, 1], got {self.step_decrease}")
        if not (self.step_increase >= 1):
            raise ValueError(f"step_increase must be >= 1, got {self.step_increase}")
        if not (self.lse_gamma > 0):
            raise ValueError(f"lse_gamma must be > 0, got {self.lse_gamma}")


@dataclass
class AnfisResult:
    """Outcome of :func:`train_anfis`.

    Attributes
    ----------
    model : TSModel
        The best epoch's model (lowest checking RMSE with checking data, else lowest training).
    final_model : TSModel
        The last epoch's model.
    train_rmse, check_rmse : ndarray, shape (n_epochs,)
        RMSE per epoch (``check_rmse`` is empty without checking data).
    step_size : ndarray, shape (n_epochs,)
        Step length used after each epoch's forward pass.
    best_epoch : int
        0-based epoch of :attr:`model`.
    stopped_by_goal : bool
        Training reached ``error_goal`` before the epoch count.
    """

    model: TSModel
    final_model: TSModel
    train_rmse: NDArray[np.float64]
    check_rmse: NDArray[np.float64]
    step_size: NDArray[np.float64]
    best_epoch: int
    stopped_by_goal: bool
    meta: dict[str, Any] = field(default_factory=dict)


def _as_xy(X: ArrayLike, y: ArrayLike, what: str) -> tuple[NDArray, NDArray]:
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    y = np.asarray(y, dtype=float).reshape(-1)
    if X.ndim != 2 or X.shape[0] != y.shape[0]:
        raise ValueError(f"{what}: X must be (N, n_inputs) and y (N,), got {X.shape}, {y.shape}")
    if not (np.isfinite(X).all() and np.isfinite(y).all()):
        raise ValueError(f"{what}: data contain NaN or inf")
    return X, y


def grid_initial_model(
    X: ArrayLike,
    n_mf: int | tuple[int, ...],
    *,
    input_names: tuple[str, ...] | None = None,
    output_name: str = "y",
    Ts: float | None = None,
) -> TSModel:
    """Initial grid-partition model, as MATLAB's ``genfis1`` builds it for Gaussian MFs.

    Centres are evenly spaced over each input's data range, ends included; the sigma makes
    neighbouring MFs cross at 0.5 (``sigma = spacing / (2 sqrt(2 ln 2))``).  A single MF sits at
    the middle of the range with ``sigma = range / (2 sqrt(2 ln 2))``.  Consequents start at zero
    (the first forward pass sets them).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2 or X.shape[0] < 2:
        raise ValueError(f"X must be (N >= 2, n_inputs), got {X.shape}")
    n_in = X.shape[1]
    n_mf_t = tuple(int(m) for m in n_mf) if isinstance(n_mf, Iterable) else (int(n_mf),) * n_in
    if len(n_mf_t) != n_in or min(n_mf_t) < 1:
        raise ValueError(f"n_mf must give >= 1 MF for each of the {n_in} inputs, got {n_mf}")
    names = tuple(input_names) if input_names else tuple(f"x{i + 1}" for i in range(n_in))
    if len(names) != n_in:
        raise ValueError(f"{len(names)} input names for {n_in} inputs")
    width = max(n_mf_t)
    centers = np.full((n_in, width), np.nan)
    sigmas = np.full((n_in, width), np.nan)
    k = 2.0 * math.sqrt(2.0 * math.log(2.0))
    for i, m in enumerate(n_mf_t):
        lo, hi = float(X[:, i].min()), float(X[:, i].max())
        rng = hi - lo
        if rng <= 0:
            raise ValueError(f"input {names[i]!r} is constant ({lo}); it cannot be partitioned")
        if m == 1:
            centers[i, 0], sigmas[i, 0] = 0.5 * (lo + hi), rng / k
        else:
            centers[i, :m] = np.linspace(lo, hi, m)
            sigmas[i, :m] = rng / (m - 1) / k
    return TSModel(
        input_names=names,
        centers=centers,
        sigmas=sigmas,
        consequents=np.zeros((math.prod(n_mf_t), n_in + 1)),
        n_mf=n_mf_t,
        output_name=output_name,
        Ts=Ts,
    )


class _Premise:
    """Flat premise parameters and the vectorised forward / backward pass."""

    def __init__(self, model: TSModel) -> None:
        assert model.n_mf is not None
        self.n_mf = model.n_mf
        self.rules = rule_indices(model.n_mf)
        self.c = [model.centers[i, :m].copy() for i, m in enumerate(self.n_mf)]
        self.s = [model.sigmas[i, :m].copy() for i, m in enumerate(self.n_mf)]
        # one-hot rule -> MF map per input, (R, m_i)
        self.onehot = [
            (self.rules[:, i][:, None] == np.arange(m)[None, :]).astype(float)
            for i, m in enumerate(self.n_mf)
        ]

    def firing(self, XT: NDArray) -> tuple[NDArray, list[NDArray]]:
        """Normalised firing ``h`` (R, N) and the scaled distances ``z`` (m_i, N) per input.

        Works on the transposed data ``XT`` (n_in, N): every reduction then runs across
        contiguous rows.  Per-input log memberships are shifted by their column maximum before
        the product, which changes no normalised value and keeps the largest rule weight at 1.
        """
        N = XT.shape[1]
        zs = []
        w = np.ones((1, N))
        for i in range(len(self.n_mf)):
            z = (XT[i][None, :] - self.c[i][:, None]) / self.s[i][:, None]
            zs.append(z)
            lm = -0.5 * z * z
            lm -= lm.max(axis=0)
            # grid partition, last input fastest
            w = (w[:, None, :] * np.exp(lm)[None, :, :]).reshape(-1, N)
        w /= w.sum(axis=0)
        return w, zs

    def gradient(self, h: NDArray, zs: list[NDArray], f: NDArray, yhat: NDArray, e: NDArray):
        """``(dE/dc, dE/dsigma)`` per input from the transposed forward quantities."""
        # dE/dlog w_r = -2 e * h_r (f_r - yhat);   dlog mu/dc = z / s,  dlog mu/ds = z^2 / s
        G = f - yhat
        G *= h
        G *= -2.0 * e
        gc, gs = [], []
        for i in range(len(self.n_mf)):
            Gi = self.onehot[i].T @ G  # (m_i, N)
            Gi *= zs[i]
            gc.append(Gi.sum(axis=1) / self.s[i])
            Gi *= zs[i]
            gs.append(Gi.sum(axis=1) / self.s[i])
        return gc, gs


def _design(h: NDArray, XaT: NDArray) -> NDArray:
    """Transposed LSE design ``Phi'`` (R (d+1), N): rule-major, inputs then 1 within a rule."""
    return (h[:, None, :] * XaT[None, :, :]).reshape(-1, h.shape[1])


_potrf, _potrs = scipy.linalg.lapack.get_lapack_funcs(("potrf", "potrs"), dtype=np.float64)


def _lse(PhiT: NDArray, y: NDArray, gamma: float) -> NDArray:
    """Ridge LSE ``(Phi' Phi + I/gamma)^-1 Phi' y`` (MATLAB's sequential LSE end point)."""
    M = PhiT @ PhiT.T
    M.flat[:: M.shape[0] + 1] += 1.0 / gamma
    c, info = _potrf(M, lower=0, overwrite_a=1, clean=0)
    if info != 0:  # pragma: no cover - M is SPD by construction
        return np.linalg.lstsq(PhiT.T, y, rcond=None)[0]
    x, info = _potrs(c, PhiT @ y, lower=0)
    return x


def _model_from(prem: _Premise, theta: NDArray, template: TSModel, d: int) -> TSModel:
    width = max(prem.n_mf)
    centers = np.full((d, width), np.nan)
    sigmas = np.full((d, width), np.nan)
    for i, m in enumerate(prem.n_mf):
        centers[i, :m] = prem.c[i]
        sigmas[i, :m] = prem.s[i]
    return TSModel(
        input_names=template.input_names,
        centers=centers,
        sigmas=sigmas,
        consequents=theta.reshape(-1, d + 1).copy(),
        n_mf=prem.n_mf,
        mf_names=template.mf_names,
        output_name=template.output_name,
        Ts=template.Ts,
        name=template.name,
        output_signal=template.output_signal,
        input_signal=template.input_signal,
        meta=dict(template.meta),
    )


def anfis_gradient(
    model: TSModel, X: ArrayLike, y: ArrayLike
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Gradient of ``E = sum (y - model(X))^2`` w.r.t. the centres and sigmas (consequents fixed).

    Returns ``(dE/dc, dE/dsigma)``, one array of length ``n_mf[i]`` per input.
    """
    X, y = _as_xy(X, y, "anfis_gradient")
    prem = _Premise(model)
    XT = np.ascontiguousarray(X.T)
    h, zs = prem.firing(XT)
    f = model.consequents[:, :-1] @ XT + model.consequents[:, -1:]
    yhat = (h * f).sum(axis=0)
    return prem.gradient(h, zs, f, yhat, y - yhat)


def _step_change(err: list[float], i: int, last_inc: int, last_dec: int) -> int:
    """+1 to increase, -1 to decrease, 0 to keep the step (MATLAB's pattern tests)."""
    if i - last_dec >= 4:
        e = err
        if e[i] < e[i - 1] > e[i - 2] < e[i - 3] > e[i - 4]:
            return -1
    if i - last_inc >= 4:
        e = err
        if e[i] < e[i - 1] < e[i - 2] < e[i - 3] < e[i - 4]:
            return 1
    return 0


def train_anfis(
    X: ArrayLike,
    y: ArrayLike,
    init: TSModel | int | tuple[int, ...],
    *,
    options: AnfisOptions | None = None,
    check: tuple[ArrayLike, ArrayLike] | None = None,
    input_names: tuple[str, ...] | None = None,
    output_name: str = "y",
    Ts: float | None = None,
) -> AnfisResult:
    """Train a first-order Sugeno ANFIS with Jang's hybrid rule.

    Parameters
    ----------
    X : array_like, shape (N, n_inputs)
        Training inputs (any units; the article's boundary uses deg and PWM counts).
    y : array_like, shape (N,)
        Training targets.
    init : TSModel or int or tuple of int
        Initial model, or the number of MFs per input for :func:`grid_initial_model`.
    options : AnfisOptions, optional
        Epochs, error goal, step-size rule.
    check : (X_check, y_check), optional
        Checking data; the returned model minimises its RMSE.
    input_names, output_name, Ts
        Passed to :func:`grid_initial_model` when ``init`` is a count.

    Returns
    -------
    AnfisResult
    """
    opt = AnfisOptions() if options is None else options
    X, y = _as_xy(X, y, "training data")
    model0 = _initial_model(X, init, input_names=input_names, output_name=output_name, Ts=Ts)
    d = X.shape[1]
    n_par = model0.n_rules * (d + 1)
    checking = None if check is None else _checking_design(check, d)
    prem = _Premise(model0)
    span = np.ptp(X, axis=0)
    min_sigma = np.where(span > 0, span, 1.0) * MIN_SIGMA_FRACTION
    XT = np.ascontiguousarray(X.T)
    XaT = np.vstack([XT, np.ones((1, X.shape[0]))])
    ss = opt.initial_step
    train_err: list[float] = []
    check_err: list[float] = []
    steps: list[float] = []
    best: tuple[float, int, Any] = (np.inf, -1, None)  # (score, epoch, (c, s, theta))
    last_inc = last_dec = 0
    stopped = False
    theta = np.zeros(n_par)
    for ep in range(int(opt.epochs)):
        h, zs = prem.firing(XT)
        PhiT = _design(h, XaT)
        theta = _lse(PhiT, y, opt.lse_gamma)
        yhat = theta @ PhiT
        e = y - yhat
        rmse = math.sqrt(float(e @ e) / e.size)
        train_err.append(rmse)
        if checking is not None:
            score = _check_rmse(prem, theta, *checking)
            check_err.append(score)
        else:
            score = rmse
        if score < best[0]:
            best = (score, ep, ([c.copy() for c in prem.c], [s.copy() for s in prem.s], theta))
        steps.append(ss)
        if rmse <= opt.error_goal:
            stopped = True
            break
        if ep == opt.epochs - 1:
            break
        _premise_step(prem, h, zs, theta.reshape(-1, d + 1) @ XaT, yhat, e, ss, min_sigma)
        change = _step_change(train_err, ep, last_inc, last_dec) if ep >= 4 else 0
        if change < 0:
            ss *= opt.step_decrease
            last_dec = ep
        elif change > 0:
            ss *= opt.step_increase
            last_inc = ep
    # The loop leaves before the last backward pass: the premise matches the last consequents.
    final = _model_from(prem, theta, model0, d)
    _, best_ep, (bc, bs, bt) = best
    prem.c, prem.s = bc, bs
    best_model = _model_from(prem, bt, model0, d)
    meta = {
        "algorithm": "ANFIS hybrid (Jang 1993), Gaussian grid partition",
        "epochs_run": len(train_err),
        "best_epoch": best_ep,
        "best_train_rmse": train_err[best_ep],
        "best_check_rmse": check_err[best_ep] if check_err else None,
        "options": {k: getattr(opt, k) for k in opt.__dataclass_fields__},
    }
    best_model.meta = {**best_model.meta, "anfis": meta}
    return AnfisResult(
        model=best_model,
        final_model=final,
        train_rmse=np.asarray(train_err),
        check_rmse=np.asarray(check_err),
        step_size=np.asarray(steps),
        best_epoch=best_ep,
        stopped_by_goal=stopped,
        meta=meta,
    )


def _initial_model(
    X: NDArray[np.float64],
    init: TSModel | int | tuple[int, ...],
    *,
    input_names: tuple[str, ...] | None,
    output_name: str,
    Ts: float | None,
) -> TSModel:
    """The model training starts from (``init``, or a grid partition of ``X`` with ``init`` MFs
    per input); refused when the data cannot determine its consequent parameters."""
    if isinstance(init, TSModel):
        model0 = init
        if model0.n_inputs != X.shape[1]:
            raise TSModelError(f"initial model has {model0.n_inputs} inputs, X has {X.shape[1]}")
    else:
        model0 = grid_initial_model(
            X, init, input_names=input_names, output_name=output_name, Ts=Ts
        )
    d = X.shape[1]
    n_par = model0.n_rules * (d + 1)
    if X.shape[0] < n_par:
        raise ConfigError(
            f"{X.shape[0]} training samples cannot determine {n_par} consequent parameters "
            f"({model0.n_rules} rules x {d + 1}); give more data or fewer MFs"
        )
    return model0


def _checking_design(
    check: tuple[ArrayLike, ArrayLike], d: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The checking data as the epochs read them: ``(y, X^T, [X^T; 1])``."""
    Xc, yc = _as_xy(check[0], check[1], "checking data")
    if Xc.shape[1] != d:
        raise ValueError(f"checking data have {Xc.shape[1]} inputs, training data {d}")
    XcT = np.ascontiguousarray(Xc.T)
    XcaT = np.vstack([XcT, np.ones((1, Xc.shape[0]))])
    return yc, XcT, XcaT


def _check_rmse(
    prem: _Premise,
    theta: NDArray[np.float64],
    yc: NDArray[np.float64],
    XcT: NDArray[np.float64],
    XcaT: NDArray[np.float64],
) -> float:
    """The model's RMSE on the checking data (the targets' units)."""
    hc, _ = prem.firing(XcT)
    yc_hat = theta @ _design(hc, XcaT)
    return float(np.sqrt(np.mean((yc - yc_hat) ** 2)))


def _premise_step(
    prem: _Premise,
    h: Any,
    zs: Any,
    f: NDArray[np.float64],
    yhat: NDArray[np.float64],
    e: NDArray[np.float64],
    ss: float,
    min_sigma: NDArray[np.float64],
) -> None:
    """One backward pass: the premise's centres and widths moved a step ``ss`` along the
    normalised gradient, the widths kept at least ``min_sigma``."""
    gc, gs = prem.gradient(h, zs, f, yhat, e)
    norm = math.sqrt(sum(float(g @ g) for g in gc) + sum(float(g @ g) for g in gs))
    if norm > 0:
        for i in range(len(gc)):
            prem.c[i] -= ss * gc[i] / norm
            prem.s[i] = np.maximum(prem.s[i] - ss * gs[i] / norm, min_sigma[i])
