"""Discrete PID baseline: the difference equations, anti-windup, tuning, and a twin run."""

from __future__ import annotations

import control
import numpy as np
import pytest

from controllers.pid import (
    DiscretePID,
    MotorModel,
    PIDGains,
    best_omega,
    discrete_closed_loop_poles,
    motor_model,
    motor_model_of_plant,
    tune_pid,
)
from twin.batch import BatchedPlant
from twin.loop import run_closed_loop
from twin.references import StepReference
from twin.units import deg_to_rad, rad_to_deg

TS = 0.05


def test_proportional_only() -> None:
    pid = DiscretePID(PIDGains(kp=100.0, ki=0.0, kd=0.0), Ts=TS)
    assert pid.compute(0.0, np.array([0.1]), np.array([0.3]))[0] == pytest.approx(20.0)


def test_integral_is_delayed_sum() -> None:
    pid = DiscretePID(PIDGains(kp=0.0, ki=10.0, kd=0.0), Ts=TS)
    us = [pid.compute(k * TS, np.array([0.0]), np.array([0.2]))[0] for k in range(6)]
    np.testing.assert_allclose(us, 10.0 * TS * 0.2 * np.arange(6), rtol=1e-12)


def test_no_derivative_kick_and_filtered_ramp_derivative() -> None:
    g = PIDGains(kp=0.0, ki=0.0, kd=2.0, tf=0.02)
    pid = DiscretePID(g, Ts=TS)
    pid.compute(0.0, np.array([0.0]), np.array([0.0]))
    assert pid.compute(TS, np.array([0.0]), np.array([1.0]))[0] == 0.0  # reference step: no kick
    pid.reset()
    a = 0.01  # measurement ramp of a rad per tick -> D -> -kd a / Ts
    for k in range(200):
        u = pid.compute(k * TS, np.array([a * k]), np.array([0.0]))[0]
    assert u == pytest.approx(-g.kd * a / TS, rel=1e-9)


def test_back_calculation_bounds_the_integrator_analytically() -> None:
    g = PIDGains(kp=50.0, ki=200.0, kd=0.0, kaw=5.0)
    pid = DiscretePID(g, Ts=TS, u_max=255.0)
    e = 10.0  # rad: saturates hard
    for k in range(2000):
        u = pid.compute(k * TS, np.array([0.0]), np.array([e]))[0]
    assert u == 255.0
    # fixed point of I <- I + Ts (ki e + kaw (u_max - (kp e + I)))
    i_ss = 255.0 + g.ki * e / g.kaw - g.kp * e
    assert pid.integral[0] == pytest.approx(i_ss, rel=1e-9)
    windup = DiscretePID(PIDGains(kp=50.0, ki=200.0, kd=0.0, kaw=0.0), Ts=TS)
    for k in range(2000):
        windup.compute(k * TS, np.array([0.0]), np.array([e]))
    assert windup.integral[0] == pytest.approx(2000 * TS * 200.0 * e)


def test_motor_model_recovers_no_load_speed() -> None:
    # viscous = 0: full PWM gives the no-load speed V / K exactly
    mm = motor_model(inertia=0.05, motor_constant=1.9, resistance=2.3, supply_voltage=24.0)
    assert mm.k * 255 == pytest.approx(24.0 / 1.9, rel=1e-12)
    assert mm.tau == pytest.approx(0.05 / (1.9**2 / 2.3), rel=1e-12)


def test_tuning_places_a_triple_pole() -> None:
    mm = MotorModel(k=0.05, tau=0.1)
    w = 15.0
    g = tune_pid(mm, Ts=TS, omega=w)
    assert g.kd > 0
    roots = np.roots([mm.tau, 1 + mm.k * g.kd, mm.k * g.kp, mm.k * g.ki])
    np.testing.assert_allclose(roots, -w, atol=1e-3 * w)  # triple root: ~cube-root accuracy


def test_discrete_poles_match_python_control_feedback() -> None:
    mm = MotorModel(k=0.0476, tau=0.03)
    g = tune_pid(mm, Ts=TS, omega=15.0)
    assert g.kd > 0  # else the derivative filter's pole is a hidden mode control cancels
    z = control.tf([1.0, 0.0], [1.0], TS)
    G = control.c2d(control.tf([mm.k], [mm.tau, 1.0, 0.0]), TS, method="zoh")
    L = (g.kp + g.ki * TS / (z - 1) + g.kd * (z - 1) / ((g.tf + TS) * z - g.tf)) * G
    ref = np.sort_complex(np.asarray(control.poles(control.feedback(L, 1)), dtype=complex))
    got = np.sort_complex(discrete_closed_loop_poles(mm, g, Ts=TS))
    np.testing.assert_allclose(got, ref, atol=1e-8)


def test_best_omega_minimises_radius_and_is_stable() -> None:
    mm = MotorModel(k=0.0476, tau=0.03)
    w = best_omega(mm, Ts=TS)
    r_best = np.abs(discrete_closed_loop_poles(mm, tune_pid(mm, Ts=TS, omega=w), Ts=TS)).max()
    assert r_best < 1
    for other in (0.5 * w, 2.0 * w):
        g = tune_pid(mm, Ts=TS, omega=other)
        assert np.abs(discrete_closed_loop_poles(mm, g, Ts=TS)).max() >= r_best - 1e-12


