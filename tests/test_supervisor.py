"""The safety supervisor (twin.supervisor): each check trips on its fault, none trips on
fault-free runs over the held-out twins, the stops do what their category says, latched."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.assemble import build_reference
from experiments.execute import execute
from experiments.running import run_spec
from experiments.spec import RunSpec
from experiments.tuning.coupled import scenario_config
from twin.config import ConfigError
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.supervisor import ARMED, CHECKS, SAFE, STOPPING, SupervisorConfig, supervisor_summary

T_FAULT = 0.4

#: Every check made blind (thresholds out of reach), so one check at a time can be tried.
BLIND = {
    "watchdog_timeout": 10.0,
    "supply_min": 0.01,
    "frozen_time": 10.0,
    "runaway_margin": 1e3,
    "emf_tol": 1e3,
    "current_max": 1e3,
    "i2t_budget": 1e6,
    "following_error_max": 10.0,
    "speed_max": 100.0,
    "workspace_radii": [0.0, 10.0],
    "coupler_max": 10.0,
    "force_max": 1e4,
    "force_override": True,
    "force_crosscheck_tol": 1e6,
    # one channel (the controller's encoder, pwm_runaway over persist), one stop for every trip
    "own_encoder_counts": 0.0,
    "runaway_persist": None,
    "reaction": "category",
}
DEFAULT = SupervisorConfig()
#: the stop tests' supervisor: the defaults with one stop (category 0, driver off) for every trip
CATEGORY = {"reaction": "category"}


def _run(faults, supervisor, *, duration: float = 0.8, controller: str = "pid"):
    spec = RunSpec(
        controller=controller,
        duration=duration,
        twin={"payload": {"mass": 1.5}},
        faults=faults,
        supervisor=supervisor,
    )
    res = run_spec(spec)
    assert res.status == "ok", res.reason
    return res.record


def _q1_range() -> tuple[float, float]:
    ref = build_reference(RunSpec(controller="pid", duration=0.8))
    q1 = ref.joint(np.arange(0, 0.8, TS))[:, 0]
    return float(q1.min()) - 0.05, float(q1.max()) + 0.05


# (check, fault, the check's own settings at their defaults or stated)
CASES = [
    ("watchdog", {"kind": "overrun"}, {"watchdog_timeout": DEFAULT.watchdog_timeout}),
    ("supply", {"kind": "supply_sag", "fraction": 0.6}, {"supply_min": DEFAULT.supply_min}),
    ("encoder_frozen", {"kind": "encoder_frozen", "joint": "q1"}, {"frozen_time": 0.05}),
    (
        "pwm_runaway",
        {"kind": "driver_stuck", "joint": "q1", "pwm": 150.0},
        {"runaway_margin": DEFAULT.runaway_margin},
    ),
    ("emf_plausibility", {"kind": "encoder_sign", "joint": "q1"}, {"emf_tol": DEFAULT.emf_tol}),
    (
        "current",
        {"kind": "driver_stuck", "joint": "q1", "pwm": 255.0},
        {"current_max": DEFAULT.current_max},
    ),
    (
        "i2t",
        {"kind": "driver_stuck", "joint": "q1", "pwm": 255.0},
        {"i2t_current": 4.0, "i2t_budget": 0.5},
    ),
    (
        "following_error",
        {"kind": "encoder_jump", "joint": "q12", "counts": 2000},
        {"following_error_max": DEFAULT.following_error_max},
    ),
    (
        "speed",
        {"kind": "driver_stuck", "joint": "q12", "pwm": 255.0},
        {"speed_max": DEFAULT.speed_max},
    ),
    ("envelope", {"kind": "encoder_jump", "joint": "q1", "counts": 4000}, "q1-range"),
    (
        "encoder_disagreement",
        {"kind": "encoder_frozen", "joint": "q1"},
        {"own_encoder_counts": 16384.0},  # its own encoder, offset, noise and tolerance default
    ),
]


@pytest.mark.parametrize(("check", "fault", "own"), CASES, ids=[c[0] for c in CASES])
def test_each_check_trips_on_its_fault(check, fault, own) -> None:
    if own == "q1-range":
        own = {"joint_range": {"q1": _q1_range()}}
    rec = _run([{**fault, "start": T_FAULT}], {**BLIND, **own})
    s = supervisor_summary(rec)
    assert s["tripped"] and s["reason"] == check
    assert T_FAULT <= s["trip_time_s"] < T_FAULT + 0.3
    assert rec["supervisor_reason"][-1] == CHECKS.index(check) + 1
    k = int(np.searchsorted(rec.t, s["trip_time_s"]))  # first tick after (or at) the trip
    assert np.all(rec["supervisor_state"][k + 1 :] == SAFE)  # latched
    assert np.all(rec["supervisor_state"][: int(T_FAULT / TS)] == ARMED)


def test_checks_cover_every_check() -> None:
    # the hand-force checks need a patient at the grip and (the cross-check) a failed force
    # sensor, which the twin cannot inject: tests/test_supervisor_rules.py trips both on
    # scripted signals, tests/test_fault_campaign.py shows the force trip on a pull
    assert [c[0] for c in CASES] == [c for c in CHECKS if c not in ("force", "force_crosscheck")]


def test_the_blind_supervisor_does_not_trip_on_these_faults() -> None:
    """The trips above are the checks' own (a blind supervisor lets the same faults pass)."""
    rec = _run([{"kind": "driver_stuck", "joint": "q1", "pwm": 150.0, "start": T_FAULT}], BLIND)
    assert not supervisor_summary(rec)["tripped"]


