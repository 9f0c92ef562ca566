"""Each bench carries the inertia its joint sees in the coupled robot (d11, d22 with the payload
and the counterweight)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from models import SCENES, bench_scene
from twin.batch import BatchedPlant


def _reduced_mass_matrix(plant: BatchedPlant, q: np.ndarray) -> np.ndarray:
    """2x2 inertia over (q1, q12) of the closed chain: T' M T with the loop's velocity map."""
    m, d = plant.model, plant.data
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        T[m.jnt_dofadr[m.joint(name).id]] = row
    plant.set_joint_angles(q)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return T.T @ M @ T


def _bench_inertia(scene: str) -> float:
    plant = BatchedPlant.from_scene(scene)
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_fullM(plant.model, plant.data, M)
    assert plant.model.nv == 1
    return float(M[0, 0])


@pytest.mark.parametrize(("joint", "k"), [("q1", 0), ("q12", 1)])
def test_bench_joint_inertia_equals_the_coupled_diagonal_term(joint: str, k: int):
    coupled = BatchedPlant.from_scene("coupled")
    bench = _bench_inertia(bench_scene(joint))
    rng = np.random.default_rng(1)
    for q in rng.uniform([0.3, 0.3], [1.2, 1.0], size=(5, 2)):
        M = _reduced_mass_matrix(coupled, q)
        assert bench == pytest.approx(M[k, k], rel=1e-3)  # d11 / d22 are constant
    assert BatchedPlant.from_scene(bench_scene(joint)).joint_names == (joint,)


def test_bench_is_the_q1_bench_and_unknown_joints_list_the_valid_ones():
    assert SCENES["bench"] == SCENES["bench_q1"]
    with pytest.raises(KeyError, match="valid joints"):
        bench_scene("q2")


#: The zero-payload diagonal terms (kg·m²), summed from robot.xml's inertials in bench.xml /
#: bench_q12.xml's comments; the payload sits at the handle's centre of mass, in the plane 0.20 m
#: (crank l1) from the q1 axis to the elbow and 0.30 m (coupler l3 0.12 + extension l5 0.18, the
#: handle body's offset on the coupler) from the elbow.
D11_0, D22_0 = 0.077704, 0.080897


@pytest.mark.parametrize("payload", [0.0, 1.5, 3.0])
def test_bench_carries_the_payloads_inertia_like_the_coupled_robot(payload: float):
    from experiments.assemble import build_plant
    from experiments.spec import RunSpec

    twin = {"payload": {"mass": payload}}
    expected = {"q1": D11_0 + payload * 0.20**2, "q12": D22_0 + payload * 0.30**2}
    coupled = build_plant(RunSpec(plant="coupled", twin=twin))
    rng = np.random.default_rng(2)
    poses = rng.uniform([0.3, 0.3], [1.2, 1.0], size=(4, 2))
    for k, joint in enumerate(("q1", "q12")):
        bench = build_plant(RunSpec(plant="bench", joint=joint, twin=twin))
        M = np.zeros((1, 1))
        mujoco.mj_forward(bench.model, bench.data)
        mujoco.mj_fullM(bench.model, bench.data, M)
        assert M[0, 0] == pytest.approx(expected[joint], rel=1e-4)  # the closed form
        for q in poses:  # d11 / d22 with the payload are pose-independent
            assert _reduced_mass_matrix(coupled, q)[k, k] == pytest.approx(M[0, 0], rel=1e-4)
        # what the coupling torque subtracts is what the bench carries
        assert coupled.index.joint_inertia[0, k] == pytest.approx(M[0, 0], rel=1e-4)
        assert bench.index.joint_inertia[0, 0] == pytest.approx(M[0, 0], rel=1e-4)


def test_bench_with_payload_and_counterweight_keeps_the_coupled_diagonal():
    from experiments.assemble import build_plant
    from experiments.spec import RunSpec

    twin = {"payload": {"mass": 1.5}, "counterweight": {"mass": 2.0, "distance": 0.1}}
    coupled = build_plant(RunSpec(plant="coupled", twin=twin))
    M2 = _reduced_mass_matrix(coupled, np.array([0.8, 0.4]))
    for k, joint in enumerate(("q1", "q12")):
        bench = build_plant(RunSpec(plant="bench", joint=joint, twin=twin))
        assert bench.index.joint_inertia[0, 0] == pytest.approx(M2[k, k], rel=1e-4)
