"""The plant's per-tick bookkeeping in compiled passes: the healthy driver's latch, the encoder's
count, and the state check after stepping.

Each function is the numpy formula it replaces written element by element in the same order of
operations (IEEE arithmetic gives the same bits; tested equal in ``tests/test_step_kernel.py``):

* :func:`latch` -- the driver law of the commands (no drive fault; :func:`twin.driver.
  bridge_voltage` compiled: the law's one definition), written into the motors' controls with
  their mounting sign: ``ctrl = dir * V``;
* :func:`encoder_angles` -- :func:`twin.encoder.quantize` of ``dir * qpos``;
* :func:`state_check` -- MuJoCo's warning counters unchanged and every position and velocity
  finite (what :meth:`twin.batch.BatchedPlant.advance` checks after stepping).

They cost one call each (about 1 us) instead of the 8-15 small numpy operations of the formulas
(3-4 us each); imported on a plant's first command or step (numba's import is not paid by a
process that only poses a plant).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from twin.driver import bridge_voltage

__all__ = ["encoder_angles", "latch", "state_check"]

#: The driver law (:func:`twin.driver.bridge_voltage`, its one definition) compiled.
_bridge = numba.njit(cache=True, inline="always")(bridge_voltage)


@numba.njit(cache=True)
def latch(u, pwm_in, pwm, ctrl, actuators, direction, supply, pwm_max, deadzone):
    """Latch PWM commands ``u`` (counts, (nsim, n_joints)) of healthy drivers.

    Copies ``u`` into ``pwm_in`` and ``pwm`` and writes each motor's terminal voltage,
    ``supply sign(u) max(min(|u|, pwm_max) - deadzone, 0) / (pwm_max - deadzone)`` (V), times
    its mounting sign ``direction`` into ``ctrl[:, actuators]``; ``supply``, ``pwm_max`` and
    ``deadzone`` are per twin, (nsim,).  Returns False, writing nothing, if a command is not
    finite.
    """
    nsim, nj = u.shape  # pragma: no cover - compiled
    for i in range(nsim):
        for j in range(nj):
            if not math.isfinite(u[i, j]):
                return False
    for i in range(nsim):
        for j in range(nj):
            x = u[i, j]
            pwm_in[i, j] = x
            pwm[i, j] = x
            volts = _bridge(x, supply[i], pwm_max[i], deadzone[i])
            ctrl[i, actuators[j]] = direction[i, j] * volts
    return True


@numba.njit(cache=True)
def encoder_angles(qpos, qadr, direction, resolution):
    """The angles (rad) the encoders report, (nsim, n_joints): ``floor(a / res + 1e-9) res`` of
    ``a = direction * qpos[:, qadr]``, ``res`` = ``resolution[i]`` (rad per count; 0: the angle
    unchanged)."""
    nsim = qpos.shape[0]  # pragma: no cover - compiled
    nj = qadr.shape[0]
    out = np.empty((nsim, nj))
    for i in range(nsim):
        res = resolution[i]
        for j in range(nj):
            a = direction[i, j] * qpos[i, qadr[j]]
            out[i, j] = a if res == 0.0 else math.floor(a / res + 1e-9) * res
    return out


@numba.njit(cache=True)
def state_check(counts, seen, qpos, qvel):
    """0 if every warning counter equals ``seen`` and the state is finite; 1 if a counter
    changed; 2 if a position or velocity is not finite (counters checked first)."""
    for i in range(counts.shape[0]):  # pragma: no cover - compiled
        if counts[i] != seen[i]:
            return 1
    for i in range(qpos.shape[0]):
        for j in range(qpos.shape[1]):
            if not math.isfinite(qpos[i, j]):
                return 2
        for j in range(qvel.shape[1]):
            if not math.isfinite(qvel[i, j]):
                return 2
    return 0
