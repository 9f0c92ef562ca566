"""Every MJCF scene compiles and runs 1 s of random PWM with zero MuJoCo warnings."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from models import MODELS_DIR, SCENES, scene_path
from twin.batch import BatchedPlant

ALL_XML = sorted(p for p in (MODELS_DIR / "parallelogram").glob("*.xml") if p.name != "common.xml")


@pytest.mark.parametrize("path", ALL_XML, ids=lambda p: p.name)
def test_every_mjcf_compiles_and_steps_without_warnings(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(20):
        data.ctrl[:] = rng.uniform(-24, 24, model.nu)
        mujoco.mj_step(model, data, int(0.05 / model.opt.timestep))
    assert all(w.number == 0 for w in data.warning)
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_scene_random_pwm_one_second_no_warnings(scene):
    plant = BatchedPlant.from_scene(scene)
    rng = np.random.default_rng(1)
    nstep = round(0.05 / plant.timestep)
    for _ in range(20):  # 20 x 50 ms = 1 s
        plant.apply(rng.uniform(-255, 255, plant.n_joints))
        plant.advance(nstep)  # raises SimulationError on any warning
    assert plant.data.time == pytest.approx(1.0)
    assert all(w.number == 0 for w in plant.data.warning)


def test_names_on_every_body_joint_actuator_and_home_key():
    for scene in SCENES:
        m = mujoco.MjModel.from_xml_path(str(scene_path(scene)))
        for i in range(1, m.nbody):
            assert m.body(i).name, f"unnamed body {i} in {scene}"
        for i in range(m.njnt):
            assert m.joint(i).name
        for i in range(m.nu):
            assert m.actuator(i).name
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0


def test_home_keyframe_closes_the_loop_at_the_ellipse_centre():
    plant = BatchedPlant.from_scene("coupled")
    assert plant.loop_gap()[0] < 1e-9
    np.testing.assert_allclose(plant.handle_xy()[0], [0.1, 0.32], atol=1e-9)


def test_unknown_scene_lists_valid_names():
    with pytest.raises(KeyError, match="valid scenes"):
        scene_path("tripod")
