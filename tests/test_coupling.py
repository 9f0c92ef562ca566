"""Closed-chain dynamics against closed forms: inertia matrix, statics, coupling torque."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from twin import constants as C
from twin.batch import BatchedPlant
from twin.kinematics import jacobian


def _e(theta):
    return np.array([np.cos(theta), np.sin(theta)])


def _analytic_mass_matrix(q1, q12, payload=0.0):
    """Lagrangian 2x2 inertia of the parallelogram from link masses written in robot.xml (and a
    payload: a point mass at the handle's centre of mass, 0.30 m along the coupler)."""
    l1, l2 = C.L1, C.L2
    u1, u12 = np.pi / 2 + q1, q12  # directions of l1 and of l2 / coupler
    # (mass, Izz about com, com position derivative wrt (q1, q12), angular-rate row)
    d1, d12 = _e(u1 + np.pi / 2), _e(u12 + np.pi / 2)
    bodies = [
        (0.25, 0.000852083, np.column_stack([0.1 * d1, 0 * d1]), [1, 0]),  # crank1
        (0.45, 0.00340875, np.column_stack([l1 * d1, 0.15 * d12]), [0, 1]),  # coupler
        (0.2, 3.24e-05, np.column_stack([l1 * d1, 0.30 * d12]), [0, 1]),  # handle
        (payload, 0.0, np.column_stack([l1 * d1, 0.30 * d12]), [0, 0]),  # payload
        (0.15, 0.00019125, np.column_stack([0 * d12, 0.06 * d12]), [0, 1]),  # crank2
        (0.25, 0.000852083, np.column_stack([0.1 * d1, l2 * d12]), [1, 0]),  # closing
    ]
    M = np.zeros((2, 2))
    for m, izz, Jv, jw in bodies:
        jw = np.asarray(jw, float)
        M += m * Jv.T @ Jv + izz * np.outer(jw, jw)
    M += np.eye(2) * C.ROTOR_INERTIA * C.GEAR_RATIO**2
    return M


def test_reduced_inertia_matrix_equals_closed_form():
    plant = BatchedPlant.from_scene("coupled")
    m, d = plant.model, plant.data
    rng = np.random.default_rng(0)
    # map (dq1, dq12) -> full qvel, joint order from the model
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        T[m.jnt_dofadr[m.joint(name).id]] = row
    for _ in range(10):
        q = rng.uniform([0.3, 0.3], [1.2, 1.0])
        plant.set_joint_angles(q)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(T.T @ M @ T, _analytic_mass_matrix(*q), rtol=1e-6)


def test_static_handle_force_reaches_the_joints_as_jacobian_transpose():
    plant = BatchedPlant.from_scene("coupled")
    m, d = plant.model, plant.data
    q = np.array([0.7, 0.5])
    plant.set_joint_angles(q)
    F = np.array([12.0, -7.0])
    tau = jacobian(*q).T @ F  # torque the handle force produces at (q1, q12)
    d.xfrc_applied[m.body("handle").id, :2] = F
    # hold the robot: motor currents that cancel tau exactly, at their steady state V = R i
    # (dcmotor integrates the current exactly within the step), so that qacc = 0
    for k, lay in enumerate(plant.layouts):
        i = -tau[k] / plant.config.motor.output_constant
        d.act[lay.current] = i
        d.ctrl[lay.actuator] = plant.config.motor.resistance * i
    mujoco.mj_forward(m, d)
    # the soft loop constraint leaves a residual acceleration of a few 0.01 rad/s^2
    assert np.max(np.abs(d.qacc)) < 0.05
    np.testing.assert_allclose(plant.coupling_torque()[0], tau, rtol=2e-3)


def test_bench_has_no_coupling_torque():
    plant = BatchedPlant.from_scene("bench")
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        plant.apply(rng.uniform(-255, 255, 1))
        plant.advance(100)
        worst = max(worst, abs(plant.readouts()["coupling_torque"][0]))
    assert worst < 1e-3


def _coriolis(q, qd, h=1e-6, payload=0.0):
    """Coriolis/centrifugal torques of the analytic inertia: Christoffel symbols of M(q)."""
    dM = [
        (
            _analytic_mass_matrix(*(q + h * e), payload)
            - _analytic_mass_matrix(*(q - h * e), payload)
        )
        / (2 * h)
        for e in np.eye(2)
    ]  # dM[k][i, j] = dM_ij / dq_k
    c = np.zeros(2)
    for i in range(2):
        for j in range(2):
            for k in range(2):
                gamma = 0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k])
                c[i] += gamma * qd[j] * qd[k]
    return c


