"""Motor mounting and encoder sign per joint (``driver.direction_<joint>``,
``encoder.direction_<joint>``) in the single and the batched plant.

The article's convention (independent of the twin): its TS model, from rest at θ = 0 with a
constant +255 counts, moves θ up (it settles near +373°), with −255 down — positive PWM turns
the joint positively.  The twin's default (+1) must do the same on every joint.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.running import run_spec
from twin.batch import BatchedPlant
from twin.config import ConfigError, TwinConfig


def test_article_convention_positive_pwm_raises_theta() -> None:
    from identification.ts_model import TSModel

    m = TSModel.article()
    for u, sign in ((255.0, 1.0), (-255.0, -1.0)):
        th = th1 = 0.0
        for _ in range(5):
            th, th1 = float(m.predict(np.array([[th, th1, u]]))[0]), th
        assert np.sign(th) == sign


def _push(plant, pwm, ticks: int = 20, nstep: int = 40) -> np.ndarray:
    plant.reset()
    q0 = np.array(plant.measure(), dtype=float)
    for _ in range(ticks):
        plant.apply(pwm)
        plant.advance(nstep)
    dq = np.asarray(plant.measure(), dtype=float) - q0  # rows of twins
    return dq[0] if len(dq) == 1 else dq


@pytest.mark.parametrize("scene", ["bench", "bench_q12"])
def test_default_positive_pwm_turns_joint_positively(scene: str) -> None:
    plant = BatchedPlant.from_scene(scene, TwinConfig())
    assert _push(plant, [120.0])[0] > 1e-3


def test_mirrored_motor_turns_joint_negatively_coupled() -> None:
    cfg = TwinConfig().with_overrides({"driver.direction_q12": -1})
    plant = BatchedPlant.from_scene("coupled", cfg)
    names = plant.joint_names
    j1, j12 = names.index("q1"), names.index("q12")
    u = np.zeros(2)
    u[j12] = 120.0
    dq = _push(plant, u)
    assert dq[j12] < -1e-3
    base = _push(BatchedPlant.from_scene("coupled", TwinConfig()), u)
    assert base[j12] > 1e-3
    u = np.zeros(2)
    u[j1] = 120.0
    assert _push(plant, u)[j1] > 1e-3  # q1 keeps the default mounting


def test_inverted_encoder_reports_minus_q() -> None:
    cfg = TwinConfig().with_overrides({"encoder.direction_q1": -1, "encoder.counts_per_rev": 0})
    plant = BatchedPlant.from_scene("bench", cfg)
    plant.set_joint_angles(np.array([0.3]))
    assert plant.measure()[0] == pytest.approx(-0.3, abs=1e-12)


def test_batched_plant_follows_each_twins_directions() -> None:
    cfgs = [
        TwinConfig(),
        TwinConfig().with_overrides({"driver.direction_q1": -1}),
        TwinConfig().with_overrides({"encoder.direction_q1": -1}),
    ]
    bp = BatchedPlant("bench", cfgs, nthread=1)
    dq = _push(bp, np.full((3, 1), 120.0), ticks=10)
    singles = [_push(BatchedPlant.from_scene("bench", c), [120.0], ticks=10) for c in cfgs]
    np.testing.assert_allclose(dq[:, 0], [s[0] for s in singles], atol=1e-9)
    assert dq[0, 0] > 1e-3 and dq[1, 0] < -1e-3 and dq[2, 0] < -1e-3


@pytest.mark.parametrize("key", ["driver.direction_q12", "encoder.direction_q1"])
def test_bad_direction_names_the_key(key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        TwinConfig().with_overrides({key: 2}).validate()


def test_a_controller_told_a_mirrored_motor_is_refused_and_a_wiring_error_runs():
    """No registered controller converts a told -1 mounting or encoder sign: refused in one
    line naming the key; the true twin mirrored with the controller told +1 (a wiring error)
    runs, and the supervisor-free run shows it: the joint runs away from its reference."""
    from experiments.spec import RunSpec, SpecError

    mirrored = {"driver": {"direction_q1": -1}}
    with pytest.raises(SpecError, match=r"driver\.direction_q1"):
        run_spec(RunSpec(plant="coupled", controller="pid", twin=mirrored, duration=0.2))
    with pytest.raises(SpecError, match=r"encoder\.direction_q12"):
        run_spec(
            RunSpec(
                plant="coupled",
                controller="pdc",
                twin={"encoder": {"direction_q12": -1}},
                duration=0.2,
            )
        )
    wiring = RunSpec(
        plant="coupled", controller="pid", twin=mirrored, controller_twin={}, duration=1.0
    )
    result = run_spec(wiring)
    ok = run_spec(RunSpec(plant="coupled", controller="pid", duration=1.0))
    assert result.metrics["joint_rmse_deg"]["q1"] > 10 * ok.metrics["joint_rmse_deg"]["q1"]
