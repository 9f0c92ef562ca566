"""The simulation loop: timing rules, ZOH, errors, determinism, records."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.pid import JointPID
from twin.batch import BatchedPlant
from twin.config import ConfigError, TwinConfig
from twin.control_utils import PlaybackController
from twin.loop import TimingError, run_closed_loop, steps_per_tick
from twin.plant import ModelError, SimulationError
from twin.record import RecordError, RunRecord
from twin.references import EllipseReference, SinusoidReference, StepReference


def test_ts_must_be_whole_multiple_of_timestep():
    assert steps_per_tick(0.05, 0.0005) == 100
    for bad in (0.0507, 0.0002, 0.0, -0.05, float("nan")):
        with pytest.raises(TimingError, match="Ts"):
            steps_per_tick(bad, 0.0005)


def test_bad_ts_refused_by_loop():
    plant = BatchedPlant.from_scene("bench")
    with pytest.raises(TimingError, match="whole multiple"):
        run_closed_loop(
            plant,
            JointPID(Ts=0.0123, n_joints=1),
            SinusoidReference(),
            duration=1.0,
            Ts=0.01234,
            single=True,
        )


def test_malformed_model_path_and_xml(tmp_path):
    from twin.plant import SceneLayout, scene_spec

    with pytest.raises(ModelError, match="cannot parse"):
        scene_spec(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="cannot parse"):
        scene_spec(bad)
    nomotor = tmp_path / "nomotor.xml"
    nomotor.write_text(
        "<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ConfigError, match="no dcmotor"):  # the twin's config cannot apply
        TwinConfig().apply(scene_spec(nomotor)[0])
    with pytest.raises(ModelError, match="no dcmotor"):  # nor can a plant model its drives
        SceneLayout.of(scene_spec(nomotor)[0].compile(), TwinConfig())


def test_unknown_config_keys_are_refused_with_valid_names():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['inductanse'\].*valid keys"):
        TwinConfig.from_dict({"motor": {"inductanse": 1e-3}})
    with pytest.raises(ConfigError, match="valid keys"):
        TwinConfig.from_dict({"gearbox": {}})
    with pytest.raises(ConfigError, match="deadzone"):
        TwinConfig.from_dict({"driver": {"deadzone": 300}}).validate()
    cfg = TwinConfig.from_dict({"payload": {"mass": 1.5}, "encoder": {"counts_per_rev": 4096}})
    assert TwinConfig.from_dict(cfg.to_dict()) == cfg


def test_zero_order_hold_and_tick_alignment():
    plant = BatchedPlant.from_scene("bench")
    pwm = np.array([0.0, 100.0, 100.0, -50.0, 0.0])
    rec = run_closed_loop(
        plant, PlaybackController(pwm), StepReference(), duration=0.25, Ts=0.05, single=True
    )
    np.testing.assert_allclose(rec.t, [0, 0.05, 0.1, 0.15, 0.2])
    np.testing.assert_array_equal(rec["pwm"][:, 0], pwm)
    assert rec["q"][0, 0] == 0.0 and rec["q"][1, 0] == 0.0  # nothing moves before the first push
    assert rec["q"][2, 0] > 0.0
    assert plant.data.time == pytest.approx(0.25)


def test_same_inputs_give_identical_records():
    def run():
        plant = BatchedPlant.from_scene("coupled")
        return run_closed_loop(
            plant, JointPID(Ts=0.05), EllipseReference(), duration=2.0, Ts=0.05, single=True
        )

    a, b = run(), run()
    assert a.channels.keys() == b.channels.keys()
    for k in a.channels:
        np.testing.assert_array_equal(a[k], b[k])


def test_record_roundtrip_is_lossless(tmp_path):
    plant = BatchedPlant.from_scene("coupled")
    rec = run_closed_loop(
        plant,
        JointPID(Ts=0.05),
        EllipseReference(),
        duration=1.0,
        Ts=0.05,
        meta={"seed": 7},
        single=True,
    )
    path = rec.save(tmp_path / "run.npz")
    back = RunRecord.load(path)
    assert back.meta == rec.meta
    for k in rec.channels:
        np.testing.assert_array_equal(back[k], rec[k])
        assert back[k].dtype == rec[k].dtype
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temporary file left
    with pytest.raises(RecordError, match=r"\.npz"):
        rec.save(tmp_path / "run.csv")
    with pytest.raises(RecordError, match="unknown channel"):
        RunRecord(t=[0.0], channels={"speed": np.zeros(1)})


class _Saboteur:
    """Drives normally, then corrupts the state to provoke a MuJoCo warning at tick 3."""

    def __init__(self, plant):
        self.plant = plant
        self.k = 0

    def reset(self):
        self.k = 0

    def compute(self, t, measurement, reference):
        self.k += 1
        if self.k == 4:
            self.plant.data.qvel[:] = np.nan
        return np.zeros(len(measurement))


def test_mujoco_warning_raises_with_partial_record(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to MUJOCO_LOG.TXT in the cwd
    plant = BatchedPlant.from_scene("bench")
    with pytest.raises(SimulationError, match=r"MuJoCo warning|non-finite") as info:
        run_closed_loop(
            plant, _Saboteur(plant), StepReference(), duration=1.0, Ts=0.05, single=True
        )
    rec = info.value.record
    assert isinstance(rec, RunRecord)
    assert len(rec) == 4 and "failed" in rec.meta


def test_atomic_writes_get_the_usual_file_mode(tmp_path):
    import os

    from twin.record import atomic_write_text

    atomic_write_text(tmp_path / "a.json", "{}")
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o666 & ~umask


class _NaNController:
    def __init__(self):
        self.k = 0

    def reset(self):
        self.k = 0

    def compute(self, t, measurement, reference):
        self.k += 1
        return np.full(len(measurement), np.nan if self.k == 3 else 10.0)


def test_non_finite_command_raises_with_partial_record():
    plant = BatchedPlant.from_scene("bench")
    with pytest.raises(SimulationError, match="non-finite command") as info:
        run_closed_loop(
            plant, _NaNController(), StepReference(), duration=1.0, Ts=0.05, single=True
        )
    rec = info.value.record
    assert len(rec) == 2 and np.all(rec["pwm"] == 10.0)


# ---------------------------------------------------------------------- the stepper


def _coupled_pid(mass: float = 0.0):
    cfg = TwinConfig().with_overrides({"payload.mass": mass})
    return BatchedPlant.from_scene("coupled", cfg), JointPID(Ts=0.05), EllipseReference()


def test_stepping_by_hand_equals_run_closed_loop_bit_for_bit():
    from twin.loop import ClosedLoop

    full = run_closed_loop(*_coupled_pid(1.0), duration=1.5, Ts=0.05, single=True)
    loop = ClosedLoop(*_coupled_pid(1.0), Ts=0.05, duration=1.5, single=True)
    loop.reset()
    assert (loop.k, loop.t, loop.done) == (0, 0.0, False)
    values = []
    while not loop.done:
        values.append(loop.step())
        if loop.k == 10:  # a record mid-run is the prefix of the full one
            part = loop.record()
            assert len(part) == 10
            for name in full.channels:
                np.testing.assert_array_equal(part[name], full[name][:10])
    assert loop.k == 30 and loop.t == pytest.approx(1.5) and len(values) == 30
    assert loop.plant.data.time == pytest.approx(1.5)
    rec = loop.record()
    assert rec.channels.keys() == full.channels.keys() and rec.meta == full.meta
    for name in full.channels:
        np.testing.assert_array_equal(rec[name], full[name], err_msg=name)
    np.testing.assert_array_equal(values[7]["current"], full["current"][7])
    with pytest.raises(RuntimeError, match="reset"):
        loop.step()
    loop.reset()  # a second run is the same run
    while not loop.done:
        loop.step()
    np.testing.assert_array_equal(loop.record()["q"], full["q"])


def test_loop_gap_above_bound_raises_physics_invalid_with_partial_record():
    from twin.errors import PhysicsInvalidError
    from twin.safety import SafetyLimits

    plant, ctrl, ref = _coupled_pid()
    # the config refuses a 50 ms step (test_config); forced into the compiled model, the run-time
    # monitor must still catch the opened chain
    plant.model.opt.timestep = 0.05
    with pytest.raises(PhysicsInvalidError, match="loop-closure gap") as info:
        run_closed_loop(plant, ctrl, ref, duration=4.0, Ts=0.05, single=True)
    rec = info.value.record
    gap = rec["loop_gap"]
    assert gap[-1] > 1e-5 and np.all(gap[:-1] <= 1e-5)  # stops at the first offending tick
    assert "failed" in rec.meta and rec.meta["invalid"] is True
    from twin.safety import assess

    assert assess(rec)["valid"] is False
    # a tight bound on the default physics: the same error, at the first tick above it
    plant, ctrl, ref = _coupled_pid()
    with pytest.raises(PhysicsInvalidError) as info:
        run_closed_loop(
            plant,
            ctrl,
            ref,
            duration=2.0,
            Ts=0.05,
            limits=SafetyLimits(loop_gap_max=2e-8),
            single=True,
        )
    gap = info.value.record["loop_gap"]
    assert gap[-1] > 2e-8 and np.all(gap[:-1] <= 2e-8)
    assert isinstance(info.value, SimulationError)
