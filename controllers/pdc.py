"""Fuzzy Parallel Distributed Compensation (PDC) for a TS model (article §3.12, Eq. 28–32).

Rule ``i`` of the controller shares the premise of rule ``i`` of the TS model and holds a linear
state feedback ``K_i`` (per-rule Ackermann gains, :mod:`controllers.ackermann`); the global law
blends them with the model's normalised firing strengths ``h_i(z(k))`` (Eq. 29–31).

State, units and boundary
-------------------------
The state is the TS model's ``x(k) = [θ(k), θ(k−1)]`` in degrees and the command ``u(k)`` is in PWM
counts — the article's units.  :meth:`PDCController.compute` receives angles in rad (the twin's SI
side) and converts them with :mod:`twin.units`; it returns PWM counts, saturated at
``±pwm_limit`` (255).

The algebraic loop in the premise
---------------------------------
The article's premise is ``z(k) = (θ(k), θ(k−1), u(k))``: the firing strengths that define
``u(k)`` depend on ``u(k)`` itself.  Two ways to break the loop are offered (``premise_u``):

* ``"previous"`` (default): evaluate the premise with the last applied command ``u(k−1)``.  One
  evaluation per tick, no iteration; the control period (0.05 s) is short against the motion, so
  ``u`` changes little from tick to tick.
* ``"fixed_point"``: start from ``u(k−1)`` and iterate ``u ← sat(law(h(θ(k), θ(k−1), u)))``
  ``n_fixed_point`` times (Picard iteration).  When it converges the premise is consistent with
  the command actually applied; the iteration count is fixed so the cost per tick is bounded.

Control laws (``law``)
----------------------
The article states only the regulation law ``u(k) = −Σ h_i K_i x(k)`` (Eq. 29).  For tracking a
reference ``r`` two laws are provided:

* ``"article"``: the article's law on the tracking error ``e(k) = x(k) − x_r(k)`` with
  ``x_r(k) = [r(k), r(k−1)]``:  ``u = −Σ_j h_j K_j e``.  The affine terms ``c_i`` of the TS model
  and the moving reference are not compensated, so a tracking error remains that only high gains
  reduce.
* ``"feedforward"``: the same error feedback plus the blended model-inverse feed-forward

      u_ff = (r(k+1) − Σ h_i (a₁ᵢ r(k) + a₂ᵢ r(k−1) + cᵢ)) / Σ h_i bᵢ,

  so that, on the TS model and with ``h`` evaluated at the plant's premise, the error obeys
  exactly the PDC closed loop of Eq. 32, ``e(k+1) = Σ_i Σ_j h_i h_j (A_i − B_i K_j) e(k)``, whose
  stability :mod:`controllers.stability` checks.  Where the blended input gain
  ``Σ h_i bᵢ`` is smaller than ``b_min`` in magnitude it is replaced by ``±b_min`` (the article's
  model changes the sign of ``b`` between its θ-Neg and θ-Pos rules).  ``r(k+1)`` comes from a
  ``preview`` reference when one is given, else from linear extrapolation ``2 r(k) − r(k−1)``.

Anti-windup: neither law has an integrator, so there is no state to wind up; the saturated
command is what the premise memory ``u(k−1)`` stores (the value the plant received).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.ackermann import rule_gains
from identification.ts_model import TSModel
from twin.units import PWM_MAX, rad_to_deg

__all__ = ["LAWS", "PREMISES", "PDCController", "TSArrays", "ts_arrays"]

Law = Literal["article", "feedforward"]
Premise = Literal["previous", "fixed_point"]
LAWS: tuple[str, ...] = ("article", "feedforward")
PREMISES: tuple[str, ...] = ("previous", "fixed_point")


class _Preview(Protocol):
    def joint(self, t: NDArray[np.float64]) -> NDArray[np.float64]: ...


class TSArrays:
    """The numbers of a TS model that the PDC needs, in flat arrays (deg, PWM counts).

    Attributes
    ----------
    centers, sigmas : ndarray, shape (3, max_mf)
        Premise Gaussians reordered to ``(θ(k), θ(k−1), u(k))``.
    rules : ndarray of int, shape (r, 3)
        MF index of each of the three premise variables in every rule.
    a1, a2, b, c : ndarray, shape (r,)
        Consequent ``θ(k+1) = a₁ θ(k) + a₂ θ(k−1) + b u(k) + c`` per rule.
    A, B : ndarray, shapes (r, 2, 2), (r, 2, 1)
        Companion-form local models.
    """

    def __init__(self, model: TSModel) -> None:
        A, B, c = model.local_models()  # raises unless inputs are theta_k, theta_km1, u_k
        names = model.input_names
        order = [
            names.index(f"{model.output_signal}_k"),
            names.index(f"{model.output_signal}_km1"),
            names.index(f"{model.input_signal}_k"),
        ]
        self.model = model
        self.order = np.array(order)
        self.centers = np.ascontiguousarray(model.centers[order])
        self.sigmas = np.ascontiguousarray(model.sigmas[order])
        self.rules = np.ascontiguousarray(model.rules[:, order]).astype(np.int64)
        self.A, self.B = A, B
        self.a1 = np.ascontiguousarray(A[:, 0, 0])
        self.a2 = np.ascontiguousarray(A[:, 0, 1])
        self.b = np.ascontiguousarray(B[:, 0, 0])
        self.c = np.ascontiguousarray(c[:, 0])
        self.n_rules = model.n_rules

    def kernel_model(
        self,
    ) -> tuple[
        NDArray[Any],
        NDArray[Any],
        NDArray[Any],
        NDArray[Any],
        NDArray[Any],
        NDArray[Any],
        NDArray[Any],
    ]:
        """``(centers, sigmas, rules, a1, a2, b, c)``: the model as the compiled kernels take it."""
        return (self.centers, self.sigmas, self.rules, self.a1, self.a2, self.b, self.c)

    def firing(self, theta: float, theta1: float, u: float) -> NDArray[np.float64]:
        """Normalised firing strengths ``h(z)`` for ``z = (θ(k), θ(k−1), u)`` (deg, counts)."""
        x = np.empty(3)
        x[self.order] = (theta, theta1, u)
        return self.model.firing(x[None, :])[0]


def ts_arrays(model: TSModel) -> TSArrays:
    """Return the PDC view of ``model`` (see :class:`TSArrays`)."""
    return TSArrays(model)


class PDCController:
    """Fuzzy PDC state feedback for one or more joints, each with its own TS model and gains.

    Parameters
    ----------
    model : TSModel or sequence of TSModel
        The TS model of each joint's actuator (deg, PWM counts); one model is shared by all joints.
    gains : array_like, shape (r, 2) or (n_joints, r, 2)
        Per-rule gains ``K_i`` (PWM counts per degree), law ``u = −K_i x``.  A (r, 2) array with
        ``n_joints > 1`` is shared.
    n_joints : int, optional
        Number of joints; inferred from ``gains`` / ``model`` when omitted.
    law : {"feedforward", "article"}
        Tracking law (module docstring).
    premise_u : {"previous", "fixed_point"}
        How ``u(k)`` in the premise is resolved (module docstring).
    n_fixed_point : int
        Iterations for ``premise_u="fixed_point"``.
    pwm_limit : float
        Saturation in counts (default 255).
    b_min : float
        Floor on the magnitude of the blended input gain in the feed-forward (deg per count).
    Ts : float, optional
        Control period in s; needed with ``preview``.
    preview : object with ``joint(t) -> (n, n_joints)`` rad, optional
        The reference, for ``r(k+1)`` in the feed-forward law.
    """

    def __init__(
        self,
        model: TSModel | Sequence[TSModel],
        gains: ArrayLike,
        *,
        n_joints: int | None = None,
        law: Law = "feedforward",
        premise_u: Premise = "previous",
        n_fixed_point: int = 5,
        pwm_limit: float = PWM_MAX,
        b_min: float = 1e-2,
        Ts: float | None = None,
        preview: _Preview | None = None,
    ) -> None:
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; valid: {LAWS}")
        if premise_u not in PREMISES:
            raise ValueError(f"unknown premise_u {premise_u!r}; valid: {PREMISES}")
        if int(n_fixed_point) != n_fixed_point or n_fixed_point < 1:
            raise ValueError(f"n_fixed_point must be a positive integer, got {n_fixed_point}")
        if not (np.isfinite(pwm_limit) and pwm_limit > 0):
            raise ValueError(f"pwm_limit must be a positive count, got {pwm_limit}")
        if not (np.isfinite(b_min) and b_min > 0):
            raise ValueError(f"b_min must be positive, got {b_min}")
        if preview is not None and (Ts is None or not Ts > 0):
            raise ValueError("a preview reference needs the control period Ts > 0 (s)")
        K = np.asarray(gains, dtype=float)
        models = [model] if isinstance(model, TSModel) else list(model)
        if K.ndim == 2:
            nj = n_joints or len(models)
            K = np.broadcast_to(K, (nj, *K.shape)).copy()
        if K.ndim != 3 or K.shape[-1] != 2:
            raise ValueError(f"gains must have shape (r, 2) or (n_joints, r, 2), got {K.shape}")
        nj = K.shape[0]
        if n_joints is not None and n_joints != nj:
            raise ValueError(f"gains are for {nj} joints but n_joints={n_joints}")
        if len(models) == 1:
            models = models * nj
        if len(models) != nj:
            raise ValueError(f"{len(models)} models for {nj} joints")
        self.ts = [TSArrays(m) for m in models]
        for j, t in enumerate(self.ts):
            if K.shape[1] != t.n_rules:
                raise ValueError(
                    f"joint {j}: gains have {K.shape[1]} rules, the model has {t.n_rules}"
                )
        if not np.all(np.isfinite(K)):
            raise ValueError("gains must be finite")
        self.K = K
        self.n_joints = nj
        self.law: str = law
        self.premise_u: str = premise_u
        self.n_fixed_point = int(n_fixed_point)
        self.pwm_limit = float(pwm_limit)
        self.b_min = float(b_min)
        self.Ts = Ts
        self.preview = preview
        self.reset()

    @classmethod
    def from_poles(
        cls,
        model: TSModel | Sequence[TSModel],
        poles: ArrayLike,
        **kwargs: object,
    ) -> PDCController:
        """Build the controller from per-rule pole pairs via Ackermann.

        Parameters
        ----------
        model : TSModel or sequence of TSModel
        poles : array_like, shape (r, 2), (2 r,), (n_joints, r, 2) or (n_joints, 2 r)
            Pole pairs per rule (and joint), inside the open unit disc.
        **kwargs
            Passed to the constructor.
        """
        models = [model] if isinstance(model, TSModel) else list(model)
        p = np.asarray(poles)
        if p.ndim == 1 or (p.ndim == 2 and p.shape[-1] == 2 and len(models) == 1):
            p = p[None]
        if len(models) == 1:
            models = models * p.shape[0]
        if p.shape[0] != len(models):
            raise ValueError(f"{p.shape[0]} pole sets for {len(models)} joints")
        K = np.stack([_gains(m, p[j]) for j, m in enumerate(models)])
        return cls(models, K, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the past samples: the next tick takes θ(k−1) = θ(k), r(k−1) = r(k), u(k−1) = 0."""
        self._th1: NDArray[np.float64] | None = None
        self._r1: NDArray[np.float64] | None = None
        self._u1 = np.zeros(self.n_joints)
        self.last_firing = np.full((self.n_joints, self.ts[0].n_rules), np.nan)

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM command per joint (counts) for tick time ``t`` (s).

        Parameters
        ----------
        t : float
            Tick time in s.
        measurement : ndarray, shape (n_joints,)
            Measured joint angles in rad.
        reference : ndarray, shape (n_joints,)
            Reference joint angles in rad.
        """
        th = rad_to_deg(np.asarray(measurement, dtype=float).reshape(-1))
        r = rad_to_deg(np.asarray(reference, dtype=float).reshape(-1))
        if th.shape != (self.n_joints,) or r.shape != (self.n_joints,):
            raise ValueError(
                f"measurement and reference must have shape ({self.n_joints},), got "
                f"{th.shape} and {r.shape}"
            )
        th1 = th.copy() if self._th1 is None else self._th1
        r1 = r.copy() if self._r1 is None else self._r1
        if self.law == "feedforward":
            if self.preview is not None:
                assert self.Ts is not None
                rn = rad_to_deg(
                    np.asarray(self.preview.joint(np.array([t + self.Ts])), dtype=float)
                ).reshape(-1)[: self.n_joints]
            else:
                rn = 2.0 * r - r1
        else:
            rn = r
        u = np.empty(self.n_joints)
        for j in range(self.n_joints):
            u[j] = self._joint(j, th[j], th1[j], r[j], r1[j], rn[j], self._u1[j])
        self._th1, self._r1, self._u1 = th, r, u.copy()
        return u

    def _law(
        self, j: int, h: NDArray[np.float64], e: NDArray[np.float64], r: float, r1: float, rn: float
    ) -> float:
        ts = self.ts[j]
        u = -float(h @ self.K[j] @ e)
        if self.law == "feedforward":
            bbar = float(h @ ts.b)
            if abs(bbar) < self.b_min:
                bbar = self.b_min if bbar >= 0 else -self.b_min
            pred = float(h @ (ts.a1 * r + ts.a2 * r1 + ts.c))
            u += (rn - pred) / bbar
        return float(np.clip(u, -self.pwm_limit, self.pwm_limit))

    def _joint(
        self, j: int, th: float, th1: float, r: float, r1: float, rn: float, u_prev: float
    ) -> float:
        e = np.array([th - r, th1 - r1])
        u = u_prev
        n = self.n_fixed_point if self.premise_u == "fixed_point" else 1
        for _ in range(n):
            h = self.ts[j].firing(th, th1, u)
            u = self._law(j, h, e, r, r1, rn)
        self.last_firing[j] = h
        return u


def _gains(model: TSModel, poles: ArrayLike) -> NDArray[np.float64]:
    t = TSArrays(model)
    return rule_gains(t.A, t.B, poles)