def test_category_0_open_removes_motor_torque_within_one_tick() -> None:
    rec = _run([{"kind": "driver_stuck", "joint": "q1", "start": T_FAULT}], CATEGORY)
    s = supervisor_summary(rec)
    t_trip = s["trip_time_s"]
    assert s["tripped"] and t_trip < T_FAULT + TS
    assert t_trip % TS > 1e-6  # tripped mid-tick (the supervisor's own 5 ms period)
    k_next = int(np.ceil(t_trip / TS - 1e-9))  # the first tick after the trip
    assert k_next * TS - t_trip < TS
    assert np.all(rec["motor_torque"][k_next:] == 0.0)
    assert np.all(rec["current"][k_next:] == 0.0)
    assert np.all(np.abs(rec["motor_torque"][1 : int(T_FAULT / TS)]) > 0)  # tick 0: delay


def test_category_0_short_brakes_every_winding() -> None:
    rec = _run(
        [{"kind": "driver_stuck", "joint": "q1", "start": T_FAULT}], {**CATEGORY, "stop0": "short"}
    )
    k = int(np.ceil(supervisor_summary(rec)["trip_time_s"] / TS - 1e-9)) + 1
    assert np.all(rec["voltage"][k:] == 0.0)
    moving = np.abs(rec["qd"][k:]) > 1e-3
    # a shorted winding's torque opposes its motion: -K N (K N qd / R) (the gearbox adds none)
    assert np.all(np.sign(rec["motor_torque"][k:][moving]) == -np.sign(rec["qd"][k:][moving]))


def test_category_1_decelerates_then_switches_off() -> None:
    # pdc: with the re-tuned per-joint pid the held command decelerates below the stop speed
    # within one supervisor tick, which leaves no braking window to check
    rec = _run(
        [{"kind": "overrun", "start": T_FAULT}],
        {**CATEGORY, "stop_category": 1},
        duration=1.4,
        controller="pdc",
    )
    state = rec["supervisor_state"]
    assert STOPPING in state and state[-1] == SAFE
    k1 = int(np.flatnonzero(state == STOPPING)[0])
    k2 = int(np.flatnonzero(state == SAFE)[0])
    assert k1 < k2
    qd = np.abs(rec["qd"])
    assert qd[k2].max() < qd[k1].max()  # it slowed down before switching off
    assert np.all(rec["motor_torque"][k2 + 1 :] == 0.0)
    # during the deceleration the bridge gets the supervisor's braking duty, not the held one
    assert np.any(rec["pwm"][k1 + 1 : k2] != rec["pwm"][k1])


