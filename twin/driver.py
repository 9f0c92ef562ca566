"""PWM H-bridge driver model: counts -> terminal voltage (saturation and dead zone), faults.

MuJoCo's ``dcmotor`` takes a terminal voltage; the article's controller outputs PWM counts.  The
driver sits between them, in Python, because MuJoCo has no native PWM dead zone.  This module is
the one driver law: :func:`bridge_voltage` (one command), :func:`pwm_to_voltage` (a healthy
bridge, element by element) and :func:`drive_voltage` (the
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
    "bridge_voltage",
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


def bridge_voltage(u: float, supply: float, pwm_max: float, deadzone: float) -> float:
    """The driver law for one command: the terminal voltage (V) of a PWM command ``u`` (counts).

    ``u`` is clipped to ``[-pwm_max, pwm_max]`` (saturation); inside ``|u| <= deadzone`` the bridge
    stays off; above it the voltage rises linearly to the full ``supply`` (V) at ``|u| = pwm_max``:
    ``V = supply sign(u) max(min(|u|, pwm_max) - deadzone, 0) / (pwm_max - deadzone)``.

    Plain arithmetic on floats, the law's one definition: :func:`pwm_to_voltage` applies it
    element by element, and the plant's compiled latch (:mod:`twin.step_kernel`) compiles it.
    """
    mag = max(min(abs(u), pwm_max) - deadzone, 0.0)  # min(|u|, pwm_max) = |clip(u, ±pwm_max)|
    sign = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    return supply * sign * (mag / (pwm_max - deadzone))


#: :func:`bridge_voltage` over arrays (numpy broadcasting, element by element).
_BRIDGE = np.frompyfunc(bridge_voltage, 4, 1)


def pwm_to_voltage(pwm: ArrayLike, driver: DriverLike) -> NDArray[np.float64]:
    """Terminal voltage for PWM commands: :func:`bridge_voltage` of each.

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
    with np.errstate(invalid="ignore"):  # a NaN command gives NaN, as the formula does
        volts = np.asarray(
            _BRIDGE(u, driver.supply_voltage, driver.pwm_max, driver.deadzone), dtype=float
        )
    return volts[()] if volts.ndim == 0 else volts  # a number for a number, as numpy's ufuncs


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
