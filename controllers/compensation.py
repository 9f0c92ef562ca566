"""Dead-zone and Coulomb compensation: the driver's dead-zone inverse and the rule that carries a
compensation tuned on one twin over to the twin a controller is told about.

One module for both, used by :class:`controllers.pid.PID`, :class:`controllers.tracking_pdc.
TrackingPDC`, their shipped factories and the coupled-twin tuning (no copy elsewhere).

Scaling rule
------------
The shipped compensations are stated for the reference twin :data:`COMPENSATION_REFERENCE`
(the nominal preset: PWM dead zone 6 counts, gearbox Coulomb friction 0.6 N·m).  A controller
told another twin scales them by ``(d / d_ref, c / c_ref)`` (:func:`compensation_scale`): ``d``
the told twin's dead zone (counts), ``c`` its Coulomb friction (N·m, 0 when friction is off).
For a batch of twins (:func:`scale_compensation` with one config per twin) the factors are
arrays over the leading twin axis, shape ``(n_twins, 1)``, so one batchable controller holds
per-twin compensations of shape ``(n_twins, n_joints)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.units import PWM_MAX

__all__ = [
    "COMPENSATION_REFERENCE",
    "compensation_factors",
    "compensation_scale",
    "deadzone_inverse",
    "scale_compensation",
]

#: Twin the shipped compensations are stated for (``twin.config.TwinConfig()``, the nominal
#: preset): PWM dead zone (counts) and gearbox Coulomb friction (N·m).
COMPENSATION_REFERENCE: dict[str, float] = {"deadzone_counts": 6.0, "coulomb_Nm": 0.6}


def deadzone_inverse(
    u: ArrayLike, deadzone: ArrayLike, width: float, pwm_max: float = PWM_MAX
) -> NDArray[np.float64]:
    """Pre-compensation of the driver's PWM dead zone (counts).

    twin.driver maps ``|u| > d`` to ``V ∝ (|u| − d)/(pwm_max − d)``; the inverse of that map for a
    wanted dead-zone-free ``u`` is ``sign(u) (d + |u| (pwm_max − d)/pwm_max)``, written as
    ``u (1 − d/pwm_max) + d · clip(u / width, −1, 1)``: exact for ``|u| ≥ width``, linear through
    zero inside (no chattering at ``u = 0``).
    """
    u = np.asarray(u, dtype=float)
    d = np.asarray(deadzone, dtype=float)
    return u * (1.0 - d / pwm_max) + d * np.clip(u / width, -1.0, 1.0)


def compensation_scale(
    twin_config: Any, reference: Mapping[str, float] | None = None
) -> tuple[float, float]:
    """Factors that carry a dead-zone and a Coulomb compensation tuned on the reference twin
    over to ``twin_config``: ``(d / d_ref, c / c_ref)``.

    ``d`` is the twin's PWM dead zone (counts) and ``c`` its gearbox Coulomb friction (N·m;
    0 when friction is disabled); ``reference`` defaults to :data:`COMPENSATION_REFERENCE`.
    ``twin_config=None`` means the reference twin itself: ``(1, 1)``.  A compensation is then
    ``value × factor``: zero on a twin without dead zone or friction, proportional elsewhere.

    Parameters
    ----------
    twin_config : TwinConfig or None
        The twin the controller is told it drives.
    reference : mapping, optional
        ``{"deadzone_counts": d_ref, "coulomb_Nm": c_ref}``, both > 0.

    Returns
    -------
    tuple of float
        ``(dead-zone factor, Coulomb factor)``, both >= 0.

    Raises
    ------
    ValueError
        A reference with a non-positive value, or a twin with a negative dead zone or friction.
    """
    ref = COMPENSATION_REFERENCE if reference is None else reference
    d_ref, c_ref = float(ref["deadzone_counts"]), float(ref["coulomb_Nm"])
    if not (d_ref > 0 and c_ref > 0):
        raise ValueError(
            f"compensation reference must have d_ref > 0 and c_ref > 0, got {dict(ref)}"
        )
    if twin_config is None:
        return 1.0, 1.0
    d = float(twin_config.driver.deadzone)
    c = float(twin_config.friction.coulomb) if twin_config.friction.enabled else 0.0
    if not (d >= 0 and c >= 0):
        raise ValueError(f"twin dead zone and Coulomb friction must be >= 0, got {d}, {c}")
    return d / d_ref, c / c_ref


def compensation_factors(
    twin_configs: Any, reference: Mapping[str, float] | None = None
) -> tuple[Any, Any]:
    """:func:`compensation_scale` of one twin (two floats) or of a sequence of twins (two
    arrays of shape ``(n_twins, 1)``, broadcasting over a twin axis)."""
    if twin_configs is None or not isinstance(twin_configs, Sequence):
        return compensation_scale(twin_configs, reference)
    f = np.array([compensation_scale(c, reference) for c in twin_configs], dtype=float)
    f = f.reshape(len(twin_configs), 2)
    return f[:, 0:1], f[:, 1:2]


def scale_compensation(
    deadzone: ArrayLike,
    coulomb: ArrayLike,
    twin_configs: Any,
    reference: Mapping[str, float] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A dead-zone and a Coulomb compensation (counts) carried over to the told twin(s).

    Parameters
    ----------
    deadzone, coulomb : array_like
        Compensations for the reference twin, e.g. per joint ``(n_joints,)`` or per row of a
        GWO pack ``(S, k)``.
    twin_configs : TwinConfig, sequence of TwinConfig or None
        The told twin (None: the reference twin, factor 1), or one per twin of a batch (then
        the result gains a leading twin axis: ``(n_twins, n_joints)`` from ``(n_joints,)``).
    reference : mapping, optional
        The twin the compensations were tuned for (default :data:`COMPENSATION_REFERENCE`).

    Returns
    -------
    tuple of ndarray
        ``(deadzone × d-factor, coulomb × c-factor)``.
    """
    f_dz, f_c = compensation_factors(twin_configs, reference)
    return (
        np.asarray(deadzone, dtype=float) * f_dz,
        np.asarray(coulomb, dtype=float) * f_c,
    )