@pytest.mark.parametrize(
    "fault",
    [
        {"kind": "driver_stuck", "joint": "q1"},  # the drive is implausible (current)
        {"kind": "encoder_jump", "joint": "q1"},  # a speed trip on a jumped (implausible) encoder
    ],
)
def test_category_1_escalates_to_0_when_drive_or_encoder_is_implausible(fault) -> None:
    rec = _run([{**fault, "start": T_FAULT}], {**CATEGORY, "stop_category": 1})
    assert supervisor_summary(rec)["tripped"]
    assert STOPPING not in rec["supervisor_state"] and rec["supervisor_state"][-1] == SAFE


def test_a_trip_is_latched_after_the_fault_ends() -> None:
    rec = _run([{"kind": "supply_sag", "start": T_FAULT, "duration": 0.06}], {})
    after = rec.t > T_FAULT + 0.1
    assert np.all(rec["fault_active"][after] == 0)  # the fault is over
    assert np.all(rec["supervisor_state"][after] == SAFE)
    assert np.all(rec["voltage"][after] == 0.0)


@pytest.mark.parametrize(
    ("settings", "needle"),
    [
        ({"stop_category": 2}, "supervisor.stop_category must be 0 or 1"),
        ({"stop0": "brake"}, "supervisor.stop0"),
        ({"speed": 1.0}, "supervisor: unknown key(s) ['speed']"),
        ({"emf_tol": -1.0}, "supervisor.emf_tol must be > 0"),
        ({"current_max": "10"}, "supervisor.current_max must be a finite number"),
        ({"period": 0.007}, "supervisor.period = 0.007 s must be Ts / m"),
        ({"supply_min": 1.5}, "supervisor.supply_min"),
        ({"period": 0.4}, f"supervisor.period = 0.4 s is longer than 10 Ts = {10 * TS:g} s"),
        ({"period": 0.2, "__duration": 0.1}, "longer than the run (0.1 s)"),
        ({"speed_max": -0.25}, "supervisor.speed_max must be > 0"),
        ({"frozen_emf_speed": 0.0}, "supervisor.frozen_emf_speed must be > 0"),
        ({"speed_filter": -1.0}, "supervisor.speed_filter must be > 0"),
    ],
)
def test_bad_supervisor_settings_are_refused_naming_the_key(settings, needle) -> None:
    settings = dict(settings)
    duration = settings.pop("__duration", 1.0)
    with pytest.raises(ConfigError) as exc:
        RunSpec(controller="pid", duration=duration, supervisor=settings)
    assert needle in str(exc.value)


def test_a_bad_supervisor_setting_on_the_command_line_is_one_line_exit_2_nothing_written(
    tmp_path, capsys
) -> None:
    from experiments.cli import main

    out = tmp_path / "run"
    rc = main(["ellipse", "--out", str(out), "--duration", "1", "--supervisor", '{"period": 0.4}'])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "supervisor.period" in err[0]
    assert not out.exists()


def test_supervisor_periods_faster_and_slower_than_the_tick() -> None:
    for period in (0.0025, 2 * TS):  # Ts / 10 and 2 Ts
        rec = _run([{"kind": "overrun", "start": T_FAULT}], {"period": period})
        t = supervisor_summary(rec)["trip_time_s"]
        assert abs(t / period - round(t / period)) < 1e-6  # it runs on its own instants


@pytest.mark.slow
def test_no_false_alarm_on_20_fault_free_runs_over_the_held_out_range() -> None:
    """20 twins drawn over the held-out range (payload 0.75-4 kg, friction x0.85-1.45, dead zone
    2-12 counts, nominal and article-calibrated presets), ``pdc`` and ``pid``, one lap and the
    start transient, the default supervisor: no trip."""
    rng = np.random.default_rng(2026)
    specs = []
    for n in range(20):
        cfg = scenario_config(
            rng.uniform(0.75, 4.0),
            rng.uniform(0.85, 1.45),
            rng.uniform(2.0, 12.0),
            "article" if n % 4 >= 2 else "nominal",
        )
        specs.append(
            RunSpec(
                controller=("pdc", "pid")[n % 2],
                duration=6.6,
                twin=cfg.to_dict(),
                supervisor={},
                seed=n,
            )
        )
    results = list(execute(specs, backend="batch"))
    assert len(results) == 20
    for r in results:
        assert r.status == "ok", r.reason
        s = supervisor_summary(r.record)
        assert not s["tripped"], (r.spec.controller, r.spec.twin["payload"], s)


