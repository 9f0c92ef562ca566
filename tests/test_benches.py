"""Each bench carries the inertia its joint sees in the coupled robot (d11, d22 at zero payload)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from models import SCENES, bench_scene
from twin.plant import MujocoPlant


def _reduced_mass_matrix(plant: MujocoPlant, q: np.ndarray) -> np.ndarray:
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
    plant = MujocoPlant.from_scene(scene)
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_fullM(plant.model, plant.data, M)
    assert plant.model.nv == 1
    return float(M[0, 0])


@pytest.mark.parametrize(("joint", "k"), [("q1", 0), ("q12", 1)])
def test_bench_joint_inertia_equals_the_coupled_diagonal_term(joint: str, k: int):
    coupled = MujocoPlant.from_scene("coupled")
    bench = _bench_inertia(bench_scene(joint))
    rng = np.random.default_rng(1)
    for q in rng.uniform([0.3, 0.3], [1.2, 1.0], size=(5, 2)):
        M = _reduced_mass_matrix(coupled, q)
        assert bench == pytest.approx(M[k, k], rel=1e-3)  # d11 / d22 are constant
    assert MujocoPlant.from_scene(bench_scene(joint)).joint_names == (joint,)


def test_bench_is_the_q1_bench_and_unknown_joints_list_the_valid_ones():
    assert SCENES["bench"] == SCENES["bench_q1"]
    with pytest.raises(KeyError, match="valid joints"):
        bench_scene("q2")
