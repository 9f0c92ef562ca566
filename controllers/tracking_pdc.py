"""A tracking fuzzy PDC: TS-model inverse feed-forward, integral PDC feedback, compensations.

Per joint and control tick ``k`` (deg and PWM counts inside, rad at the boundary), with the
reference ``r`` and the measured angle ``θ``:

1. **Feed-forward, the full TS map inverted** (:func:`controllers.ts_inverse.invert_input`):
   ``u_ff`` solves ``f_TS(s(k), s(k−1), u_ff) = r(k+1)`` over ``u_ff ∈ [−255, 255]``, the
   premise's dependence on ``u`` included, where the state ``s`` is

   * ``ff_state="inverse"``: no separate feedback term: ``u`` solves
     ``f_TS(θ(k), θ(k−1), u) = r(k+1) + Σ_j h_j g_j x_a(k)`` with ``g_j`` the first row of rule
     j's designed closed loop ``A_a,j − B_a,j K_j`` (per-rule Ackermann gains below), ``h`` at
     ``(θ(k), θ(k−1), u(k−1))``.  On the TS model (no compensation terms, ``ff_scale = 1``) the
     tracking error then obeys EXACTLY ``e(k+1) = Σ_j h_j g_j x_a(k)`` wherever the
     map is invertible and the command unsaturated — no frozen-premise approximation, no cross
     terms ``G_ij``; with the same poles for every rule all ``g_j`` coincide and the error
     dynamics are one LTI system with the placed poles (certificate:
     :func:`controllers.stability.lti_certificate`);
   * ``ff_state="reference"``: the reference itself, ``s = r`` — the command that keeps
     the TS model on the reference; around it the error obeys the PDC closed loop (Eq. 32);
   * ``ff_state="measured"``: the measured angles, ``s = θ`` — the one-step model inverse
     (on the TS model alone a dead-beat tracker); the issue's literal reading.  Adding the PDC
     feedback on top of it double-counts the model: on the TS model the error then obeys
     ``e(k+1) ≈ −(Σ h b K) x_a``, which is unstable for the usual poles (round-off grows ~2× per
     tick; tested).  On the coupled twins, whose payload, friction and dead zone the model does
     not know, its extra loop gain can win on some twins (on the scenario set with the
     calibrated twin at 0 and 3 kg the ``inverse`` law tunes better and is shipped,
     ``docs/controllers.md`` §9) — a result of the twin, not a property the model certifies;
   * ``ff_state="none"``: no feed-forward (``u_ff = 0``), the article's regulation law on the
     tracking error.

   Where the map is not invertible the fallback of :func:`~controllers.ts_inverse.invert_input`
   (the ``u`` minimising ``|f − r(k+1)|`` on the bracket) is used; :attr:`TrackingPDC.fallback`
   counts those ticks.  ``ff_scale`` multiplies ``u_ff`` (1 = the model's own inverse; a value
   tuned on the twin measures the model-to-twin input-gain mismatch).
2. **Integral PDC feedback** on the augmented error state ``x_a(k) = [e(k), e(k−1), z(k)]``,
   ``e = θ − r`` (deg), ``z(k) = Σ_{m<k} e(m)`` (deg·ticks):
   ``v(k) = −Σ_j h_j(θ(k), θ(k−1), u(k−1)) K_j x_a(k)``, with per-rule gains ``K_j`` placed by
   Ackermann on the augmented local model of rule ``j`` (:func:`augmented_gains`):

       A_a = [[a₁, a₂, 0], [1, 0, 0], [1, 0, 1]],   B_a = [b, 0, 0]ᵀ,
       eig(A_a − B_a K_j) = the three requested poles.

   The pair is controllable iff ``b ≠ 0`` (``det [B, AB, A²B] = b³``); uncontrollable rules are
   refused.  ``integral=False`` drops ``z`` (2-state gains, the article's Eq. 34–35).  The
   integrator is frozen (conditional integration) while the command is saturated in the
   direction the error pushes: no wind-up.
3. **Compensations** (counts, added before saturation):

   * dead zone: the exact inverse of the driver's dead zone of width ``deadzone`` (twin.driver:
     ``V ∝ (|u| − d)/(255 − d)`` above ``d``): ``u ← u (1 − d/255) + d · clip(u / w, −1, 1)``
     with a linear blend of width ``w = deadzone_width`` counts around zero (no chattering);
   * Coulomb friction: ``+ coulomb · tanh(ṙ / v_c)`` with the reference velocity ``ṙ`` (deg/s,
     central difference of the preview reference) and ``v_c = coulomb_velocity`` (deg/s).

4. ``u = clip(u_ff · ff_scale + v + compensations, ±pwm_limit)``.

Broadcasting: every parameter and state has a leading batch shape allowed in front of the joint
axis, so one controller drives ``nsim`` twins of a :class:`twin.batch.BatchedPlant` (measurement
``(nsim, n_joints)``), each with its own gains (a GWO pack scored in one batch).

The TS model carries its sampling period; a controller run at another period is refused (the
consequents are per-sample coefficients).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, Protocol

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers import ts_inverse as _ts
from controllers.ackermann import CONTROLLABILITY_RTOL, PolePlacementError, check_poles
from controllers.article import ARTICLE_POLES, article_gains
from controllers.compensation import deadzone_inverse, scale_compensation
from controllers.preview import BlockPreview
from controllers.shipped import check_period, joint_columns, load_shipped
from controllers.ts_inverse import TSMap
from identification.ts_model import TSModel
from twin.units import PWM_MAX, rad_to_deg

__all__ = [
    "ARTICLE_POLES",
    "BLENDS",
    "FF_STATES",
    "TUNED_PDC_FILE",
    "TUNED_PDC_RULES_FILE",
    "TrackingPDC",
    "article_pdc",
    "augmented_gains",
    "augmented_models",
    "deadzone_inverse",
    "former_article_pdc",
    "load_tuned_pdc",
    "tuned_pdc",
    "tuned_pdc_rules",
]

FFState = Literal["inverse", "reference", "measured", "none"]
FF_STATES: tuple[str, ...] = ("inverse", "reference", "measured", "none")
Blend = Literal["input", "pdc"]
BLENDS: tuple[str, ...] = ("input", "pdc")
#: The shipped tuned parameters (``controllers/data/tuned_pdc.json``): one pole set per joint.
TUNED_PDC_FILE = "data/tuned_pdc.json"
#: The shipped per-rule design (``controllers/data/tuned_pdc_rules.json``).
TUNED_PDC_RULES_FILE = "data/tuned_pdc_rules.json"


class _Preview(Protocol):
    joint_names: tuple[str, ...]

    def joint(self, t: NDArray[np.float64]) -> NDArray[np.float64]: ...


def augmented_models(
    coef: ArrayLike, *, integral: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local (augmented) error models of every rule.

    Parameters
    ----------
    coef : array_like, shape (..., 4)
        ``(a₁, a₂, b, c)`` per rule (deg/deg, deg/count).
    integral : bool
        Add the integrator state ``z(k+1) = z(k) + e(k)``.

    Returns
    -------
    A : ndarray, shape (..., n, n)
    B : ndarray, shape (..., n)
        ``n = 3`` with the integrator, 2 without.
    """
    coef = np.asarray(coef, dtype=float)
    a1, a2, b = coef[..., 0], coef[..., 1], coef[..., 2]
    n = 3 if integral else 2
    A = np.zeros((*a1.shape, n, n))
    A[..., 0, 0], A[..., 0, 1], A[..., 1, 0] = a1, a2, 1.0
    if integral:
        A[..., 2, 0] = A[..., 2, 2] = 1.0
    B = np.zeros((*a1.shape, n))
    B[..., 0] = b
    return A, B


