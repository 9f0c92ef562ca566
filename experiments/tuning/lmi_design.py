"""The knobs of the LMI-designed PDC (``pdc-lmi``) as a GWO decision vector.

Per joint: the decay rate as a fraction of the largest decay rate the LMIs reach on the joint's
robot TS model with the candidate's integral box (:func:`controllers.lmi_pdc.max_decay`, rule
loops: a certificate over the whole premise space), so every candidate is feasible by
construction, and the integral box ratio
``z_ratio`` (ticks); then per-joint ``ff_scale``, the dead-zone compensation (counts, shared)
and the Coulomb compensation (counts, per joint) — 9-D (:data:`PDC_LMI_SPACE`).  Each
candidate's gains are solved by :func:`controllers.lmi_pdc.design_lmi` (cached).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.lmi_pdc import LMIInfeasible, design_lmi, max_decay, robot_ts_model
from identification.ts_model import TSModel

__all__ = ["LMI_FIXED", "PDC_LMI_SPACE_BOUNDS", "lmi_kwargs", "lmi_params", "robot_models"]

#: (name, lower, upper) of the 9 knobs.
PDC_LMI_SPACE_BOUNDS: tuple[tuple[str, float, float], ...] = (
    ("q1_decay_frac", 0.05, 0.95),
    ("q1_z_ratio", 1.0, 100.0),
    ("q12_decay_frac", 0.05, 0.95),
    ("q12_z_ratio", 1.0, 100.0),
    ("q1_ff_scale", 0.5, 1.5),
    ("q12_ff_scale", 0.5, 1.5),
    ("deadzone", 0.0, 12.0),
    ("q1_coulomb", 0.0, 40.0),
    ("q12_coulomb", 0.0, 40.0),
)
#: Fixed settings of the law.
LMI_FIXED: dict[str, Any] = {
    "integral": True,
    "ff_state": "inverse",
    "deadzone_width": 1.0,
    "coulomb_velocity": 2.0,
}
JOINTS = ("q1", "q12")


def robot_models() -> list[TSModel]:
    """The shipped robot TS models of q1 and q12."""
    return [robot_ts_model(j) for j in JOINTS]


@lru_cache(maxsize=4096)
def _alpha_max(joint: str, z_ratio: float) -> float:
    return max_decay(robot_ts_model(joint), region="rules", z_ratio=z_ratio)


def _design_below(m: TSModel, decay: float, z_ratio: float) -> Any:
    """:func:`design_lmi` at ``decay``, or at the first of ``decay · 0.97^k`` the solver
    certifies (its feasibility is not exactly monotone in the decay rate near the bound)."""
    for k in range(40):
        try:
            return design_lmi(m, decay=decay * 0.97**k, z_ratio=z_ratio, region="rules")
        except LMIInfeasible:
            if k == 39:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def lmi_params(x: NDArray[np.float64], models: list[TSModel] | None = None) -> dict[str, Any]:
    """The design of one candidate: per joint decay, z_ratio, gains ``(2, r, 3)``, certificate."""
    ms = robot_models() if models is None else models
    x = np.asarray(x, dtype=float).ravel()
    gains, cert, decay = [], [], []
    for i, (j, m) in enumerate(zip(JOINTS, ms, strict=True)):
        z = float(x[2 * i + 1])
        amax = _alpha_max(j, z) if models is None else max_decay(m, region="rules", z_ratio=z)
        if amax <= 0.0:  # no decay rate at all: an infeasible candidate, scored as one
            raise LMIInfeasible(
                f"{j}: no decay rate > 0 satisfies the LMIs at z_ratio {z:g} (largest 0)"
            )
        a = float(x[2 * i]) * amax
        d = _design_below(m, a, z)
        gains.append(d.K)
        cert.append(d.to_dict() | {"max_decay": amax})
        decay.append(d.decay)
    return {
        "gains": np.stack(gains),
        "decay": decay,
        "z_ratio": [float(x[1]), float(x[3])],
        "ff_scale": [float(x[4]), float(x[5])],
        "deadzone": [float(x[6])] * 2,
        "coulomb": [float(x[7]), float(x[8])],
        "certificate": cert,
    }


def lmi_kwargs(X: NDArray[np.float64], f_dz: NDArray, f_c: NDArray) -> dict[str, Any]:
    """TrackingPDC arguments of a pack ``X (S, 9)`` or one candidate ``x (9,)``; the
    compensations scaled by the rows' twin factors ``f_dz``, ``f_c`` (``(S, 1)`` each)."""
    X = np.asarray(X, dtype=float)
    one = X.ndim == 1
    X = np.atleast_2d(X)
    K = np.stack([lmi_params(x)["gains"] for x in X])  # (S, 2, r, 3)
    out = {
        "gains": K,
        "ff_scale": X[:, 4:6],
        "deadzone": X[:, 6:7] * f_dz,
        "coulomb": X[:, 7:9] * f_c,
    }
    if one:
        out = {k: v[0] for k, v in out.items()}
    return out | LMI_FIXED
