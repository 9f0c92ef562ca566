"""The simulation loop: timing rules, ZOH, errors, determinism, records."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.pid import JointPID
from twin.config import ConfigError, TwinConfig
from twin.control_utils import PlaybackController
from twin.loop import TimingError, run_closed_loop, steps_per_tick
from twin.plant import ModelError, MujocoPlant, SimulationError
from twin.record import RecordError, RunRecord
from twin.references import EllipseReference, SinusoidReference, StepReference


def test_ts_must_be_whole_multiple_of_timestep():
    assert steps_per_tick(0.05, 0.0005) == 100
    for bad in (0.0507, 0.0002, 0.0, -0.05, float("nan")):
        with pytest.raises(TimingError, match="Ts"):
            steps_per_tick(bad, 0.0005)


def test_bad_ts_refused_by_loop():
    plant = MujocoPlant.from_scene("bench")
    with pytest.raises(TimingError, match="whole multiple"):
        run_closed_loop(
            plant, JointPID(Ts=0.0123, n_joints=1), SinusoidReference(), duration=1.0, Ts=0.01234
        )


def test_malformed_model_path_and_xml(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        MujocoPlant(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="cannot parse"):
        MujocoPlant(bad)
    nomotor = tmp_path / "nomotor.xml"
    nomotor.write_text(
        "<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ConfigError, match="no dcmotor"):
        MujocoPlant(nomotor)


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
    plant = MujocoPlant.from_scene("bench")
    pwm = np.array([0.0, 100.0, 100.0, -50.0, 0.0])
    rec = run_closed_loop(plant, PlaybackController(pwm), StepReference(), duration=0.25, Ts=0.05)
    np.testing.assert_allclose(rec.t, [0, 0.05, 0.1, 0.15, 0.2])
    np.testing.assert_array_equal(rec["pwm"][:, 0], pwm)
    assert rec["q"][0, 0] == 0.0 and rec["q"][1, 0] == 0.0  # nothing moves before the first push
    assert rec["q"][2, 0] > 0.0
    assert plant.data.time == pytest.approx(0.25)


def test_same_inputs_give_identical_records():
    def run():
        plant = MujocoPlant.from_scene("coupled")
        return run_closed_loop(plant, JointPID(Ts=0.05), EllipseReference(), duration=2.0, Ts=0.05)

    a, b = run(), run()
    assert a.channels.keys() == b.channels.keys()
    for k in a.channels:
        np.testing.assert_array_equal(a[k], b[k])


def test_record_roundtrip_is_lossless(tmp_path):
    plant = MujocoPlant.from_scene("coupled")
    rec = run_closed_loop(
        plant, JointPID(Ts=0.05), EllipseReference(), duration=1.0, Ts=0.05, meta={"seed": 7}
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
    plant = MujocoPlant.from_scene("bench")
    with pytest.raises(SimulationError, match=r"MuJoCo warning|non-finite") as info:
        run_closed_loop(plant, _Saboteur(plant), StepReference(), duration=1.0, Ts=0.05)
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
    plant = MujocoPlant.from_scene("bench")
    with pytest.raises(SimulationError, match="non-finite command") as info:
        run_closed_loop(plant, _NaNController(), StepReference(), duration=1.0, Ts=0.05)
    rec = info.value.record
    assert len(rec) == 2 and np.all(rec["pwm"] == 10.0)