def augmented_gains(coef: ArrayLike, poles: ArrayLike, *, integral: bool = True) -> NDArray:
    """Ackermann gains of the (augmented) local models: ``eig(A − B K) = poles``.

    ``K = [0 … 0 1] C⁻¹ α(A)``, ``C = [B, AB, …]``, ``α(z) = Π (z − pₖ)`` (batched
    ``numpy.linalg.solve``).

    Parameters
    ----------
    coef : array_like, shape (..., r, 4)
        Rule coefficients ``(a₁, a₂, b, c)``.
    poles : array_like, shape (..., r, n) or broadcastable
        ``n = 3`` poles per rule with the integrator (2 without), inside the open unit disc,
        complex ones in conjugate pairs.
    integral : bool

    Returns
    -------
    ndarray, shape (..., r, n)
        Gains (counts per deg; the integral gain per deg·tick), law ``v = −K x_a``.

    Raises
    ------
    PolePlacementError
        Invalid poles, or a rule with ``b = 0`` (uncontrollable).
    """
    A, B = augmented_models(coef, integral=integral)
    n = A.shape[-1]
    p = check_poles(poles, n=n)
    shape = np.broadcast_shapes(A.shape[:-2], p.shape[:-1])
    A = np.broadcast_to(A, (*shape, n, n))
    B = np.broadcast_to(B, (*shape, n))
    p = np.broadcast_to(p, (*shape, n))
    cols = [B]
    for _ in range(n - 1):
        cols.append(np.einsum("...ij,...j->...i", A, cols[-1]))
    C = np.stack(cols, axis=-1)
    det = np.linalg.det(C)
    scale = np.prod([np.linalg.norm(c, axis=-1) for c in cols], axis=0)
    if np.any(~(np.abs(det) > CONTROLLABILITY_RTOL * scale)):
        raise PolePlacementError(
            "a rule's augmented model is not controllable (det [B, AB, A²B] = b³ = 0)"
        )
    coeffs = np.real(_poly(p))  # (..., n+1), leading 1
    # Horner on matrices: alpha = ((A + c1 I) A + c2 I) A + c3 I
    alpha = np.broadcast_to(np.eye(n), (*shape, n, n)) * 1.0
    for k in range(1, n + 1):
        alpha = alpha @ A + coeffs[..., k, None, None] * np.eye(n)
    X = np.linalg.solve(C, alpha)  # C^{-1} alpha(A)
    return np.ascontiguousarray(X[..., -1, :])


