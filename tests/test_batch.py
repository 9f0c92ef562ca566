"""Batched twins give exactly the numbers of sequential runs."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.pid import JointPID
from experiments.spec import RunSpec
from twin import batch as batch_module
from twin.batch import BatchedPlant, split_record
from twin.config import ConfigError, FrictionConfig, PayloadConfig, TwinConfig
from twin.loop import run_closed_loop
from twin.references import EllipseReference


def test_batch_refuses_configs_of_different_structure():
    with pytest.raises(ValueError, match="structure"):
        BatchedPlant("coupled", [TwinConfig(), TwinConfig(friction=FrictionConfig(enabled=False))])


def test_split_records_carry_their_own_config():
    configs = [TwinConfig(payload=PayloadConfig(mass=m)) for m in (0.0, 2.0)]
    rec = run_closed_loop(
        BatchedPlant("coupled", configs),
        JointPID(Ts=0.05),
        EllipseReference(),
        duration=0.2,
        Ts=0.05,
    )
    parts = split_record(rec, 2)
    assert [p.meta["plant_config"]["payload"]["mass"] for p in parts] == [0.0, 2.0]
    assert parts[1]["q"].shape == (4, 2)


VARIANTS = [
    {},
    {"payload.mass": 2.5},
    {
        "motor.resistance": 3.0,
        "motor.gear_ratio": 40.0,
        "motor.rotor_inertia": 7e-5,
        "motor.motor_constant": 0.05,
        "motor.inductance": 4e-4,
        "motor.thermal_resistance": 3.0,
        "motor.thermal_timeconst": 40.0,
        "motor.tempcoef": 0.004,
        "motor.ambient_temperature": 35.0,
    },
    {
        "friction.coulomb": 0.4,
        "friction.static": 0.5,
        "friction.stribeck": 0.2,
        "friction.viscous": 0.2,
        "friction.bristle_stiffness": 900.0,
        "friction.bristle_damping": 2.0,
    },
    {"driver.supply_voltage": 12.0, "driver.deadzone": 20.0, "encoder.counts_per_rev": 1000},
]


@pytest.mark.parametrize("scene", ["coupled", "bench"])
def test_twin_models_equal_a_full_compilation_of_their_config(scene):
    configs = [TwinConfig().with_overrides(v) for v in VARIANTS]
    plant = BatchedPlant(scene, configs)
    for cfg, model in zip(configs, plant.models, strict=True):
        ref = batch_module.physics_spec(scene, cfg).compile()
        assert batch_module._differences(model, ref) == [], cfg
    assert plant.models[0] is not plant.models[2]  # values written on copies
    assert len(set(plant.model_hash.split(","))) == len(configs)


def test_a_section_editing_an_untransferred_field_is_compiled_in_full(monkeypatch):
    monkeypatch.setattr(batch_module, "_TEMPLATES", {})
    original = PayloadConfig.edit_spec

    def edit_spec(self, spec):  # also resizes the grip with the payload: not a transferred field
        original(self, spec)
        spec.geom("handle_visual").size = [0.018 + 0.001 * self.mass, 0.04, 0]

    monkeypatch.setattr(PayloadConfig, "edit_spec", edit_spec)
    configs = [TwinConfig(payload=PayloadConfig(mass=m)) for m in (0.0, 1.0, 2.0)]
    plant = BatchedPlant("coupled", configs)
    assert plant.compiled == 2  # the verification found the copy wrong: both twins compiled
    for cfg, model in zip(configs, plant.models, strict=True):
        ref = batch_module.physics_spec("coupled", cfg).compile()
        assert batch_module._differences(model, ref) == []
    assert BatchedPlant("coupled", configs[:2]).compiled == 1  # remembered: no second check
    assert (
        BatchedPlant(
            "coupled", [TwinConfig(), TwinConfig(payload=PayloadConfig(mass=3.0))]
        ).compiled
        == 1
    )


def test_shipped_sections_need_no_compilation_per_twin():
    configs = [TwinConfig().with_overrides(v) for v in VARIANTS]
    assert BatchedPlant("coupled", configs).compiled == 0


def test_structure_error_names_the_config():
    configs = [TwinConfig(), TwinConfig().with_overrides({"motor.inductance": 0.0})]
    with pytest.raises(ConfigError, match="config 1 changes the model structure"):
        BatchedPlant("coupled", configs)


def test_the_assembly_refuses_a_group_that_cannot_share_a_batch():
    from experiments.assemble import assemble
    from experiments.spec import SpecError

    a = RunSpec(controller="pid", duration=1.5)
    with pytest.raises(SpecError, match="batch_key"):
        assemble([a, a.replace(Ts=0.04)])
    with pytest.raises(SpecError, match="not batchable"):
        assemble([RunSpec(plant="ts", joint="q1", controller="pid", duration=1.5)])
    with pytest.raises(SpecError, match="at least one"):
        assemble([])
    loop = assemble([a, a.replace(twin={"driver": {"deadzone": 0.0}})])
    assert loop.plant.nsim == 2  # one batched plant, one controller holding both twins' values
    assert np.shape(loop.controller.deadzone) == (2, 2)


def _channels_after_forward(plant: BatchedPlant) -> dict[str, np.ndarray]:
    """The read-out channels with mj_forward run here at the current state (the reference)."""
    plant._batch.forward()
    return {k: np.array(v) for k, v in plant._robot_channels().items()}


@pytest.mark.parametrize("commands_change", [False, True])
def test_a_batch_reads_out_the_forward_of_its_tick_s_last_step(commands_change: bool) -> None:
    """Once the tick's length is learnt, the tick's last step leaves mj_forward computed at the
    new state (one call) and readouts() use it; the values equal a forward run here, and a
    command latched before the read-outs (a loop latching at the tick) gets a forward of its
    own (the readouts then stop asking the step for it)."""
    cfgs = [TwinConfig(), TwinConfig(payload=PayloadConfig(mass=1.2))]
    plant = BatchedPlant("coupled", cfgs)
    plant.reset([0.7, 0.5])
    u = np.array([[120.0, -80.0], [60.0, 90.0]])
    for k in range(3):  # the loop's pattern with a delayed latch: read, step, latch, step
        plant.readouts()
        plant.advance(2)
        plant.apply(u * (1 + 0.1 * k))
        plant.advance(48)
    assert plant._fresh  # the last step computed the forward stages
    if commands_change:
        plant.apply(-u)
        assert not plant._fresh
    got = {k: np.array(v) for k, v in plant.readouts().items()}
    want = _channels_after_forward(plant)
    assert got.keys() == want.keys()
    for name in got:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    plant.advance(2)
    plant.advance(48)
    assert plant._fresh is (not commands_change)
