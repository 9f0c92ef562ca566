"""Run specs are values: JSON round trip, content hash, the one loop, one scoring window."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from experiments.assemble import JointOf
from experiments.registry import RegistryError
from experiments.running import build_parts, run_spec
from experiments.scoring import drive
from experiments.spec import RunSpec, SpecError
from twin.errors import RehabTwinError
from twin.references import EllipseReference


def test_json_round_trip_and_hash():
    spec = RunSpec(controller="pid", duration=2.0, twin={"payload": {"mass": 1.5}})
    back = RunSpec.from_json(spec.to_json())
    assert back == spec and back.hash == spec.hash and len(spec.hash) == 16
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))).hash == spec.hash
    # an integer where the twin has a float means the same run
    assert (
        RunSpec(controller="pid", duration=2, twin={"payload": {"mass": 0}}).hash
        == RunSpec(controller="pid", duration=2.0).hash
    )
    # every field enters the hash
    changed = [
        spec.replace(Ts=0.01),
        spec.replace(duration=3.0),
        spec.replace(controller="pdc"),
        spec.replace(score_start=0.5),
        spec.replace(reference={"kind": "ellipse", "omega": 0.5}),
        spec.replace(twin={"payload": {"mass": 1.0}}),
        spec.replace(seed=1),
    ]
    assert len({s.hash for s in changed} | {spec.hash}) == len(changed) + 1
    # the twin dict is the FULL config (defaults filled in)
    assert spec.to_dict()["twin"]["friction"]["enabled"] is True


def test_spec_is_frozen():
    spec = RunSpec(controller="pid")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.Ts = 0.1  # type: ignore[misc]
    with pytest.raises(TypeError):
        spec.twin["payload"]["mass"] = 3.0  # type: ignore[index]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"plant": "nonsense"}, "valid plants"),
        ({"controller": "nonsense"}, "valid controllers"),
        ({"plant": "ts"}, "joint must"),
        ({"plant": "coupled", "joint": "q1"}, "joint must be None"),
        ({"plant": "ts", "joint": "q1", "twin": {"payload": {"mass": 1.0}}}, "no twin"),
        ({"twin": {"payload": {"mass": -1.0}}}, "payload.mass"),
        ({"twin": {"nonsense": {}}}, "nonsense"),
        ({"reference": {"kind": "circle"}}, "valid kinds"),
        ({"reference": {"kind": "ellipse", "c": 1.0}}, "valid keys"),
        ({"Ts": 0.0}, "Ts"),
        ({"duration": 0.01, "Ts": 0.05}, "at least one period"),
        ({"score_start": 20.0}, "scoring window"),
        ({"controller": "pid", "controller_params": {"kq": 1.0}}, "valid"),
        ({"limits": {"nonsense": 1.0}}, "nonsense"),
    ],
)
def test_refuses_what_cannot_mean_a_run(kwargs, match):
    with pytest.raises(RehabTwinError, match=match):
        RunSpec(**kwargs)


def test_default_window_is_the_second_lap():
    assert RunSpec(duration=4 * math.pi).window() == pytest.approx((2 * math.pi, 4 * math.pi))
    assert RunSpec(duration=3.0).window() == (1.5, 3.0)  # second half of a short run
    slow = RunSpec(duration=30.0, reference={"kind": "ellipse", "omega": 0.5})
    assert slow.window() == pytest.approx((4 * math.pi, 30.0))  # a lap is 2 pi / omega
    assert RunSpec(duration=3.0, score_start=0.5, score_stop=2.0).window() == (0.5, 2.0)


@pytest.mark.parametrize("plant", ["ts", "bench"])
@pytest.mark.parametrize(("joint", "column"), [("q1", 0), ("q12", 1)])
def test_single_joint_plant_tracks_the_named_joint(plant, joint, column):
    spec = RunSpec(plant=plant, joint=joint, controller="pdc-article", duration=1.0)
    plant_obj, ctrl, ref = build_parts(spec)
    assert plant_obj.joint_names == (joint,) and ref.joint_names == (joint,)
    result = run_spec(spec)
    rec = result.record
    t = rec.t
    expected = EllipseReference().joint(t)[:, column]  # IK of Eq. 40, column by position
    np.testing.assert_allclose(rec["q_ref"][:, 0], expected, rtol=0, atol=1e-12)
    assert rec.joint_names == (joint,)
    # one actuator: the default reading's gains as printed (magnitudes): Eq. 38 for q1 (its
    # single-actuator gains), Table 6's block for q12 (its q12 block, `_q6`)
    from identification.reconstruction import load_printed

    blocks = load_printed()["gain_blocks"]
    want = np.ravel(blocks["eq38"] if joint == "q1" else blocks["sec42_first"])
    np.testing.assert_allclose(np.abs(np.asarray(ctrl.K)).ravel(), want, rtol=2e-3, atol=1e-12)
    assert rec.meta["spec_hash"] == spec.hash and rec.meta["spec"]["joint"] == joint


def test_joint_reference_refuses_another_joint_name():
    with pytest.raises(SpecError):
        JointOf(EllipseReference(), "q2")
    spec = RunSpec(plant="ts", joint="q12", controller="pid", duration=1.0)
    plant, ctrl, _ = build_parts(spec)
    from twin.loop import run_closed_loop

    with pytest.raises(ValueError, match="do not match"):  # q1's reference on the q12 drive
        run_closed_loop(plant, ctrl, JointOf(EllipseReference(), "q1"), duration=1.0, Ts=spec.Ts)


def test_run_scores_one_window_and_assesses_safety():
    spec = RunSpec(controller="pid", duration=3.0)
    result = run_spec(spec)
    assert result.status == "ok" and result.reason is None
    start, stop = result.window
    assert (start, stop) == (1.5, 3.0)
    assert result.metrics["start_s"] == start
    assert result.safety["window"]["start_s"] == start
    assert result.safety["valid"] is True
    # joint RMSE over the window, recomputed independently from the record
    rec = result.record
    sel = (rec.t >= start) & (rec.t < stop)
    err = np.degrees(rec["q_ref"][sel] - rec["q_meas"][sel])
    np.testing.assert_allclose(
        list(result.metrics["joint_rmse_deg"].values()), np.sqrt(np.mean(err**2, axis=0))
    )
    row = result.row()
    assert row["hash"] == spec.hash and row["case"]["controller"] == "pid"
    json.dumps(row)


class _NaNAfter:
    """Finite PWM for a few ticks, then NaN (a diverging controller)."""

    def __init__(self, k: int) -> None:
        self.k, self.n = k, 0

    def reset(self) -> None:
        self.n = 0

    def compute(self, t, measurement, reference):
        self.n += 1
        return np.full(np.shape(measurement), np.nan if self.n > self.k else 10.0)


def test_failed_run_keeps_its_partial_record():
    from twin.loop import ClosedLoop

    spec = RunSpec(controller="pid", duration=2.0)
    plant, _, ref = build_parts(spec)
    loop = ClosedLoop(plant, _NaNAfter(7), ref, Ts=spec.Ts, duration=spec.duration)
    result = drive(spec, loop, 0.0)
    assert result.status == "failed" and "non-finite" in result.reason
    assert len(result.record) == 7 and result.metrics is None
    assert result.record.meta["spec_hash"] == spec.hash


def test_registry_errors_name_valid_choices():
    with pytest.raises(RegistryError, match="valid controllers"):
        RunSpec(controller="PID")


def test_a_scoring_window_without_a_tick_is_refused_before_anything_runs():
    # one tick (t = 0) and the default window [0.01, 0.02): nothing to score
    with pytest.raises(SpecError, match="holds no control tick"):
        RunSpec(duration=0.02, Ts=0.02)
    with pytest.raises(SpecError, match="holds no control tick"):
        RunSpec(duration=1.0, Ts=0.02, score_start=0.981, score_stop=0.999)
    assert RunSpec(duration=0.04, Ts=0.02).window() == (0.02, 0.04)  # tick 1 at 0.02 s


def test_a_calibrate_spec_runs_nothing_it_is_told_its_calibration_by_the_runner():
    """The spec is a value: a ``calibrate`` spec refuses to name its controller's told twin
    until a runner tells it the start-up calibration's belief (which runs a closed loop above
    the spec, experiments.self_calibration.calibrate_specs); the telling changes neither the
    value nor the hash, and travels with the spec to a worker."""
    import pickle

    from twin.config import TwinConfig

    spec = RunSpec(plant="coupled", controller="pid", Ts=0.02, duration=1.0, calibrate=True)
    assert not spec.calibration_told
    with pytest.raises(SpecError, match="start-up calibration"):
        spec.told_config()
    value, digest = spec.to_dict(), spec.hash
    d = TwinConfig().to_dict()
    d["driver"]["deadzone"] = 3.25  # any belief: the spec keeps what it is told
    belief = TwinConfig.from_dict(d)
    spec.tell_calibration(belief)
    assert spec.calibration_told
    assert spec.told_twin_config().driver.deadzone == 3.25
    assert spec.twin_config().driver.deadzone == TwinConfig().driver.deadzone  # the truth stays
    assert spec.to_dict() == value and spec.hash == digest
    assert pickle.loads(pickle.dumps(spec)).told_twin_config().driver.deadzone == 3.25
    plain = RunSpec(plant="coupled", controller="pid", Ts=0.02, duration=1.0)
    assert plain.calibration_told
    with pytest.raises(SpecError, match="calibrate false"):
        plain.tell_calibration(belief)
    with pytest.raises(SpecError, match="TwinConfig"):
        RunSpec.from_dict(value).tell_calibration(d)  # type: ignore[arg-type]