def _poly(p: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Monic polynomial coefficients of the roots on the last axis, shape (..., n + 1)."""
    out = np.ones((*p.shape[:-1], 1), dtype=complex)
    for k in range(p.shape[-1]):
        nxt = np.zeros((*p.shape[:-1], out.shape[-1] + 1), dtype=complex)
        nxt[..., :-1] += out
        nxt[..., 1:] -= out * p[..., k, None]
        out = nxt
    return out


class TrackingPDC:
    """Tracking fuzzy PDC for one or more joints, batchable over twins (module docstring).

    Parameters
    ----------
    model : TSModel or sequence of TSModel
        Actuator TS model per joint (deg, counts); one model may be shared.
    poles : array_like
        Per-rule poles, broadcast to ``(..., n_joints, r, n)`` (``n = 3`` with ``integral``):
        e.g. ``(3,)`` = the same three poles for every rule and joint, ``(n_joints, 3)`` per
        joint, ``(nsim, n_joints, 3)`` per twin.  Alternatively ``gains`` (not both).
    gains : array_like, optional
        Gains ``(..., n_joints, r, n)`` directly (counts per deg).
    n_joints : int
        Number of joints (default 2: q1, q12).
    Ts : float
        Control period (s); must equal the model's ``Ts`` when the model states one.
    reference : object with ``joint(t) -> (n, n_joints)`` rad
        Preview of the reference for ``r(k+1)`` and ``ṙ``; without it ``r(k+1) = 2r(k) − r(k−1)``
        and ``ṙ = (r(k) − r(k−1))/Ts``.
    integral : bool
        Integral action (augmented state).
    ff_state : {"inverse", "reference", "measured", "none"}
    ff_scale, deadzone, coulomb : array_like
        Feed-forward scale (1), dead-zone compensation (counts) and Coulomb compensation
        (counts), broadcast to ``(..., n_joints)``.
    deadzone_width, coulomb_velocity : float
        Blend width around zero (counts) and velocity scale of the Coulomb term (deg/s).
    pwm_limit : float
        Saturation (counts).
    joint : sequence of int, optional
        Which columns of the preview reference are this controller's joints (default all).
    """

    def __init__(
        self,
        model: TSModel | Sequence[TSModel],
        poles: ArrayLike | None = None,
        *,
        gains: ArrayLike | None = None,
        n_joints: int = 2,
        Ts: float,
        reference: _Preview | None = None,
        integral: bool = True,
        ff_state: FFState = "inverse",
        ff_scale: ArrayLike = 1.0,
        deadzone: ArrayLike = 0.0,
        coulomb: ArrayLike = 0.0,
        deadzone_width: float = 1.0,
        coulomb_velocity: float = 2.0,
        pwm_limit: float = PWM_MAX,
        joint: Sequence[int] | None = None,
        blend: Blend = "input",
        b_min: float = 1e-3,
    ) -> None:
        _check_blend_and_period(blend, b_min, ff_state, Ts)
        self.blend: str = blend
        self.b_min = float(b_min)
        self.tsmap = TSMap(model, n_joints=n_joints)
        _check_model_period(self.tsmap, Ts)
        limits = (
            ("deadzone_width", deadzone_width),
            ("coulomb_velocity", coulomb_velocity),
            ("pwm_limit", pwm_limit),
        )
        for name, v in limits:
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        self.n_joints = int(n_joints)
        self.Ts = float(Ts)
        self.integral = bool(integral)
        n = 3 if integral else 2
        coef = self.tsmap.coef  # (nj, r, 4)
        K = _rule_gains(self.tsmap, poles, gains, integral=integral)
        self.K = np.broadcast_to(K, (*K.shape[:-3], self.n_joints, self.tsmap.n_rules, n))
        # first rows of the rules' designed closed loops A_a - B_a K (for ff_state="inverse")
        A_a, _ = augmented_models(coef, integral=integral)
        self._rows = A_a[..., 0, :] - coef[..., 2:3] * self.K
        self.ff_state: str = ff_state
        self.ff_scale = np.asarray(ff_scale, dtype=float)
        self.deadzone = np.asarray(deadzone, dtype=float)
        self.coulomb = np.asarray(coulomb, dtype=float)
        if np.any(self.deadzone < 0) or np.any(self.deadzone >= pwm_limit):
            raise ValueError(f"deadzone compensation must be in [0, {pwm_limit}) counts")
        self.deadzone_width = float(deadzone_width)
        self.coulomb_velocity = float(coulomb_velocity)
        self.pwm_limit = float(pwm_limit)
        self.reference = reference
        self.joint = None if joint is None else np.asarray(joint, dtype=int)
        self._mode = FF_STATES.index(ff_state)
        self._grid = np.linspace(-self.pwm_limit, self.pwm_limit, 33)  # invert_input's default
        self._param_shape = np.broadcast_shapes(
            self.K.shape[:-2],
            self._rows.shape[:-2],
            self.ff_scale.shape,
            self.deadzone.shape,
            self.coulomb.shape,
            (self.n_joints,),
        )
        self._flat_cache: tuple[tuple[int, ...], tuple[NDArray[np.float64], ...]] | None = None
        self._settings = np.array(
            [
                self._mode,
                blend == "pdc",
                self.integral,
                self.b_min,
                self.deadzone_width,
                self.coulomb_velocity,
                self.pwm_limit,
            ],
            dtype=float,
        )
        self.reset()

    @property
    def closed_loop_rows(self) -> NDArray[np.float64]:
        """First rows of the rules' designed closed loops ``A_a - B_a K``, per joint and rule
        (what ``ff_state="inverse"`` inverts): READ ONLY."""
        return self._rows

    def counterfactual(self, *, compensation: bool, feedback: bool) -> TrackingPDC:
        """A shallow copy in the same state with the compensations (dead zone, Coulomb) and / or
        the feedback (the PDC gains, the error term of the inverse's target, the integrator)
        switched off; its state arrays are copied, so a tick computed on it leaves this one as
        is (the command decomposition of :mod:`experiments.command_parts`)."""
        cp = copy.copy(self)
        cp._state = None if self._state is None else self._state.copy()
        cp._flat_cache = None
        if not compensation:
            cp.deadzone = np.zeros_like(self.deadzone)
            cp.coulomb = np.zeros_like(self.coulomb)
        if not feedback:
            cp.K = np.zeros_like(self.K)
            cp._rows = np.zeros_like(self._rows)
            if cp._state is not None:
                cp._state[3] = 0.0
        return cp

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the past: ``θ(k−1) = θ(k)``, ``r(k−1) = r(k)``, ``u(k−1) = 0``, ``z = 0``."""
        self._th1: NDArray[np.float64] | None = None
        self._r1: NDArray[np.float64] | None = None
        self._u1: NDArray[np.float64] | None = None
        self._z: NDArray[np.float64] | None = None
        #: per element: θ(k−1), r(k−1), u(k−1), z(k) (deg, counts, deg·ticks), updated in place
        self._state: NDArray[np.float64] | None = None
        self._previews: BlockPreview | None = None
        #: the preview's block of ticks (rad) and its r(k+1) (deg) and r'(k) (deg/s), rows of ticks
        self._block: tuple[NDArray[np.float64], ...] | None = None
        self.fallback = 0  # ticks x joints x twins where the TS map was not invertible
        self.ticks = 0

    def use_preview(self, preview: Any) -> None:
        """Read ``r(t ± Ts)`` from ``preview`` (``around(t)``, rad; its ``reference`` this
        controller's) instead of sampling the reference: an outer loop that shifts the reference
        (:class:`controllers.admittance.AdmittanceController`) shifts the preview with it."""
        self._previews = preview

    def _preview(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``(r(k+1), ṙ(k))`` in deg and deg/s from the preview reference at ``t ± Ts``
        (:class:`controllers.preview.BlockPreview`: sampled for 64 ticks at once)."""
        if self.reference is None:
            return None
        pv = self._previews
        if pv is None or pv.reference is not self.reference:
            pv = self._previews = BlockPreview(self.reference, self.Ts, self.joint)
        block_at = getattr(pv, "block_at", None)
        at = block_at(t) if block_at is not None else None
        if at is None:  # off the tick grid, or a preview without blocks (a shifted one)
            q0, q1 = pv.around(t)
            q0, q1 = rad_to_deg(q0), rad_to_deg(q1)
            return q1, (q1 - q0) / (2 * self.Ts)  # r(k+1) (deg), r'(k) (deg/s)
        q, j = at  # the same element-wise formulas, once per block of ticks
        if self._block is None or self._block[0] is not q:
            q0, q1 = rad_to_deg(q[0]), rad_to_deg(q[1])
            self._block = (q, q1, (q1 - q0) / (2 * self.Ts))
        return self._block[1][j], self._block[2][j]

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts, shape of ``measurement``: ``(n_joints,)`` or ``(nsim, n_joints)``.

        The whole tick (firing, feed-forward inverse, feedback, compensations, saturation,
        conditional integration) is one compiled pass over the (twin, joint) elements
        (:func:`_tick`); the arithmetic is the module docstring's, in that order.

        Parameters
        ----------
        t : float
            Tick time (s).
        measurement : ndarray, shape (..., n_joints)
            Measured angles (rad).
        reference : ndarray, shape (n_joints,) or (..., n_joints)
            Reference angles (rad).
        """
        th = rad_to_deg(measurement)
        if th.shape[-1] != self.n_joints:
            raise ValueError(f"measurement must end with {self.n_joints} joints, got {th.shape}")
        shape = (
            th.shape
            if th.shape == self._param_shape
            else np.broadcast_shapes(th.shape, self._param_shape)
        )
        K, rows, P = self._flat_params(shape)
        n = P.shape[0]
        thf = (th if th.shape == shape else np.broadcast_to(th, shape)).reshape(n)
        r = rad_to_deg(reference)
        rf = self._elements(r, shape, n)
        S = self._state
        if S is None:  # theta(k-1) = theta(k), r(k-1) = r(k), u(k-1) = 0, z = 0
            S = self._state = np.zeros((4, n))
            S[0] = thf
            S[1] = np.broadcast_to(r, shape).reshape(n)
        pv = self._preview(t)
        if pv is None:  # r(k+1) = 2 r(k) - r(k-1), r'(k) = (r(k) - r(k-1)) / Ts
            r_all = np.broadcast_to(r, shape).reshape(n)
            rn, rdot = 2.0 * r_all - S[1], (r_all - S[1]) / self.Ts
        else:
            rn, rdot = self._elements(pv[0], shape, n), self._elements(pv[1], shape, n)
        nfb = _tick(
            *self.tsmap.kernel_arrays, K, rows, P, S, thf, rf, rn, rdot, self._settings, self._grid
        )
        self.fallback += int(nfb)
        self.ticks += 1
        return S[2].reshape(shape).copy()

    def _elements(self, a: NDArray[np.float64], shape: tuple[int, ...], n: int) -> NDArray:
        """``a`` over the elements: as is when it is one value per joint (the kernel reads
        element ``e`` at ``e % n_joints``), else broadcast to ``shape`` and flattened."""
        if a.shape == (self.n_joints,):
            return a
        return np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(n)

    def _flat_params(self, shape: tuple[int, ...]) -> tuple[NDArray[np.float64], ...]:
        """Gains, closed-loop rows, ff scale, dead-zone and Coulomb compensation broadcast to
        ``shape`` and flattened over the (twin, joint) elements (cached per shape)."""
        cache = self._flat_cache
        if cache is None or cache[0] != shape:
            n = int(np.prod(shape))
            R, ns = self.K.shape[-2:]

            def flat(a: NDArray[np.float64], tail: tuple[int, ...] = ()) -> NDArray[np.float64]:
                return np.ascontiguousarray(
                    np.broadcast_to(a, (*shape, *tail)), dtype=float
                ).reshape(n, *tail)

            rows = np.broadcast_to(self._rows, (*self._rows.shape[:-3], self.n_joints, R, ns))
            P = np.stack([flat(self.ff_scale), flat(self.deadzone), flat(self.coulomb)], axis=1)
            cache = self._flat_cache = (shape, (flat(self.K, (R, ns)), flat(rows, (R, ns)), P))
        return cache[1]


def _check_blend_and_period(blend: str, b_min: float, ff_state: str, Ts: float) -> None:
    """Refuse an unknown blend or feed-forward state, a non-positive ``b_min`` (deg per count)
    or control period ``Ts`` (s)."""
    if blend not in BLENDS:
        raise ValueError(f"unknown blend {blend!r}; valid: {BLENDS}")
    if not (np.isfinite(b_min) and b_min > 0):
        raise ValueError(f"b_min must be positive (deg per count), got {b_min}")
    if ff_state not in FF_STATES:
        raise ValueError(f"unknown ff_state {ff_state!r}; valid: {FF_STATES}")
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")


def _check_model_period(tsmap: TSMap, Ts: float) -> None:
    """Each TS model was identified at the controller's period ``Ts`` (s), or states none."""
    for m in tsmap.models:
        if m.Ts is not None and abs(m.Ts - Ts) > 1e-9 * Ts:
            raise ValueError(
                f"the TS model {m.name!r} was identified at Ts = {m.Ts} s but the controller "
                f"runs at Ts = {Ts} s: its per-sample coefficients do not apply; re-identify "
                "or resample the model at the run's period"
            )


def _rule_gains(
    tsmap: TSMap, poles: ArrayLike | None, gains: ArrayLike | None, *, integral: bool
) -> NDArray[np.float64]:
    """The rules' state-feedback gains ``(..., n_rules, n)``: given, or placed at ``poles``
    (one set for every rule, or one per rule) on the augmented rule models; finite."""
    n = 3 if integral else 2
    if (poles is None) == (gains is None):
        raise ValueError("give either poles or gains")
    if gains is None:
        p = np.asarray(poles)
        if p.shape[-1] != n:
            raise ValueError(f"{n} poles per rule expected (integral={integral}), got {p.shape}")
        if p.ndim == 1:
            p = p[None, None, :]
        elif p.ndim >= 2 and p.shape[-2] != tsmap.n_rules:
            p = p[..., None, :]  # same poles for every rule
        K = augmented_gains(tsmap.coef, p, integral=integral)
    else:
        K = np.asarray(gains, dtype=float)
        if K.shape[-2:] != (tsmap.n_rules, n):
            raise ValueError(f"gains must end with ({tsmap.n_rules}, {n}), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError("gains must be finite")
    return K


# ---------------------------------------------------------------------------- compiled tick
@numba.njit(cache=True)
def _tick(cen, ivar, rules, coef, K, rows, P, S, th, r, rn, rdot, settings, grid):
    """One control tick of :class:`TrackingPDC` for every (twin, joint) element ``e`` (joint
    ``e % n_joints``).

    ``P[e]`` = (ff_scale, dead-zone, Coulomb compensation); ``S[:, e]`` = (θ(k−1), r(k−1),
    u(k−1), z(k)), replaced in place by (θ(k), r(k), u(k), z(k+1)); ``r``, ``rn``, ``rdot`` hold
    one value per element or one per joint; ``settings`` = (mode: index in FF_STATES, pdc blend,
    integral, b_min, dead-zone blend width, Coulomb velocity, PWM limit).  Returns the number of
    elements where the TS map was not invertible.
    """  # pragma: no cover - compiled
    mode = int(settings[0])
    blend_pdc = settings[1] != 0.0
    integral = settings[2] != 0.0
    b_min, dz_width, cv, pwm = settings[3], settings[4], settings[5], settings[6]
    n = th.shape[0]
    nj = coef.shape[0]
    nr = coef.shape[1]
    ns = K.shape[2]
    EA = np.empty(nr)
    Y0 = np.empty(nr)
    EA2 = np.empty(nr)
    Y02 = np.empty(nr)
    h = np.empty(nr)
    hs = np.empty(nr)
    eu = np.empty(cen.shape[2])
    gv = np.empty(grid.shape[0])
    g = np.empty(ns)
    nfb = 0
    for e in range(n):
        j = e % nj
        re = r[e] if r.shape[0] == n else r[j]
        rne = rn[e] if rn.shape[0] == n else rn[j]
        rde = rdot[e] if rdot.shape[0] == n else rdot[j]
        th1e, r1e, u1e, ze = S[0, e], S[1, e], S[2, e], S[3, e]
        e0 = th[e] - re
        e1 = th1e - r1e
        _ts.prepare(cen, ivar, rules, coef, j, th[e], th1e, EA, Y0)
        _ts.firing(cen, ivar, rules, j, EA, u1e, h, eu)  # premise at (θ(k), θ(k−1), u(k−1))
        if mode == 0:  # inverse: f(θ, θ1, u) = r(k+1) + Σ h g x_a
            _blend(h, rows, e, g)
            target = rne + g[0] * e0 + g[1] * e1
            if integral:
                target = target + g[2] * ze
            uinv, ok, _ = _ts.invert_one(
                cen, ivar, rules, coef, j, EA, Y0, hs, eu, target, u1e, grid, gv, 40
            )
            if not ok:
                nfb += 1
            k_int = 0.0
            if integral:
                _, d = _ts.fval_dfdu(cen, ivar, rules, coef, j, EA, Y0, uinv, hs, eu)
                sg = 1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)
                k_int = -g[2] * sg
            u = uinv * P[e, 0]
        else:
            uff = 0.0
            if mode != 3:
                if mode == 1:  # reference state
                    _ts.prepare(cen, ivar, rules, coef, j, re, r1e, EA2, Y02)
                    uff, ok, _ = _ts.invert_one(
                        cen, ivar, rules, coef, j, EA2, Y02, hs, eu, rne, u1e, grid, gv, 40
                    )
                else:  # measured state
                    uff, ok, _ = _ts.invert_one(
                        cen, ivar, rules, coef, j, EA, Y0, hs, eu, rne, u1e, grid, gv, 40
                    )
                if not ok:
                    nfb += 1
            if blend_pdc:
                _blend(h, K, e, g)
            else:
                _blend_input_actions(h, coef, j, K, e, b_min, g)
            v = -(g[0] * e0 + g[1] * e1)
            if integral:
                v = v - g[2] * ze
            u = uff * P[e, 0] + v
            k_int = g[2] if integral else 0.0
        u = _compensate(u, P[e, 1], P[e, 2], dz_width, rde, cv, pwm)
        us = pwm if u > pwm else (-pwm if u < -pwm else u)
        if integral and _integrates(u, us, k_int, e0):
            S[3, e] = ze + e0
        S[0, e] = th[e]
        S[1, e] = re
        S[2, e] = us
    return nfb


@numba.njit(cache=True)
def _blend(h, M, e, g):
    """``g[q] = Σ_i h[i] M[e, i, q]``: element ``e``'s rule values blended by the firing
    strengths ``h``."""  # pragma: no cover - compiled
    nr = h.shape[0]
    for q in range(g.shape[0]):
        acc = 0.0
        for i in range(nr):
            acc += h[i] * M[e, i, q]
        g[q] = acc


@numba.njit(cache=True)
def _blend_input_actions(h, coef, j, K, e, b_min, g):
    """The rules' input actions ``b_i K_i`` blended, divided by the blended input gain (held at
    least ``b_min`` in magnitude), into ``g``."""  # pragma: no cover - compiled
    nr = h.shape[0]
    bbar = 0.0
    for i in range(nr):
        bbar += h[i] * coef[j, i, 2]
    if abs(bbar) < b_min:
        bbar = -b_min if bbar < 0.0 else b_min
    for q in range(g.shape[0]):
        acc = 0.0
        for i in range(nr):
            acc += h[i] * coef[j, i, 2] * K[e, i, q]
        g[q] = acc / bbar


@numba.njit(cache=True)
def _compensate(u, deadzone, coulomb, dz_width, rde, cv, pwm):
    """The command (counts) with the dead-zone inverse (blended over ``dz_width`` counts) and
    the Coulomb compensation (``tanh`` of the reference speed ``rde`` over ``cv``), before the
    saturation at ``pwm``."""  # pragma: no cover - compiled
    c = u / dz_width
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    u = u * (1.0 - deadzone / pwm) + deadzone * c
    return u + coulomb * math.tanh(rde / cv)


@numba.njit(cache=True)
def _integrates(u, us, k_int, e0):
    """Conditional integration: the integrator holds only while the command saturates
    (``u != us``) and the integral action ``-k_int e0`` would push it further."""
    # pragma: no cover - compiled
    push = -k_int * e0
    sp = 1.0 if push > 0.0 else (-1.0 if push < 0.0 else 0.0)
    su = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    return not (u != us and sp == su)


# ---------------------------------------------------------------------------- shipped tuning
def load_tuned_pdc(
    path: str | Path | None = None, *, default_file: str = TUNED_PDC_FILE
) -> dict[str, Any]:
    """The tuned PDC parameters (JSON written by ``rehabtwin tune coupled``).

    Parameters
    ----------
    path : path, optional
        Default the shipped ``default_file``.
    default_file : str
        Package-relative shipped file: :data:`TUNED_PDC_FILE` (poles per joint) or
        :data:`TUNED_PDC_RULES_FILE` (poles per rule).
    """
    return load_shipped(
        path, default_file=default_file, fmt="rehabtwin.tuned_pdc/1", what="tuned-PDC"
    )


def _joint_columns(reference: Any, joint_names: Sequence[str]) -> list[int] | None:
    if reference is None or tuple(getattr(reference, "joint_names", ())) == tuple(joint_names):
        return None
    ref_names = list(getattr(reference, "joint_names", ()))
    try:
        return [ref_names.index(j) for j in joint_names]
    except ValueError:
        raise ValueError(f"reference joints {ref_names} lack some of {list(joint_names)}") from None


def article_pdc(
    *,
    Ts: float,
    reference: _Preview | None = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    model: TSModel | None = None,
    twin_config: Any = None,
    reading: str | None = None,
    **overrides: Any,
) -> Any:
    """The article's PDC (``pdc-article``) under a reading of its law, batchable.

    ``u = −σ Σ_j h_j(z) K_j x`` with the article's per-joint gain blocks (:data:`ARTICLE_POLES`)
    and the conventions of ``reading`` (:mod:`controllers.article_readings`: mounting and gain
    sign per joint, error sign, premise, affine terms, drive, single-actuator gains); default
    :data:`controllers.article_readings.BEST_READING`, the reading of the printed numbers that
    the reading study (``rehabtwin readings``) ranks first.  ``twin_config`` is accepted for the
    registry's factory signature and not used; ``overrides``: ``pwm_limit``.
    """
    from controllers.article_readings import BEST_READING, ReadingPDC

    return ReadingPDC(
        BEST_READING if reading is None else reading,
        Ts=Ts,
        joint_names=tuple(joint_names),
        reference=reference,
        model=model,
        joint=_joint_columns(reference, joint_names),
        **overrides,
    )


def former_article_pdc(
    *,
    Ts: float,
    reference: _Preview | None = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    model: TSModel | None = None,
    **overrides: Any,
) -> TrackingPDC:
    """The plain reading ``M++_K++_E+_u1_A0_clip_t6`` of the article's law, a :class:`TrackingPDC`.

    ``u = −Σ_j h_j(θ(k), θ(k−1), u(k−1)) K_j [e(k), e(k−1)]``, no feed-forward, no integrator,
    Eq. 29's blend — the same law as ``PDCController(law="article")`` (tested equal) and as
    that reading of :class:`controllers.article_readings.ReadingPDC` (tested equal).
    """
    m = TSModel.article() if model is None else model
    K = article_gains(joint_names, m)  # an ArticlePolesError (a ValueError) names valid joints
    kwargs: dict[str, Any] = dict(
        integral=False, ff_state="none", blend="pdc", joint=_joint_columns(reference, joint_names)
    )
    kwargs.update(overrides)
    return TrackingPDC(m, gains=K, n_joints=len(joint_names), Ts=Ts, reference=reference, **kwargs)


def tuned_pdc(
    *,
    Ts: float,
    reference: _Preview | None = None,
    joint_names: Sequence[str] = ("q1", "q12"),
    model: TSModel | None = None,
    path: str | Path | None = None,
    twin_config: Any = None,
    default_file: str = TUNED_PDC_FILE,
    **overrides: Any,
) -> TrackingPDC:
    """The tracking PDC with the parameters tuned on the coupled twin (shipped data).

    The poles in the file are per joint (``(n_joints, 3)``: every rule the same poles, the
    shipped ``pdc``) or per rule and joint (``(n_joints, r, 3)``: :func:`tuned_pdc_rules`).

    Parameters
    ----------
    Ts : float
        Control period (s); must equal the period the data was tuned at.
    reference : object, optional
        Preview reference (rad).
    joint_names : sequence of str
        Joints to control (``("q1", "q12")``, or one of them).
    model : TSModel, optional
        Default the article's TS model.
    path : path, optional
        Another tuned-PDC JSON file.
    twin_config : TwinConfig, optional
        The twin driven.  When the file records a ``compensation_reference`` (the twin its
        compensations were tuned for), ``deadzone`` and ``coulomb`` are scaled by
        :func:`controllers.compensation.scale_compensation` (the twin's dead zone and Coulomb
        friction over the reference's); ``None`` = the reference twin; a sequence (one told
        config per twin of a batch) gives per-twin compensations.  Older files: not used.
    default_file : str
        The shipped file read when ``path`` is None.
    **overrides
        Constructor arguments that replace the shipped ones.
    """
    data = load_tuned_pdc(path, default_file=default_file)
    check_period(data, Ts, what="tuned PDC")
    params = data["params"]
    cols = joint_columns(data, joint_names, what="tuned PDC")

    def per_joint(key: str) -> NDArray[np.float64]:
        return np.asarray(params[key], dtype=float)[cols]

    kwargs: dict[str, Any] = dict(
        poles=per_joint("poles"),
        n_joints=len(cols),
        Ts=Ts,
        reference=reference,
        integral=bool(params["integral"]),
        ff_state=params["ff_state"],
        ff_scale=per_joint("ff_scale"),
        deadzone=per_joint("deadzone"),
        coulomb=per_joint("coulomb"),
        deadzone_width=float(params["deadzone_width"]),
        coulomb_velocity=float(params["coulomb_velocity"]),
    )
    if "compensation_reference" in data:
        kwargs["deadzone"], kwargs["coulomb"] = scale_compensation(
            kwargs["deadzone"], kwargs["coulomb"], twin_config, data["compensation_reference"]
        )
    kwargs["joint"] = _joint_columns(reference, joint_names)
    kwargs.update(overrides)
    m = TSModel.article() if model is None else model
    return TrackingPDC(m, **kwargs)


def tuned_pdc_rules(**kwargs: Any) -> TrackingPDC:
    """The tracking PDC with per-rule poles (the article's design: each rule its own Ackermann
    gains of the augmented model) tuned on the coupled twins, ``pdc-rules``
    (``controllers/data/tuned_pdc_rules.json``); the arguments are :func:`tuned_pdc`'s."""
    kwargs.setdefault("default_file", TUNED_PDC_RULES_FILE)
    return tuned_pdc(**kwargs)