def test_tuned_pid_holds_a_step_on_the_bench_twin() -> None:
    plant = BatchedPlant.from_scene("bench")
    pid = DiscretePID(tune_pid(motor_model_of_plant(plant), Ts=TS), Ts=TS)
    target = float(deg_to_rad(20.0))
    ref = StepReference(times=(0.0,), values=((target,),))
    rec = run_closed_loop(
        plant, pid, ref, duration=5.0, Ts=TS, q0=np.zeros(1), single=True
    )  # d11 bench
    err = rad_to_deg(target - rec["q_meas"][:, 0])
    assert np.all(np.abs(err[-10:]) < 0.5)
    assert np.all(np.abs(rec["pwm"]) <= 255)


@pytest.mark.parametrize(
    "kw, match",
    [(dict(Ts=0.0), "Ts"), (dict(Ts=TS, u_max=0.0), "u_max"), (dict(Ts=TS, n_joints=3), "gain")],
)
def test_bad_arguments_refused(kw: dict, match: str) -> None:
    gains = (
        [PIDGains(kp=1.0, ki=0.0, kd=0.0)] * 2
        if "n_joints" in kw
        else PIDGains(kp=1.0, ki=0.0, kd=0.0)
    )
    with pytest.raises(ValueError, match=match):
        DiscretePID(gains, **kw)


def test_negative_gain_refused() -> None:
    with pytest.raises(ValueError, match="kp"):
        PIDGains(kp=-1.0, ki=0.0, kd=0.0)
    with pytest.raises(ValueError, match="tau"):
        MotorModel(k=1.0, tau=0.0)


# ---------------------------------------------------------------------------- the strong PID
class _Ramp:
    """r(t) = r0 + v t for two joints (rad), with a preview."""

    joint_names = ("q1", "q12")

    def __init__(self, v: float = 0.3) -> None:
        self.v = v

    def joint(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1, 1)
        return 0.1 + self.v * np.hstack([t, 2 * t])


def test_strong_pid_feedforward_terms_by_hand() -> None:
    """With kp = ki = kd = 0 on a ramp, u = kv r' + kc tanh(r' / v_c) exactly (closed form)."""
    from controllers.pid import PID

    ref = _Ramp(0.3)
    pid = PID(Ts=0.02, kp=0.0, kv=20, kc=5, coulomb_velocity=0.1, reference=ref)
    rdot = np.array([0.3, 0.6])
    for k in range(5):
        t = 0.02 * k
        r = ref.joint([t])[0]
        u = pid.compute(t, r - 0.01, r)
        np.testing.assert_allclose(u, 20 * rdot + 5 * np.tanh(rdot / 0.1), rtol=1e-9)


def test_strong_pid_back_calculation_bounds_the_integrator() -> None:
    """Saturated by a constant error: without kaw the integrator grows linearly, with it it
    settles where ki e + kaw (u_max - v) = 0, i.e. I = u_max - kp e + ki e / kaw."""
    from controllers.pid import PID

    e = 1.0
    kp, ki, kaw = 100.0, 400.0, 4.0
    free = PID(Ts=0.01, kp=kp, ki=ki, kaw=0.0, n_joints=1)
    aw = PID(Ts=0.01, kp=kp, ki=ki, kaw=kaw, n_joints=1)
    for k in range(3000):
        free.compute(0.01 * k, np.zeros(1), np.full(1, e))
        aw.compute(0.01 * k, np.zeros(1), np.full(1, e))
    assert free._i[0] == pytest.approx(ki * e * 0.01 * 3000, rel=1e-9)
    assert aw._i[0] == pytest.approx(255.0 - kp * e + ki * e / kaw, rel=1e-6)


def test_strong_pid_batched_equals_one_per_twin() -> None:
    from controllers.pid import PID

    ref = _Ramp(0.2)
    rng = np.random.default_rng(0)
    g = dict(
        kp=[[400.0], [800.0]],
        ki=[[1000.0], [50.0]],
        kd=[[3.0], [0.0]],
        kv=[[10.0], [25.0]],
        kc=[[2.0], [0.0]],
        deadzone=[[0.0], [6.0]],
    )
    batch = PID(Ts=0.02, reference=ref, **g)
    one = [PID(Ts=0.02, reference=ref, **{k: v[i][0] for k, v in g.items()}) for i in range(2)]
    for k in range(40):
        t = 0.02 * k
        y = ref.joint([t])[0] + rng.normal(0, 0.01, (2, 2))
        ub = batch.compute(t, y, ref.joint([t])[0])
        for i in range(2):
            np.testing.assert_allclose(
                ub[i], one[i].compute(t, y[i], ref.joint([t])[0]), rtol=1e-12, atol=1e-12
            )


@pytest.mark.parametrize(
    "kw", [dict(kp=-1.0), dict(kv=np.nan), dict(deadzone=300.0), dict(coulomb_velocity=0.0)]
)
def test_strong_pid_bad_arguments_refused(kw: dict) -> None:
    from controllers.pid import PID

    args = dict(Ts=0.02, kp=100.0) | kw
    with pytest.raises(ValueError):
        PID(**args)
