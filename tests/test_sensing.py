"""Measure like the robot (twin.sensing): count noise, integer duty, computation delay + jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.config import ConfigError, TwinConfig
from twin.errors import TimingError
from twin.loop import ClosedLoop, run_closed_loop
from twin.sensing import ComputeDelay, DutyQuantiser, EncoderNoise, sensing_stages


class _Plant:
    """Unit double integrator per joint, explicit Euler at 0.5 ms (as the twin's physics step)."""

    joint_names = ("q1", "q12")
    timestep = 0.0005

    def __init__(self) -> None:
        self.reset()
        self.applied: list[tuple[int, np.ndarray]] = []

    def reset(self, q0=None) -> None:
        self.q = np.zeros(2)
        self.qd = np.zeros(2)
        self.u = np.zeros(2)
        self.steps = 0

    def measure(self):
        return self.q.copy()

    def apply(self, pwm) -> None:
        self.u = np.array(pwm, dtype=float)
        self.applied.append((self.steps, self.u.copy()))

    def latched_command(self):
        return self.u.copy()

    def advance(self, nstep: int) -> None:
        for _ in range(nstep):
            self.qd = self.qd + self.u * self.timestep
            self.q = self.q + self.qd * self.timestep
            self.steps += 1

    def readouts(self):
        return {"q": self.q.copy(), "pwm": self.u.copy()}


class _Ref:
    joint_names = ("q1", "q12")

    def joint(self, t):
        return np.zeros((len(np.atleast_1d(t)), 2))


class _Ramp:
    """Command k + 0.4 at tick k (so rounding and the held value are visible)."""

    def __init__(self, Ts: float) -> None:
        self.Ts = Ts

    def reset(self) -> None:
        pass

    def compute(self, t, y, r):
        return np.full(2, round(t / self.Ts) + 0.4)


def test_count_noise_is_whole_counts_with_the_normal_flip_rate():
    # round(0.5 z) != 0  <=>  |z| > 1: probability erfc(1 / sqrt 2) = 0.3173 (closed form).
    cpr = 60000
    res = 2 * math.pi / cpr
    stage = EncoderNoise([0.5], [cpr], [7])
    loop = ClosedLoop(_Plant(), _Ramp(0.02), _Ref(), Ts=0.02, duration=200.0, stages=[stage])
    loop.reset()
    off = stage._offsets
    counts = off / res
    assert np.allclose(counts, np.rint(counts), atol=1e-9)
    rate = np.mean(counts != 0)
    n = counts.size
    p = math.erfc(1 / math.sqrt(2))
    assert abs(rate - p) < 4 * math.sqrt(p * (1 - p) / n)
    # deterministic with the seed, different with another
    again = EncoderNoise([0.5], [cpr], [7])
    again.reset(loop)
    assert np.array_equal(again._offsets, off)
    other = EncoderNoise([0.5], [cpr], [8])
    other.reset(loop)
    assert not np.array_equal(other._offsets, off)


def test_duty_is_rounded_to_whole_steps():
    q = DutyQuantiser([1.0])
    assert np.array_equal(q.command(0, 0.0, np.zeros(2), np.array([12.4, -7.6])), [12.0, -8.0])
    q5 = DutyQuantiser([5.0, 0.0])
    u = np.array([[12.4, -7.6], [12.4, -7.6]])
    assert np.array_equal(q5.command(0, 0.0, np.zeros((2, 2)), u), [[10.0, -10.0], [12.4, -7.6]])


def test_delay_holds_the_previous_duty_until_its_substep():
    # Ts 10 ms = 20 steps of 0.5 ms; delay 1 ms -> the new duty latches at substep 2.
    plant = _Plant()
    stages = [DutyQuantiser([1.0]), ComputeDelay([1e-3], [0.0], [0])]
    rec = run_closed_loop(plant, _Ramp(0.01), _Ref(), duration=0.03, Ts=0.01, stages=stages)
    changes = [(s, u[0]) for s, u in plant.applied if s % 20 == 2]
    assert changes == [(2, 0.0), (22, 1.0), (42, 2.0)]  # duty k latched at step 20 k + 2
    assert np.array_equal(rec["u_ctrl"][:, 0], [0.4, 1.4, 2.4])
    assert np.array_equal(rec["pwm"][:, 0], [0.0, 0.0, 1.0])  # duty in effect at t_k
    # closed form of the first 30 ms: u = 0 until step 22, 1 on steps 22..41, 2 from step 42
    qd = q = 0.0
    for step in range(60):
        u = 0.0 if step < 22 else (1.0 if step < 42 else 2.0)
        qd += u * 5e-4
        q += qd * 5e-4
    assert plant.q[0] == pytest.approx(q, rel=1e-12)


def test_jitter_latches_at_two_or_three_steps_half_and_half():
    # latch = rint((1 ms + 0.5 ms v) / 0.5 ms) = rint(2 + v): 2 for v < 0.5, 3 otherwise.
    stage = ComputeDelay([1e-3], [0.5e-3], [3])
    loop = ClosedLoop(_Plant(), _Ramp(0.02), _Ref(), Ts=0.02, duration=100.0, stages=[stage])
    loop.reset()
    lat = stage._latch[:, 0]
    assert set(np.unique(lat)) == {2, 3}
    assert abs(np.mean(lat == 3) - 0.5) < 4 * math.sqrt(0.25 / lat.size)


def test_delay_reaching_the_period_is_refused():
    stage = ComputeDelay([0.015], [0.005], [0])
    loop = ClosedLoop(_Plant(), _Ramp(0.02), _Ref(), Ts=0.02, duration=0.1, stages=[stage])
    with pytest.raises(TimingError, match=r"timing\.delay \+ timing\.jitter"):
        loop.reset()


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("encoder.noise_counts", -1.0, "encoder.noise_counts"),
        ("driver.pwm_resolution", -1.0, "driver.pwm_resolution"),
        ("driver.pwm_resolution", 300.0, "pwm_resolution"),
        ("timing.delay", float("nan"), "timing.delay"),
        ("timing.jitter", -0.001, "timing.jitter"),
    ],
)
def test_bad_sensing_values_are_refused_naming_the_key(key, value, match):
    with pytest.raises(ConfigError, match=match):
        TwinConfig().with_overrides({key: value})


def test_ideal_twin_has_no_stages_and_defaults_have_all_three():
    ideal = TwinConfig().with_overrides(
        {
            "encoder.noise_counts": 0,
            "driver.pwm_resolution": 0,
            "timing.delay": 0,
            "timing.jitter": 0,
        }
    )
    assert sensing_stages(ideal) == []
    names = [s.name for s in sensing_stages(TwinConfig())]
    assert names == ["encoder_noise", "duty", "compute_delay"]
