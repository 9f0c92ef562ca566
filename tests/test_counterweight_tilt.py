"""Counterweight (balanced-mass condition) and tilt sections against closed forms."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from controllers.pid import JointPID
from models import bench_scene
from twin.batch import BatchedPlant
from twin.config import (
    ConfigError,
    CounterweightConfig,
    TiltConfig,
    TwinConfig,
    balancing_mass,
    off_diagonal_coefficient,
)
from twin.loop import run_closed_loop
from twin.references import ArrayReference, EllipseReference

# masses and centres as written in models/parallelogram/robot.xml (kg, m)
M_COUPLER, A_COUPLER = 0.45, 0.15
M_HANDLE, L_HANDLE = 0.2, 0.30
M_CLOSING, A_CLOSING = 0.25, 0.10
L1, L2 = 0.20, 0.12


def _k0(payload: float = 0.0) -> float:
    """d12 = k0 sin(q12 - q1): the Lagrangian cross terms of the coupler, handle, closing link."""
    return (
        L1 * (M_COUPLER * A_COUPLER + (M_HANDLE + payload) * L_HANDLE) + L2 * M_CLOSING * A_CLOSING
    )


def _reduced_M(plant: BatchedPlant, q) -> np.ndarray:
    m, d = plant.model, plant.data
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        T[m.jnt_dofadr[m.joint(name).id]] = row
    plant.set_joint_angles(np.asarray(q, float))
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return T.T @ M @ T


@pytest.mark.parametrize("payload", [0.0, 1.5])
def test_balancing_mass_is_the_closed_form(payload: float):
    for s in (0.05, 0.1, 0.2):
        assert balancing_mass(s, payload=payload) == pytest.approx(
            _k0(payload) / (s * L1), rel=1e-9
        )
    assert off_diagonal_coefficient(payload=payload) == pytest.approx(_k0(payload), rel=1e-9)


def test_balanced_counterweight_cancels_d12_and_the_benches_keep_d11_d22():
    s = 0.1
    m = balancing_mass(s)
    cfg = TwinConfig(counterweight=CounterweightConfig(mass=m, distance=s))
    coupled = BatchedPlant.from_scene("coupled", config=cfg)
    plain = BatchedPlant.from_scene("coupled")
    i_cw = cfg.counterweight.own_inertia
    assert i_cw == pytest.approx(0.5 * m * (m / (7850 * math.pi * 0.03)), rel=1e-12)
    for q in ([0.3, 0.9], [1.0, 0.5], [0.6, 0.2]):
        M, M0 = _reduced_M(coupled, q), _reduced_M(plain, q)
        assert abs(M[0, 1]) < 1e-9 * M[0, 0]
        assert M0[0, 1] == pytest.approx(_k0() * math.sin(q[1] - q[0]), rel=1e-6)
        assert M[0, 0] == pytest.approx(M0[0, 0] + m * L1**2, rel=1e-9)
        assert M[1, 1] == pytest.approx(M0[1, 1] + m * s**2 + i_cw, rel=1e-9)
    for k, joint in enumerate(("q1", "q12")):
        bench = BatchedPlant.from_scene(bench_scene(joint), config=cfg)
        assert bench.index.joint_inertia[0, 0] == pytest.approx(M[k, k], rel=1e-3)


def test_counterweight_and_tilt_refuse_what_they_cannot_mean():
    with pytest.raises(ConfigError, match=r"counterweight\.mass"):
        TwinConfig(counterweight=CounterweightConfig(mass=-1.0)).validate()
    with pytest.raises(ConfigError, match=r"counterweight\.distance"):
        CounterweightConfig(mass=1.0, distance=0.0).validate()
    with pytest.raises(ConfigError, match=r"tilt\.angle"):
        TiltConfig(angle=2.0).validate()
    cfg = TwinConfig.from_dict(
        {"counterweight": {"mass": 1.0, "distance": 0.1}, "tilt": {"angle": 0.2}}
    )
    assert cfg.counterweight.mass == 1.0 and cfg.tilt.angle == 0.2


def test_tilt_gravity_torque_is_minus_the_gradient_of_the_potential():
    """qfrc_bias at rest (reduced to q1, q12) = dV/dq, V = -sum m_i g . x_i, g tilted by a."""
    a = 0.3
    plant = BatchedPlant.from_scene("coupled", config=TwinConfig(tilt=TiltConfig(angle=a)))
    m, d = plant.model, plant.data
    g = np.array([0.0, -9.81 * math.sin(a), -9.81 * math.cos(a)])
    np.testing.assert_allclose(m.opt.gravity, g, rtol=1e-12)

    def V(q) -> float:
        plant.set_joint_angles(np.asarray(q, float))
        return float(-np.sum(m.body_mass[:, None] * d.xipos * g))

    q = np.array([0.8, 0.5])
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        T[m.jnt_dofadr[m.joint(name).id]] = row
    plant.set_joint_angles(q)
    bias = T.T @ d.qfrc_bias
    h = 1e-6
    grad = [(V(q + h * e) - V(q - h * e)) / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(bias, grad, rtol=1e-5, atol=1e-8)
    assert np.abs(bias).max() > 0.1  # gravity now loads the joints (N·m)
    flat = BatchedPlant.from_scene("coupled")
    flat.set_joint_angles(q)
    assert np.abs(T.T @ flat.data.qfrc_bias).max() < 1e-9


TS = 0.02


def _ellipse_runs(cfg: TwinConfig, omega: float, *, benches: bool = True):
    ref = EllipseReference(omega=omega)
    duration = 2 * (2 * math.pi / omega)  # two laps
    q0 = ref.joint(np.array([0.0]))[0]
    coupled = run_closed_loop(
        BatchedPlant.from_scene("coupled", config=cfg),
        JointPID(Ts=TS),
        ref,
        duration=duration,
        Ts=TS,
        q0=q0,
        single=True,
    )
    runs = {}
    t = np.arange(0.0, duration + 3 * TS, TS / 10)
    for j, joint in enumerate(("q1", "q12") if benches else ()):
        single = ArrayReference(t=t, q=ref.joint(t)[:, j], joint_names=(joint,))
        runs[joint] = run_closed_loop(
            BatchedPlant.from_scene(bench_scene(joint), config=cfg),
            JointPID(Ts=TS, n_joints=1),
            single,
            duration=duration,
            Ts=TS,
            q0=q0[j : j + 1],
            single=True,
        )
    return coupled, runs, duration / 2


def _rmse(rec, j: int, start: float) -> float:
    keep = rec.t >= start
    e = rec["q"][keep, j] - rec["q_ref"][keep, j]
    return float(np.degrees(np.sqrt(np.mean(e**2))))


def _error_gap_deg(coupled, bench, j: int, start: float) -> float:
    """RMS over the scored window of (coupled error - bench error) of joint j (deg)."""
    keep = coupled.t >= start
    ec = coupled["q"][keep, j] - coupled["q_ref"][keep, j]
    eb = bench["q"][keep, 0] - bench["q_ref"][keep, 0]
    return float(np.degrees(np.sqrt(np.mean((ec - eb) ** 2))))


BALANCED = TwinConfig(counterweight=CounterweightConfig(mass=balancing_mass(0.1), distance=0.1))


def test_balanced_robot_tracks_like_its_benches():
    """JointPID along the ellipse (second lap): RMSE within 5 %, error trajectories within 2.5 %."""
    coupled, benches, start = _ellipse_runs(BALANCED, 1.0)
    for j, joint in enumerate(("q1", "q12")):
        rc, rb = _rmse(coupled, j, start), _rmse(benches[joint], 0, start)
        assert abs(rc - rb) <= 0.05 * rb, (joint, rc, rb)
        assert _error_gap_deg(coupled, benches[joint], j, start) <= 0.025 * rb


def test_unbalanced_coupling_torque_is_nonzero_and_grows_with_speed():
    """Below ~1 rad/s the PID's friction chatter dominates the channel; above it, speed does."""
    rms = []
    for omega in (1.0, 2.0, 4.0):
        coupled, _, start = _ellipse_runs(TwinConfig(), omega, benches=False)
        keep = coupled.t >= start
        rms.append(np.sqrt(np.mean(coupled["coupling_torque"][keep] ** 2, axis=0)))
    rms = np.array(rms)  # (speed, joint)
    assert (rms[0] > 0.01).all()  # N·m
    assert (rms[0] < rms[1]).all() and (rms[1] < rms[2]).all()


