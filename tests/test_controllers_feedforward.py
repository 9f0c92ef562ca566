"""Coupling feed-forward from MuJoCo inverse dynamics."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from controllers.feedforward import CouplingFeedforward, chain_map
from twin.batch import BatchedPlant
from twin.kinematics import passive_angles
from twin.references import EllipseReference, SinusoidReference


class _Zero:
    def reset(self) -> None:
        pass

    def compute(self, t, measurement, reference):
        return np.zeros(len(measurement))


class _Const:
    def __init__(self, u: float) -> None:
        self.u = u

    def reset(self) -> None:
        pass

    def compute(self, t, measurement, reference):
        return np.full(len(measurement), self.u)


@pytest.fixture(scope="module")
def coupled() -> BatchedPlant:
    return BatchedPlant.from_scene("coupled")


def test_chain_map_matches_passive_angles(coupled: BatchedPlant) -> None:
    m = coupled.model
    phi = chain_map(m, coupled.joint_names)
    q = np.array([0.4, 0.9])  # (q1, q12)
    qpos = phi @ q
    names = coupled.joint_names
    coupler, closing = passive_angles(q[names.index("q1")], q[names.index("q12")])
    assert qpos[m.jnt_dofadr[m.joint("coupler_pin").id]] == pytest.approx(coupler)
    assert qpos[m.jnt_dofadr[m.joint("closing_pin").id]] == pytest.approx(closing)


def test_chain_torques_reproduce_reference_acceleration_in_forward_dynamics(
    coupled: BatchedPlant,
) -> None:
    # Independent check of the virtual-work projection: apply tau_chain to the CONSTRAINED
    # model (loop closure on, actuators off) at the reference state; forward dynamics must give
    # the reference acceleration.
    ref = EllipseReference()
    ff = CouplingFeedforward(_Zero(), coupled, ref, subtract_bench=False)
    m = copy.deepcopy(coupled.model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    d = mujoco.MjData(m)
    phi = chain_map(m, coupled.joint_names)
    dofs = [int(m.jnt_dofadr[m.joint(n).id]) for n in coupled.joint_names]
    for t in (0.3, 1.7, 4.0):
        q, qd, qdd = ff.reference_derivatives(t)
        d.qpos[:] = phi @ q
        d.qvel[:] = phi @ qd
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[dofs] = ff.coupling_torque(t)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qacc[dofs], qdd, rtol=1e-3, atol=1e-4)


def test_bench_against_itself_has_no_coupling() -> None:
    bench = BatchedPlant.from_scene("bench")
    ref = SinusoidReference()
    ff = CouplingFeedforward(_Zero(), bench, ref, bench=BatchedPlant.from_scene("bench"))
    for t in (0.0, 10.0, 55.0):
        np.testing.assert_allclose(ff.coupling_torque(t), 0.0, atol=1e-12)


def test_central_differences_of_a_sinusoid() -> None:
    bench = BatchedPlant.from_scene("bench")
    ref = SinusoidReference()
    ff = CouplingFeedforward(_Zero(), bench, ref, subtract_bench=False)
    w, a = 2 * np.pi * ref.frequency, ref.amplitude
    t = 37.0
    _, qd, qdd = ff.reference_derivatives(t)
    assert qd[0] == pytest.approx(a * w * np.cos(w * t), rel=1e-6)
    assert qdd[0] == pytest.approx(-a * w * w * np.sin(w * t), rel=1e-4)


def test_pwm_conversion_and_saturation(coupled: BatchedPlant) -> None:
    ref = EllipseReference()
    ff = CouplingFeedforward(_Const(250.0), coupled, ref)
    cfg = coupled.config
    k = cfg.motor.resistance / cfg.motor.output_constant * cfg.driver.pwm_max
    k /= cfg.driver.supply_voltage
    np.testing.assert_allclose(ff.feedforward(1.0), ff.coupling_torque(1.0) * k, rtol=1e-12)
    big = CouplingFeedforward(_Const(1e4), coupled, ref)
    u = big.compute(1.0, np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(u, [255.0, 255.0])


def test_mismatched_reference_refused(coupled: BatchedPlant) -> None:
    with pytest.raises(ValueError, match="reference joints"):
        CouplingFeedforward(_Zero(), coupled, SinusoidReference())
