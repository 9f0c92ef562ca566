"""PWM H-bridge driver model: counts -> terminal voltage (saturation and dead zone).

MuJoCo's ``dcmotor`` takes a terminal voltage; the article's controller outputs PWM counts.  The
driver sits between them, in Python, because MuJoCo has no native PWM dead zone.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.config import DriverConfig


def pwm_to_voltage(pwm: ArrayLike, driver: DriverConfig) -> NDArray[np.float64]:
    """Terminal voltage for a PWM command.

    ``u`` is clipped to ``[-pwm_max, pwm_max]`` (saturation); inside ``|u| <= deadzone`` the bridge
    stays off; above it the voltage rises linearly to the full supply at ``|u| = pwm_max``.

    Parameters
    ----------
    pwm : array_like
        Command in counts.
    driver : DriverConfig
        Supply, full scale and dead zone (or an object with those three fields as arrays that
        broadcast against ``pwm``: one driver per twin of a batch, the same operations).

    Returns
    -------
    ndarray
        Voltage in V, same shape as ``pwm``.
    """
    u = np.clip(np.asarray(pwm, dtype=float), -driver.pwm_max, driver.pwm_max)
    span = driver.pwm_max - driver.deadzone
    mag = np.maximum(np.abs(u) - driver.deadzone, 0.0) / span
    return driver.supply_voltage * np.sign(u) * mag


def is_saturated(pwm: ArrayLike, driver: DriverConfig) -> NDArray[np.bool_]:
    """True where the command reaches the driver's full scale, ``|u| >= pwm_max``.

    Counted at the driver's input, whichever layer clipped: a controller that clips its output at
    ``pwm_max`` itself delivers exactly ``pwm_max``, and the driver can give no more, so the tick
    is saturated (a strict ``>`` would never see it).
    """
    return np.abs(np.asarray(pwm, dtype=float)) >= driver.pwm_max
