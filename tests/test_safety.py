"""Safety monitor: each limit fires when crossed and stays quiet otherwise; windows; the 5 kg and
1000 kg payload cases of the issue."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.pid import JointPID
from twin import constants as C
from twin.batch import BatchedPlant
from twin.config import ConfigError, TwinConfig
from twin.errors import MetricsError
from twin.loop import run_closed_loop
from twin.metrics import summary
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.safety import SafetyLimits, assess

N = 10
TS = 0.1


def _record(**overrides) -> RunRecord:
    """A synthetic coupled record, every channel quiet: handle at r = 0.3 m, at rest."""
    t = np.arange(N) * TS
    ch = {
        "q_ref": np.zeros((N, 2)),
        "q_meas": np.zeros((N, 2)),
        "q": np.zeros((N, 2)),
        "qd": np.zeros((N, 2)),
        "handle_xy": np.tile([0.0, 0.3], (N, 1)),
        "current": np.full((N, 2), 1.0),
        "temperature": np.full((N, 2), 30.0),
        "pwm": np.full((N, 2), 100.0),
        "saturated": np.zeros((N, 2), dtype=bool),
        "loop_gap": np.full(N, 1e-7),
    }
    for name, value in overrides.items():
        ch[name] = value
    return RunRecord(t=t, channels=ch, meta={"Ts": TS, "joint_names": ["q1", "q12"]})


def _names(result) -> list[str]:
    return [v["name"] for v in result["violations"]]


def _bump(base: np.ndarray, k: int, value) -> np.ndarray:
    out = base.copy()
    out[k:] = value
    return out


def test_quiet_record_has_no_violation():
    res = assess(_record())
    assert res["valid"] and res["violations"] == []
    assert set(res["checked"]) >= {
        "loop_gap",
        "workspace_radius_min",
        "workspace_radius_max",
        "coupler_angle",
        "handle_speed",
        "current_peak",
        "winding_temperature",
        "pwm_saturation_fraction",
    }


@pytest.mark.parametrize(
    ("channel", "k", "value", "name", "worst", "limit", "unit"),
    [
        ("current", 4, [1.0, -11.0], "current_peak", 11.0, C.I_STALL, "A"),
        ("temperature", 6, [30.0, 101.0], "winding_temperature", 101.0, 100.0, "degC"),
        ("handle_xy", 3, [0.0, 0.6], "workspace_radius_max", 0.6, None, "m"),
        ("handle_xy", 5, [0.0, 0.1], "workspace_radius_min", 0.1, None, "m"),
        ("q", 2, [0.0, 1.5], "coupler_angle", 1.5, 1.4, "rad"),
        ("loop_gap", 7, 2e-5, "loop_gap", 2e-5, 1e-5, "m"),
    ],
)
def test_each_limit_fires_with_first_time_worst_limit_and_unit(
    channel, k, value, name, worst, limit, unit
):
    base = _record()
    res = assess(_record(**{channel: _bump(base[channel], k, value)}))
    assert _names(res) == [name]
    (v,) = res["violations"]
    assert v["first_time_s"] == pytest.approx(k * TS)
    assert v["worst"] == pytest.approx(worst) and v["unit"] == unit
    if limit is not None:
        assert v["limit"] == limit
    assert res["valid"] is (name != "loop_gap")  # only the loop gap invalidates the run


def test_handle_speed_from_the_jacobian():
    # at q1 = q12 = 0 the handle moves at l1 * |q1d| along x and at (l3 + l5) * |q12d| along y
    ok = _record(qd=np.tile([1.0, 0.0], (N, 1)))  # 0.20 m/s
    assert assess(ok)["violations"] == []
    assert assess(ok)["observed"]["handle_speed"] == pytest.approx(C.L1)
    fast = _record(qd=_bump(np.zeros((N, 2)), 4, [0.0, 1.0]))  # 0.30 m/s > 0.25 m/s
    (v,) = assess(fast)["violations"]
    assert v["name"] == "handle_speed" and v["worst"] == pytest.approx(C.L2 + C.L5)
    assert v["first_time_s"] == pytest.approx(0.4)


# At q1 = q12 = 0 a q12 rate of 1 rad/s moves the handle at l3 + l5 = 0.30 m/s (above the
# 0.25 m/s limit); the motors' power into the linkage is tau . qd = tau_q12 * 1 rad/s.
_FAST_QD = _bump(np.zeros((N, 2)), 4, [0.0, 1.0])


@pytest.mark.parametrize(
    ("tau12", "robot_driven"),
    [
        (0.2, True),  # 0.2 W: the motors push the handle along its motion
        (0.1001, True),  # just above ROBOT_POWER_MIN = 0.1 W
        (0.1, False),  # exactly 0.1 W: not more than the threshold
        (0.0999, False),
        (0.0, False),  # driver off: the handle moved by something else (the patient)
        (-0.5, False),  # braking / damping: the robot takes power out of the motion
    ],
)
def test_the_speed_limit_judges_robot_driven_motion(tau12: float, robot_driven: bool) -> None:
    """The monitor flags a 0.30 m/s handle only where the motors deliver > 0.1 W into the
    linkage; the true speed is reported beside it as an observed value either way."""
    tau = _bump(np.zeros((N, 2)), 4, [0.0, tau12])
    res = assess(_record(qd=_FAST_QD, motor_torque=tau))
    assert "robot_driven_speed" in res["checked"] and "handle_speed" not in res["checked"]
    assert res["observed"]["handle_speed"] == pytest.approx(C.L2 + C.L5)  # true speed, observed
    if robot_driven:
        (v,) = res["violations"]
        assert v["name"] == "robot_driven_speed" and v["unit"] == "m/s"
        assert v["worst"] == pytest.approx(C.L2 + C.L5) and v["limit"] == 0.25
        assert v["first_time_s"] == pytest.approx(0.4)
    else:
        assert res["violations"] == []
        assert res["observed"]["robot_driven_speed"] == 0.0


def test_the_robot_driven_speed_takes_the_substep_probe() -> None:
    """A robot-driven peak inside a tick (the fault probe, NaN before its onset) counts; the
    ticks alone are quiet (the handle at rest)."""
    probe = np.full(N, np.nan)
    probe[6:] = [0.0, 0.26, 0.1, 0.0]
    res = assess(_record(motor_torque=np.zeros((N, 2)), fault_peak_robot_speed=probe))
    (v,) = res["violations"]
    assert v["name"] == "robot_driven_speed" and v["worst"] == pytest.approx(0.26)
    assert v["first_time_s"] == pytest.approx(0.7)
    probe[7] = 0.25  # at the limit: within it
    assert (
        assess(_record(motor_torque=np.zeros((N, 2)), fault_peak_robot_speed=probe))["violations"]
        == []
    )


def test_saturation_fraction_and_joint_range():
    sat = np.zeros((N, 2), dtype=bool)
    sat[[3, 8], 1] = True  # 2 of 10 ticks on q12
    res = assess(_record(saturated=sat))
    (v,) = res["violations"]
    assert v["name"] == "pwm_saturation_fraction" and v["worst"] == pytest.approx(0.2)
    assert v["first_time_s"] == pytest.approx(0.3)
    assert (
        assess(_record(saturated=sat), SafetyLimits(saturation_fraction_max=0.2))["violations"]
        == []
    )
    limits = SafetyLimits(joint_range={"q1": (-0.5, 0.5)})
    assert assess(_record(), limits)["violations"] == []
    q = _bump(np.zeros((N, 2)), 6, [0.7, 0.7])
    res = assess(_record(q=q), limits)
    assert _names(res) == ["joint_range_high:q1"]
    assert res["violations"][0]["first_time_s"] == pytest.approx(0.6)


def test_saturation_without_a_saturated_channel_counts_full_scale_pwm():
    rec = _record()
    del rec.channels["saturated"]
    rec.channels["pwm"] = _bump(rec["pwm"], 5, [255.0, 0.0])  # a controller that clips at 255
    assert summary(rec)["saturated_fraction"] == pytest.approx(0.5)


def test_window_excludes_what_lies_outside():
    rec = _record(current=_bump(np.ones((N, 2)), 8, [20.0, 1.0]))  # from t = 0.8 s
    assert _names(assess(rec)) == ["current_peak"]
    assert assess(rec, start=0.0, stop=0.8)["violations"] == []
    assert summary(rec, stop=0.8)["peak_current_a"] == 1.0
    assert summary(rec, start=0.8)["peak_current_a"] == 20.0
    assert summary(rec, start=0.3, stop=0.8)["duration_s"] == pytest.approx(0.5)
    with pytest.raises(MetricsError, match="holds no tick"):
        summary(rec, start=5.0)
    with pytest.raises(MetricsError, match="start < stop"):
        assess(rec, start=0.5, stop=0.5)


def test_limits_validation_and_dict_roundtrip():
    lim = SafetyLimits(joint_range={"q1": (-1.0, 1.0)})
    assert SafetyLimits.from_dict(lim.to_dict()) == lim
    with pytest.raises(ConfigError, match=r"unknown limit\(s\) \['speed'\].*valid keys"):
        SafetyLimits.from_dict({"speed": 1.0})
    with pytest.raises(ConfigError, match="loop_gap_max"):
        SafetyLimits.from_dict({"loop_gap_max": float("nan")})
    with pytest.raises(ConfigError, match="r_min < r_max"):
        SafetyLimits(workspace_radii=(0.5, 0.2)).validate()
    with pytest.raises(ConfigError, match="joint_range"):
        SafetyLimits(joint_range={"q1": (1.0, -1.0)}).validate()


# ---------------------------------------------------------------------- the cases


def _ellipse(mass: float) -> RunRecord:
    plant = BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": mass}))
    return run_closed_loop(
        plant, JointPID(Ts=0.05), EllipseReference(), duration=4 * math.pi, Ts=0.05, single=True
    )


def test_nominal_ellipse_is_valid_and_quiet():
    rec = _ellipse(0.0)
    res = assess(rec)
    assert res["valid"]
    # the start from rest can push the handle briefly near the 0.25 m/s speed limit (the path
    # itself needs 0.11 m/s); nothing electrical or geometric may fire
    assert {v["name"] for v in res["violations"]} <= {"robot_driven_speed"}
    assert assess(rec, start=2 * math.pi)["violations"] == []  # the scored second lap
    # no patient: nothing but the motors moves the handle, the speed peaks while they push it
    obs = res["observed"]
    assert obs["robot_driven_speed"] == obs["handle_speed"] > 0.1


def test_5kg_payload_shows_saturation_counted_at_the_driver():
    rec = _ellipse(5.0)
    pwm = np.abs(rec["pwm"])
    assert pwm.max() == 255.0  # the PID clips at full scale itself ...
    expected = float((pwm >= 255.0).mean(axis=0).max())  # ... and the driver can give no more
    s = summary(rec)
    assert expected > 0 and s["saturated_fraction"] == pytest.approx(expected)
    res = assess(rec)
    assert res["valid"]
    (v,) = [v for v in res["violations"] if v["name"] == "pwm_saturation_fraction"]
    assert v["worst"] == pytest.approx(expected)
    assert v["first_time_s"] == rec.t[np.flatnonzero((pwm >= 255.0).any(axis=1))[0]]


def test_1000kg_payload_flags_current_and_winding_temperature():
    rec = _ellipse(1000.0)
    res = assess(rec)
    by_name = {v["name"]: v for v in res["violations"]}
    cur, temp = by_name["current_peak"], by_name["winding_temperature"]
    i = np.abs(rec["current"]).max(axis=1)
    assert cur["limit"] == 10.4 and cur["worst"] == pytest.approx(i.max()) and i.max() > 10.4
    assert cur["first_time_s"] == rec.t[np.flatnonzero(i > 10.4)[0]]
    T = rec["temperature"].max(axis=1)
    assert temp["limit"] == 100.0 and temp["worst"] == pytest.approx(T.max()) and T.max() > 100
    assert temp["first_time_s"] == rec.t[np.flatnonzero(T > 100.0)[0]]


def test_a_hand_force_limit_above_iso_needs_the_override():
    """ISO/TS 15066 Annex A (hands): 140 N quasi-static, 280 N transient; a lower per-patient
    value is accepted, a higher one only with force_override."""
    with pytest.raises(ConfigError, match="above ISO/TS 15066's 140 N"):
        SafetyLimits.from_dict({"interaction_force_quasi_static_max": 150.0})
    with pytest.raises(ConfigError, match="above ISO/TS 15066's 280 N"):
        SafetyLimits.from_dict({"interaction_force_transient_max": 300.0})
    lower = SafetyLimits.from_dict({"interaction_force_quasi_static_max": 60.0})
    assert lower.interaction_force_quasi_static_max == 60.0
    high = {"interaction_force_transient_max": 300.0, "force_override": True}
    assert SafetyLimits.from_dict(high).interaction_force_transient_max == 300.0
