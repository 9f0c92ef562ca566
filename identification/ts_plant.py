"""A :class:`twin.protocols.Plant` driven by a TS fuzzy NARX model (what the article simulated).

The model works in the article's units (deg, PWM counts); this adapter converts at the boundary:
:meth:`TSPlant.measure` returns rad, :meth:`TSPlant.apply` takes PWM counts and saturates them at
``+-PWM_MAX``.

A discrete-time model holds at the period it was identified at, and only there.  The plant's
:attr:`TSPlant.timestep` is that period; one control tick is one model sample.  A run at another
period is refused, twice over: the constructor refuses a ``Ts`` other than the model's, and
:meth:`TSPlant.advance` refuses more than one sample per call (a loop at ``k * Ts`` would
otherwise step the model ``k`` samples per tick, silently running a different experiment).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from identification.ts_model import TSModel, TSModelError
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.units import PWM_MAX, deg_to_rad, rad_to_deg

__all__ = ["TSPlant", "check_period"]

#: Relative tolerance when comparing two sampling periods.
PERIOD_RTOL: float = 1e-9


def check_period(model: TSModel, Ts: float) -> None:
    """Refuse to run ``model`` at a period ``Ts`` (s) other than the one it was identified at.

    A model without ``Ts`` (unknown period) accepts any.

    Raises
    ------
    TSModelError
        Naming both periods and what to do instead.
    """
    if model.Ts is None:
        return
    if abs(float(Ts) - model.Ts) > PERIOD_RTOL * model.Ts:
        raise TSModelError(
            f"TS model {model.name or '<unnamed>'!r} was identified at Ts = {model.Ts:g} s; this "
            f"run asks for Ts = {float(Ts):g} s. Its coefficients (poles, per-sample gains) hold "
            f"at {model.Ts:g} s only: run at Ts = {model.Ts:g} s, or identify a TS model at "
            f"{float(Ts):g} s (rehabtwin identify table3 --ts {float(Ts):g})"
        )


class TSPlant:
    """One joint driven by a TS NARX model (any output/input lags).

    Parameters
    ----------
    model : TSModel, optional
        A NARX model in deg / PWM counts; default :meth:`TSModel.article`.
    Ts : float, optional
        The run's control period in s.  It must equal the model's ``Ts`` when the model has one;
        a model without ``Ts`` takes it.  Default: the model's ``Ts``, else
        ``twin.constants.ARTICLE_TS_ASSUMED_S`` (the article's assumed 0.025 s).
    joint_name : str
        Name of the joint (default ``"q1"``).
    pwm_limit : float
        Saturation of the command in counts (default ``PWM_MAX`` = 255).
    direction : int
        The actuator's mounting on the joint, +1 (default: the model's angle is the joint
        angle) or −1 (a mirrored actuator: the joint is ``−θ_model`` and the model receives
        ``−u`` of a joint-frame command ``u``, so a positive command turns the joint
        positively either way, as on the MuJoCo twin).  The model is not odd-symmetric, so the
        mounting matters here: ``controllers.article_readings`` readings ``M−`` assume it.

    Notes
    -----
    Raises :class:`TSModelError` when ``Ts`` differs from the model's period.

    The state is the model's output history in deg.  Before the first command the input history
    is zero (motor off).  The measured angle equals the model output (no encoder model: the TS
    model was identified from encoder data already).
    """

    def __init__(
        self,
        model: TSModel | None = None,
        *,
        Ts: float | None = None,
        joint_name: str = "q1",
        pwm_limit: float = PWM_MAX,
        direction: int = 1,
    ) -> None:
        if direction not in (1, -1):
            raise TSModelError(f"direction must be +1 or -1 (actuator mounting), got {direction!r}")
        self.direction = int(direction)
        self.model = TSModel.article() if model is None else model
        self._regs = self.model.regressors()  # raises for non-NARX models
        ts = Ts if Ts is not None else self.model.Ts
        ts = ARTICLE_TS_ASSUMED_S if ts is None else float(ts)
        if not (math.isfinite(ts) and ts > 0):
            raise TSModelError(f"Ts must be a positive number of seconds, got {ts}")
        check_period(self.model, ts)
        if not (math.isfinite(pwm_limit) and pwm_limit > 0):
            raise TSModelError(f"pwm_limit must be a positive count, got {pwm_limit}")
        self.timestep: float = ts
        self.joint_names: tuple[str, ...] = (str(joint_name),)
        self.pwm_limit = float(pwm_limit)
        self._ny = self.model.output_order
        self._nu = max(self.model.input_order, 1)
        self.reset()

    def mount(self, direction: int) -> None:
        """Mount the model on the joint with ``direction`` (+1 / −1, see the class docstring)
        and reset."""
        if direction not in (1, -1):
            raise TSModelError(f"direction must be +1 or -1 (actuator mounting), got {direction!r}")
        self.direction = int(direction)
        self.reset()

    def check_control_period(self, Ts: float) -> None:
        """Refuse a control period other than the model's (called by :class:`twin.loop.ClosedLoop`).

        Raises
        ------
        TSModelError
            Naming both periods (instead of the loop's generic "not a whole multiple").
        """
        if abs(float(Ts) - self.timestep) > PERIOD_RTOL * self.timestep:
            name = self.model.name or "<unnamed>"
            raise TSModelError(
                f"TS model {name!r} runs at Ts = {self.timestep:g} s (one model sample per "
                f"control tick); this run asks for Ts = {float(Ts):g} s. A discrete-time model "
                f"holds at its own period only: run at Ts = {self.timestep:g} s, or identify a "
                f"TS model at {float(Ts):g} s (rehabtwin identify table3 --ts {float(Ts):g})"
            )

    def reset(self, q0: NDArray[np.float64] | None = None) -> None:
        """Rest at ``q0`` (rad; default 0) with zero input history."""
        th = 0.0 if q0 is None else float(rad_to_deg(np.asarray(q0, dtype=float).reshape(-1)[0]))
        th *= self.direction
        if not math.isfinite(th):
            raise TSModelError(f"q0 must be finite, got {q0}")
        self._y = np.full(self._ny, th)  # chronological, last = theta(k)
        self._u = np.zeros(self._nu)  # chronological, last = u(k)
        self._pwm = 0.0

    def measure(self) -> NDArray[np.float64]:
        """Joint angle ``theta(k)`` in rad, shape (1,)."""
        return deg_to_rad(np.array([self.direction * self._y[-1]]))

    def apply(self, pwm: NDArray[np.float64]) -> None:
        """Latch the PWM command (counts), saturated at ``+-pwm_limit``."""
        p = np.asarray(pwm, dtype=float).reshape(-1)
        if p.size != 1 or not math.isfinite(p[0]):
            raise TSModelError(f"pwm must be one finite count for joint {self.joint_names[0]!r}")
        self._pwm = float(np.clip(p[0], -self.pwm_limit, self.pwm_limit))
        self._u[-1] = self.direction * self._pwm

    def advance(self, nstep: int) -> None:
        """Advance one model sample (``nstep = 1``; 0 does nothing) with the latched command held.

        Raises
        ------
        TSModelError
            For ``nstep > 1``: the control loop runs at ``nstep`` times the model's period, and
            stepping the model several samples per tick would run another experiment silently.
        """
        if int(nstep) != nstep or nstep < 0:
            raise TSModelError(f"nstep must be a non-negative integer, got {nstep}")
        if nstep > 1:
            raise TSModelError(
                f"TS model {self.model.name or '<unnamed>'!r} runs one sample "
                f"({self.timestep:g} s) per control tick; the loop asked for {int(nstep)} "
                f"samples per tick (Ts = {int(nstep) * self.timestep:g} s). A discrete-time "
                f"model holds at its own period only: run at Ts = {self.timestep:g} s or use a "
                "model identified at the run's period"
            )
        x = np.empty((1, self.model.n_inputs))
        for _ in range(int(nstep)):
            for i, (sig, lag) in enumerate(self._regs):
                if sig == self.model.output_signal:
                    x[0, i] = self._y[-1 - lag]
                else:
                    x[0, i] = self._u[-1 - lag]
            y_next = float(self.model.predict(x)[0])
            if not math.isfinite(y_next):
                raise FloatingPointError("TS model output became non-finite")
            self._y = np.roll(self._y, -1)
            self._y[-1] = y_next
            self._u = np.roll(self._u, -1)
            self._u[-1] = self.direction * self._pwm

    def readouts(self) -> dict[str, NDArray[np.float64]]:
        """Channels ``q`` and ``q_meas`` (rad) and ``pwm`` (counts), each shape (1,)."""
        q = self.measure()
        return {"q": q, "q_meas": q.copy(), "pwm": np.array([self._pwm])}