def test_trip_time_and_reason_are_in_the_metrics() -> None:
    spec = RunSpec(
        controller="pid",
        duration=0.8,
        faults=[{"kind": "overrun", "start": T_FAULT}],
        supervisor={},
    )
    res = run_spec(spec)
    sup = res.metrics["supervisor"]
    assert sup["tripped"] and sup["reason"] == "watchdog" and sup["final_state"] == SAFE
    # the watchdog: no heartbeat since the last command before the onset, for > 50 ms, seen at
    # the first 5 ms instant after that
    last_beat = T_FAULT - TS
    expected = np.ceil((last_beat + DEFAULT.watchdog_timeout) / 0.005 + 1e-9) * 0.005
    assert sup["trip_time_s"] == pytest.approx(expected)
    assert res.metrics["first_fault_s"] == pytest.approx(T_FAULT)
    assert res.row()["metrics"]["supervisor"] == sup


def test_the_fault_and_the_trip_are_events_of_the_record_and_the_readout() -> None:
    from twin.visual.overlay import STOP_RGB, fault_lines, record_events

    rec = _run([{"kind": "overrun", "start": T_FAULT}], CATEGORY)
    events = record_events(rec)
    assert [e.kind for e in events] == ["fault", "trip"]
    assert events[0].name == "overrun [all]" and events[0].time_s == pytest.approx(T_FAULT)
    trip = supervisor_summary(rec)["trip_time_s"]
    assert events[1].name == "watchdog" and events[1].time_s == trip
    before = fault_lines(rec, T_FAULT - 0.1)
    assert [line.text for line in before] == ["supervisor: armed"]
    after = fault_lines(rec, trip + 0.05)
    assert after[0].text.startswith("FAULT overrun [all] from 0.400 s")
    assert after[1].text == f"supervisor: STOPPED, watchdog at {trip:.3f} s"
    assert after[1].rgb == STOP_RGB
    # cause-aware (the default): a late controller's stop is category 1, decelerating first
    rec = _run([{"kind": "overrun", "start": T_FAULT}], {})
    assert fault_lines(rec, trip + 0.05)[1].text == (
        f"supervisor: STOPPING (cat. 1), watchdog at {trip:.3f} s"
    )
    assert fault_lines(_run([], None), 0.5) == []  # nothing for a run without either


def test_an_armed_supervisor_changes_nothing() -> None:
    """Until it trips the supervisor only reads: the run is bit-identical to one without it."""
    with_sup = _run([], {})
    without = _run([], None)
    assert not supervisor_summary(with_sup)["tripped"]
    for name in ("q", "qd", "pwm", "current", "q_meas"):
        np.testing.assert_array_equal(with_sup[name], without[name], err_msg=name)


def test_the_heartbeat_counter_catches_a_controller_at_half_rate() -> None:
    """overrun every 2nd tick: a command every 2 Ts; the counter (more than 2 of the last 10
    ticks without a command) trips the watchdog."""
    fault = [{"kind": "overrun", "miss_every": 2, "start": T_FAULT}]
    rec = _run(fault, {})
    s = supervisor_summary(rec)
    assert s["tripped"] and s["reason"] == "watchdog"
    # the 3rd missed tick is 2 x 2 Ts after the first (at T_FAULT): seen within that tick
    assert T_FAULT + 4 * TS - 1e-9 <= s["trip_time_s"] < T_FAULT + 5 * TS
    assert not supervisor_summary(_run(fault, {"heartbeat_missed_max": 10.0}))["tripped"]
