"""The plant's compiled bookkeeping (:mod:`twin.step_kernel`) against the formulas it replaces:
the driver law (:func:`twin.driver.pwm_to_voltage`), the encoder (:func:`twin.encoder.quantize`)
and the state check, bit for bit, plus the law's closed-form corners."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from twin import step_kernel
from twin.driver import pwm_to_voltage
from twin.encoder import quantize


def _drivers(nsim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    supply = np.array([24.0, 12.0, 24.0, 23.5])[:nsim]
    pwm_max = np.array([255.0, 255.0, 1023.0, 255.0])[:nsim]
    deadzone = np.array([20.0, 0.0, 80.0, 31.5])[:nsim]
    return supply, pwm_max, deadzone


def _latched(u: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    nsim, nj = u.shape
    supply, pwm_max, deadzone = _drivers(nsim)
    pwm_in, pwm = np.zeros_like(u), np.zeros_like(u)
    ctrl = np.full((nsim, nj + 3), 7.0)  # other actuators (muscles) untouched
    actuators = np.array([3, 1])
    ok = step_kernel.latch(u, pwm_in, pwm, ctrl, actuators, direction, supply, pwm_max, deadzone)
    return pwm, ctrl, ok


def test_the_latch_is_the_driver_law_bit_for_bit() -> None:
    """Random commands beyond saturation, inside and at the dead zone's edges, zeros of both
    signs: the kernel's controls equal ``direction * pwm_to_voltage`` per twin exactly."""
    rng = np.random.default_rng(7)
    supply, pwm_max, deadzone = _drivers(4)
    u = rng.uniform(-1.3, 1.3, (4, 2)) * pwm_max[:, None]
    u[0] = [deadzone[0], -deadzone[0]]
    u[1] = [0.0, -0.0]
    u[2] = [pwm_max[2], -pwm_max[2] - 1.0]
    u[3] = [0.5 * deadzone[3], -0.99 * deadzone[3]]  # inside the dead zone: 0 V
    direction = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]])
    pwm, ctrl, ok = _latched(u, direction)
    assert ok and np.array_equal(pwm, u)
    for i in range(4):  # one twin's driver, as DriverConfig offers it
        driver = SimpleNamespace(supply_voltage=supply[i], pwm_max=pwm_max[i], deadzone=deadzone[i])
        want = direction[i] * pwm_to_voltage(u[i], driver)  # type: ignore[arg-type]
        assert np.array_equal(ctrl[i, [3, 1]], want)
        assert np.array_equal(np.signbit(ctrl[i, [3, 1]]), np.signbit(want))
        assert np.all(ctrl[i, [0, 2, 4]] == 7.0)


def test_the_latch_corners_in_closed_form() -> None:
    """Full scale gives the supply, the dead zone's edge 0 V, halfway between them half the
    supply; the mounting sign flips the voltage."""
    _, pwm_max, deadzone = _drivers(1)
    half = (pwm_max[0] + deadzone[0]) / 2.0
    u = np.array([[pwm_max[0], half], [-2.0 * pwm_max[0], deadzone[0]]])[:1]
    _, ctrl, ok = _latched(u, np.array([[1.0, -1.0]]))
    assert ok
    assert ctrl[0, 3] == 24.0 and ctrl[0, 1] == pytest.approx(-12.0, abs=1e-12)
    _, ctrl, _ = _latched(np.array([[-1000.0, deadzone[0]]]), np.array([[1.0, 1.0]]))
    assert ctrl[0, 3] == -24.0 and ctrl[0, 1] == 0.0


def test_a_non_finite_command_is_refused_before_anything_is_written() -> None:
    u = np.array([[10.0, np.nan]])
    supply, pwm_max, deadzone = _drivers(1)
    pwm_in, pwm, ctrl = np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 5))
    ok = step_kernel.latch(
        u, pwm_in, pwm, ctrl, np.array([3, 1]), np.ones((1, 2)), supply, pwm_max, deadzone
    )
    assert not ok
    assert np.all(pwm_in == 1.0) and np.all(pwm == 1.0) and np.all(ctrl == 1.0)


@pytest.mark.parametrize("cpr", [0, 4096, 2000, 1 << 17])
def test_the_encoder_is_quantize_bit_for_bit(cpr: int) -> None:
    """``quantize(direction * q)`` of random angles, counts' edges and zero, per twin."""
    rng = np.random.default_rng(cpr)
    qpos = rng.uniform(-3.0, 3.0, (3, 5))
    res = 0.0 if cpr == 0 else 2.0 * np.pi / cpr
    qpos[1, 0] = 0.0
    qpos[2] = res * np.array([11, 13, 15, 26, 30])  # on counts' edges: a / res rounds below
    qadr = np.array([4, 3, 2, 1, 0])
    direction = np.ones((3, 5))
    direction[0, ::2] = -1.0
    got = step_kernel.encoder_angles(qpos, qadr, direction, np.full(3, res))
    want = quantize(direction * qpos[:, qadr], cpr)
    assert np.array_equal(got, want)


def test_the_state_check_names_what_changed() -> None:
    counts, seen = np.array([0, 3, 0]), np.array([0, 3, 0])
    q, qd = np.zeros((2, 4)), np.zeros((2, 3))
    assert step_kernel.state_check(counts, seen, q, qd) == 0
    assert step_kernel.state_check(np.array([0, 4, 0]), seen, q, qd) == 1
    qd[1, 2] = np.inf
    assert step_kernel.state_check(counts, seen, q, qd) == 2
    qd[1, 2], q[0, 3] = 0.0, np.nan
    assert step_kernel.state_check(counts, seen, q, qd) == 2
