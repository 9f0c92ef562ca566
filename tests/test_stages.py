"""The tick stages (twin.stages): call order, mid-tick latch and interrupts, record channels."""

from __future__ import annotations

import numpy as np
import pytest

from twin.loop import ClosedLoop, run_closed_loop
from twin.stages import TickStage, segments


class _Plant:
    """A unit-mass double integrator per joint, explicit Euler at 1 ms: qd += u dt, q += qd dt."""

    joint_names = ("q1",)
    timestep = 0.001

    def __init__(self) -> None:
        self.log: list[tuple[str, float]] = []
        self.reset()

    def reset(self, q0=None) -> None:
        self.q = np.zeros(1) if q0 is None else np.array(q0, dtype=float)
        self.qd = np.zeros(1)
        self.u = np.zeros(1)
        self.steps = 0

    def measure(self):
        return self.q.copy()

    def apply(self, pwm) -> None:
        self.u = np.array(pwm, dtype=float)
        self.log.append(("apply", self.steps))

    def advance(self, nstep: int) -> None:
        for _ in range(nstep):
            self.qd = self.qd + self.u * self.timestep
            self.q = self.q + self.qd * self.timestep
            self.steps += 1

    def readouts(self):
        return {"q": self.q.copy(), "pwm": self.u.copy()}


class _Ref:
    joint_names = ("q1",)

    def joint(self, t):
        return np.zeros((len(np.atleast_1d(t)), 1))


class _Const:
    def __init__(self, value: float) -> None:
        self.value = value

    def reset(self) -> None:
        pass

    def compute(self, t, y, r):
        return np.full(1, self.value)


class _Offset(TickStage):
    name = "offset"

    def __init__(self, dy: float, du: float) -> None:
        self.dy, self.du, self.seen = dy, du, []

    def measure(self, k, t, y):
        return y + self.dy

    def command(self, k, t, y, u):
        self.seen.append(float(y[0]))
        return u + self.du


class _Delay(TickStage):
    name = "delay"

    def __init__(self, j: int) -> None:
        self.j = j

    def latch_step(self, k, nstep):
        return self.j


class _Tap(TickStage):
    name = "tap"

    def __init__(self, at: tuple[int, ...]) -> None:
        self.at, self.calls = at, []

    def interrupts(self, k, nstep):
        return self.at

    def on_interrupt(self, k, j, plant):
        self.calls.append((k, j, plant.steps))


def test_stages_transform_measurement_then_command_in_order():
    a, b = _Offset(0.5, 1.0), _Offset(0.25, 2.0)
    rec = run_closed_loop(_Plant(), _Const(10.0), _Ref(), duration=0.003, Ts=0.001, stages=[a, b])
    assert np.allclose(rec["q_meas"][:, 0], rec["q"][:, 0] + 0.75)
    assert a.seen[0] == pytest.approx(0.75) and b.seen[0] == pytest.approx(0.75)
    assert np.allclose(rec["u_ctrl"], 10.0)
    assert np.allclose(rec["pwm"], 13.0)  # 10 + 1 + 2, latched at t_k (no delay)


def test_latch_delay_holds_previous_command_for_the_first_substeps():
    # Ts = 10 ms, 10 substeps; the command u = 1 computed at t_0 latches at substep 4.
    # Closed form (explicit Euler, dt = 1 ms, 6 steps at u = 1 after 4 at u = 0):
    # qd_n = n dt, q = sum_{n=1..6} n dt^2 = 21e-6.
    plant = _Plant()
    loop = ClosedLoop(plant, _Const(1.0), _Ref(), Ts=0.01, duration=0.01, stages=[_Delay(4)])
    loop.reset()
    loop.step()
    assert plant.q[0] == pytest.approx(21e-6, rel=1e-12)
    assert ("apply", 4) in plant.log


def test_interrupts_run_at_their_substeps_after_the_latch():
    plant = _Plant()
    tap = _Tap((0, 3, 7))
    rec = run_closed_loop(
        plant, _Const(1.0), _Ref(), duration=0.02, Ts=0.01, stages=[_Delay(3), tap]
    )
    assert [(k, j) for k, j, _ in tap.calls] == [(0, 0), (0, 3), (0, 7), (1, 0), (1, 3), (1, 7)]
    assert [steps for _, _, steps in tap.calls] == [0, 3, 7, 10, 13, 17]
    assert len(rec.t) == 2


def test_segments_refuses_a_substep_outside_the_tick():
    with pytest.raises(ValueError, match="outside"):
        segments([_Delay(10)], 0, 10)
    with pytest.raises(ValueError, match="outside"):
        segments([_Tap((-1,))], 0, 10)
    latch, marks = segments([_Delay(2), _Tap((5, 0))], 0, 10)
    assert latch == 2 and [j for j, _ in marks] == [0, 2, 5]


def test_no_stages_no_u_ctrl_channel():
    rec = run_closed_loop(_Plant(), _Const(1.0), _Ref(), duration=0.002, Ts=0.001)
    assert "u_ctrl" not in rec.channels


def test_a_plant_of_one_twin_is_a_batch_of_one_row() -> None:
    """rows / twin_axes: a plant's twin axis is its nsim (one twin: a batch of one); an (n,)
    array is one row (1, n), a batch's (nsim, n) rows are its own (a view); a plant without
    twins has no twin axis."""
    from types import SimpleNamespace

    from twin.stages import rows, twin_axes

    one, batch = SimpleNamespace(nsim=1), SimpleNamespace(nsim=3)
    assert twin_axes(one) == (1,) and twin_axes(batch) == (3,)
    with pytest.raises(AttributeError):
        twin_axes(SimpleNamespace())
    y = np.array([0.1, -0.2])
    assert rows(y, 1).shape == (1, 2) and np.array_equal(rows(y, 1)[0], y)
    yb = np.arange(6.0).reshape(3, 2)
    assert np.shares_memory(rows(yb, 3), yb) and rows(yb, 3).shape == (3, 2)