@pytest.mark.parametrize("payload", [0.0, 1.5])
def test_coupling_torque_is_the_off_diagonal_coupling_alone(payload):
    """tau_c = d_jj qacc_j - tau_act - tau_passive = -(d_jk qacc_k + c_j): the Lagrangian's
    off-diagonal inertia and Coriolis terms, the joint's own (bench) inertia excluded, with the
    payload's diagonal share in d_jj (the bench carries it); its split into the inertial part
    and the velocity products (twin.metrics.coupling_parts) against the closed form."""
    from twin.config import PayloadConfig, TwinConfig, off_diagonal_coefficient
    from twin.metrics import coupling_parts
    from twin.record import RunRecord

    plant = BatchedPlant.from_scene("coupled", TwinConfig(payload=PayloadConfig(mass=payload)))
    k = off_diagonal_coefficient(payload=payload)
    m, d = plant.model, plant.data
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        T[m.jnt_dofadr[m.joint(name).id]] = row
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in ("q1", "q12")]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = rng.uniform([0.3, 0.3], [1.2, 1.0]), rng.uniform(-2.0, 2.0, 2)
        plant.set_joint_angles(q)
        d.qvel[:] = T @ qd
        for lay in plant.layouts:
            d.ctrl[lay.actuator] = rng.uniform(-12.0, 12.0)
        mujoco.mj_forward(m, d)
        qacc = d.qacc[dofs]
        M = _analytic_mass_matrix(*q, payload)
        inertial = -np.array([M[0, 1] * qacc[1], M[1, 0] * qacc[0]])
        velocity = -_coriolis(q, qd, payload=payload)
        tau = plant.coupling_torque()[0]
        # the soft loop constraint: at these 10-180 rad/s² its pins accelerate up to 0.12 rad/s²
        # off the rigid map, times the coupler side's inertia about its pin (0.2 kg·m² with
        # 1.5 kg): up to 0.03 N·m (the original 2e-3 at zero payload)
        atol = 2e-3 if payload == 0 else 3e-2
        np.testing.assert_allclose(tau, inertial + velocity, rtol=2e-2, atol=atol)
        # one-tick record: the RMS of each part is its absolute value
        rec = RunRecord(
            t=np.zeros(1),
            channels={"q": q[None], "qd": qd[None], "coupling_torque": tau[None]},
            meta={"joint_names": ["q1", "q12"], "Ts": 0.02},
        )
        parts = coupling_parts(rec, k)
        np.testing.assert_allclose(
            [parts["velocity"][j] for j in ("q1", "q12")], np.abs(velocity), rtol=1e-6
        )
        np.testing.assert_allclose(
            [parts["inertial"][j] for j in ("q1", "q12")], np.abs(inertial), rtol=2e-2, atol=atol
        )


def test_reference_coupling_is_the_closed_form_along_a_known_motion():
    """tau_c along q_ref (q1 = a sin(w t), q12 = b cos(w t)): -(d12 q̈_k + velocity products)
    with the derivatives written out, not differenced."""
    from twin.metrics import reference_coupling_rms
    from twin.record import RunRecord

    k, w, a, b = 0.1185, 2.0, 0.4, 0.3
    t = np.arange(0.0, 2 * np.pi / w, 0.002)
    q1, q12 = 0.7 + a * np.sin(w * t), 0.5 + b * np.cos(w * t)
    qd1, qd12 = a * w * np.cos(w * t), -b * w * np.sin(w * t)
    qdd1, qdd12 = -a * w**2 * np.sin(w * t), -b * w**2 * np.cos(w * t)
    d = q12 - q1
    tau1 = -(k * np.sin(d) * qdd12 + k * np.cos(d) * qd12**2)
    tau2 = -(k * np.sin(d) * qdd1 - k * np.cos(d) * qd1**2)
    rec = RunRecord(
        t=t,
        channels={"q_ref": np.column_stack([q1, q12])},
        meta={"joint_names": ["q1", "q12"], "Ts": 0.002},
    )
    got = reference_coupling_rms(rec, k, start=0.1, stop=3.0)
    sel = (t >= 0.1) & (t < 3.0)
    assert got["q1"] == pytest.approx(np.sqrt(np.mean(tau1[sel] ** 2)), rel=1e-4)
    assert got["q12"] == pytest.approx(np.sqrt(np.mean(tau2[sel] ** 2)), rel=1e-4)
