"""PWM H-bridge driver model: counts -> terminal voltage (saturation and dead zone), faults.

MuJoCo's ``dcmotor`` takes a terminal voltage; the article's controller outputs PWM counts.  The
driver sits between them, in Python, because MuJoCo has no native PWM dead zone.  This module is
the one driver law: :func:`pwm_to_voltage` (a healthy bridge) and :func:`drive_voltage` (the
same with a drive fault or a supervisor's stop layered on it) serve every plant, one twin or a
batch of many, through :func:`driver_columns` (one driver, or one per twin as columns).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.config import DriverConfig

__all__ = [
    "DRIVE_NORMAL",
    "DRIVE_OPEN",
    "DRIVE_SHORT",
    "DriverColumns",
    "DriverLike",
    "drive_voltage",
    "driver_columns",
    "is_saturated",
    "pwm_to_voltage",
]

#: Drive modes of a motor's circuit (:meth:`twin.batch.BatchedPlant.set_drive`): the bridge
#: drives the winding; the winding is open (no current, so no torque and no back-EMF current);
#: the winding's terminals are shorted through ~0 ohm (0 V at the motor: the back-EMF drives the
#: braking current ``-K N qd / R``).
DRIVE_NORMAL, DRIVE_OPEN, DRIVE_SHORT = 0, 1, 2


class DriverLike(Protocol):
    """What the driver law reads: a :class:`~twin.config.DriverConfig` or :class:`DriverColumns`
    (values in counts and V, numbers or arrays that broadcast against the command)."""

    @property
    def supply_voltage(self) -> float | NDArray[np.float64]: ...  # pragma: no cover

    @property
    def pwm_max(self) -> float | NDArray[np.float64]: ...  # pragma: no cover

    @property
    def deadzone(self) -> float | NDArray[np.float64]: ...  # pragma: no cover


@dataclass(frozen=True)
class DriverColumns:
    """The drivers of the twins of a batch as columns, shape (nsim, 1): the fields of
    :class:`~twin.config.DriverConfig` the law reads, so twins with different drivers (a drawn
    dead zone) are one numpy call instead of one per twin (the same elementwise operations:
    the same bits as one call per twin)."""

    supply_voltage: NDArray[np.float64]
    pwm_max: NDArray[np.float64]
    deadzone: NDArray[np.float64]


def driver_columns(drivers: Sequence[DriverConfig]) -> DriverLike:
    """The one driver the law needs for these twins: the shared :class:`DriverConfig` when all
    are equal (numbers: the cheapest call), else their :class:`DriverColumns` (nsim, 1)."""
    first = drivers[0]
    if all(d == first for d in drivers):
        return first

    def col(name: str) -> NDArray[np.float64]:
        return np.array([float(getattr(d, name)) for d in drivers])[:, None]

    return DriverColumns(col("supply_voltage"), col("pwm_max"), col("deadzone"))


def pwm_to_voltage(pwm: ArrayLike, driver: DriverLike) -> NDArray[np.float64]:
    """Terminal voltage for a PWM command.

    ``u`` is clipped to ``[-pwm_max, pwm_max]`` (saturation); inside ``|u| <= deadzone`` the bridge
    stays off; above it the voltage rises linearly to the full supply at ``|u| = pwm_max``:
    ``V = V_s sign(u) max(min(|u|, pwm_max) - deadzone, 0) / (pwm_max - deadzone)``.

    Parameters
    ----------
    pwm : array_like
        Command in counts.
    driver : DriverConfig or DriverColumns
        Supply (V), full scale and dead zone (counts), or one driver per twin of a batch as
        columns that broadcast against ``pwm`` (:func:`driver_columns`).

    Returns
    -------
    ndarray
        Voltage in V, same shape as ``pwm``.
    """
    u = np.asarray(pwm, dtype=float)
    # min(|u|, pwm_max) is |clip(u, -pwm_max, pwm_max)| exactly, and the sign is u's
    mag = np.maximum(np.minimum(np.abs(u), driver.pwm_max) - driver.deadzone, 0.0)
    return driver.supply_voltage * np.sign(u) * (mag / (driver.pwm_max - driver.deadzone))


def drive_voltage(
    pwm_in: NDArray[np.float64],
    stuck: NDArray[np.float64],
    supply: NDArray[np.float64],
    mode: NDArray[np.int64],
    driver: DriverLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The PWM the bridge applies (counts) and the motor's terminal voltage (V), faults included.

    ``stuck`` (counts, NaN: not stuck) replaces the command where set (a bridge stuck at a
    duty); ``supply`` scales the bus (1: nominal, a sag below 1); a motor not in
    :data:`DRIVE_NORMAL` gets 0 V.  With no fault (NaN, 1, normal) the result is exactly
    :func:`pwm_to_voltage`'s.  Arrays (n_joints,) or (nsim, n_joints).
    """
    eff = np.where(np.isnan(stuck), pwm_in, stuck)
    volts = pwm_to_voltage(eff, driver) * supply
    return eff, np.where(mode != DRIVE_NORMAL, 0.0, volts)


def is_saturated(pwm: ArrayLike, driver: DriverLike) -> NDArray[np.bool_]:
    """True where the command reaches the driver's full scale, ``|u| >= pwm_max``.

    Counted at the driver's input, whichever layer clipped: a controller that clips its output at
    ``pwm_max`` itself delivers exactly ``pwm_max``, and the driver can give no more, so the tick
    is saturated (a strict ``>`` would never see it).
    """
    return np.abs(np.asarray(pwm, dtype=float)) >= driver.pwm_max