def test_balanced_counterweight_removes_most_of_the_coupling_torque():
    """coupling_torque is the torque beyond the joint's own bench (d_jj qacc): the off-diagonal
    coupling alone, which the balanced counterweight cancels (d12 = 0).  Measured along the
    ellipse (second lap, 1 rad/s): 0.0124 / 0.0186 N·m plain, 0.0009 / 0.0024 balanced."""
    rms = {}
    for name, cfg in (("plain", TwinConfig()), ("balanced", BALANCED)):
        coupled, _, start = _ellipse_runs(cfg, 1.0, benches=False)
        keep = coupled.t >= start
        rms[name] = np.sqrt(np.mean(coupled["coupling_torque"][keep] ** 2, axis=0))
    assert (rms["plain"] > 5 * rms["balanced"]).all(), rms


@pytest.mark.slow
def test_unbalanced_robot_departs_from_its_benches_where_the_balanced_one_does_not():
    """At omega = 2 rad/s the off-diagonal coupling shows in the error trajectories."""
    gaps = {}
    for name, cfg in (("balanced", BALANCED), ("plain", TwinConfig())):
        coupled, benches, start = _ellipse_runs(cfg, 2.0)
        gaps[name] = [
            _error_gap_deg(coupled, benches[jn], j, start) for j, jn in enumerate(("q1", "q12"))
        ]
    for j in range(2):
        assert gaps["plain"][j] > 5 * gaps["balanced"][j], gaps
