"""The fault campaign (experiments.fault_campaign, rehabtwin faults): rows equal on the inline
and batch backends, the CSV's columns, a case scored from a hand-made record, bad input."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from experiments.cli import main
from experiments.fault_campaign import (
    COLUMNS,
    Campaign,
    campaign_specs,
    case_row,
    csv_text,
    run_campaign,
)
from twin.record import RunRecord

QUICK = Campaign(
    controllers=("pid", "pdc"),
    faults=("driver_stuck", "encoder_sign", "overrun"),
    n_times=2,
    settle=0.3,
    horizon=0.4,
    lap_fraction=0.05,
)


@pytest.mark.parametrize(
    ("stop", "faults"),
    [
        ({"reaction": "category"}, QUICK.faults),
        ({"reaction": "category", "stop_category": 1}, ("overrun", "payload_drop", "driver_stuck")),
    ],
    ids=["cat0", "cat1"],
)
def test_campaign_rows_of_the_quick_kinds(stop: dict, faults: tuple[str, ...]) -> None:
    """The quick kinds are caught with a category-0 stop; with a category-1 stop (its
    deceleration latches at the supervisor's instants between the delayed duty latches) the
    overruns decelerate, the payload drop runs on (one batch: each twin keeps its own brake or
    duty; every backend's records are compared in tests/test_determinism.py)."""
    one = Campaign(**{**QUICK.__dict__, "n_times": 1, "supervisor": stop, "faults": faults})
    inline = run_campaign(one, backend="batch")  # every backend's records: test_determinism.py
    assert len(inline) == 2 * 3
    if "stop_category" not in stop:
        assert all(r["detected"] for r in inline)  # these three kinds are caught
        assert all(0 <= r["latency_ms"] < 300 for r in inline)
    else:  # the overruns decelerate under category 1 (no escalation), the payload drop runs on
        assert {r["fault"] for r in inline if r["detected"]} >= {"overrun"}


def test_campaign_specs_hold_their_fault_and_share_instants() -> None:
    cases = campaign_specs(QUICK)
    times = sorted({c["t_fault_s"] for c, _ in cases})
    assert len(times) == 2 and all(0.3 <= t <= 0.3 + 0.05 * 2 * math.pi for t in times)
    for case, spec in cases:
        (event,) = spec.faults
        assert event["kind"] == case["fault"] and event["start"] == case["t_fault_s"]
        assert spec.supervisor is not None
        assert spec.duration == pytest.approx(case["t_fault_s"] + 0.4)
    # the same seed draws the same instants, another seed others
    again = campaign_specs(QUICK)
    assert [s.hash for _, s in again] == [s.hash for _, s in cases]
    other = campaign_specs(Campaign(**{**QUICK.__dict__, "seed": 1}))
    assert {c["t_fault_s"] for c, _ in other} != set(times)


def _record(speed_profile: np.ndarray, trip_t: float) -> RunRecord:
    """A record whose handle moves along x at the given speeds (m/s), joints at a fixed pose."""
    n = len(speed_profile)
    Ts = 0.02
    t = np.arange(n) * Ts
    x = np.concatenate([[0.0], np.cumsum(speed_profile[:-1] * Ts)]) + 0.1
    xy = np.stack([x, np.full(n, 0.32)], axis=1)
    q = np.tile([0.3, 1.2], (n, 1))
    # qd such that |J qd| = speed: along the first column direction of J
    from twin.kinematics import jacobian

    J = jacobian(0.3, 1.2)
    qd = np.linalg.solve(J, np.stack([speed_profile, np.zeros(n)], axis=0)).T
    tau = np.tile([1.0, 0.0], (n, 1))
    state = (t >= trip_t).astype(int) * 2
    return RunRecord(
        t=t,
        channels={
            "q": q,
            "qd": qd,
            "handle_xy": xy,
            "motor_torque": tau,
            "supervisor_state": state,
            "supervisor_reason": state // 2,
            "supervisor_trip_t": np.where(t >= trip_t, trip_t, np.nan),
        },
        meta={"Ts": Ts, "joint_names": ["q1", "q12"]},
    )


def test_case_row_from_a_hand_made_record() -> None:
    # 0.1 m/s until 0.5 s, then 0.05 m/s until 0.7 s, then at rest; fault at 0.4 s, trip 0.45 s
    t = np.arange(60) * 0.02
    v = np.where(t < 0.5 - 1e-9, 0.1, np.where(t < 0.7 - 1e-9, 0.05, 0.0))
    rec = _record(v, trip_t=0.45)
    row = case_row({"fault": "x", "joint": "q1", "controller": "c", "t_fault_s": 0.4}, rec)
    assert row["detected"] and row["latency_ms"] == pytest.approx(50.0)
    assert row["stop_ms"] == pytest.approx(300.0)  # at rest from the tick at 0.7 s
    # path from 0.4 s to 0.7 s: 0.1 m/s x 0.1 s + 0.05 m/s x 0.2 s = 20 mm
    assert row["travel_mm"] == pytest.approx(20.0)
    assert row["peak_speed_mps"] == pytest.approx(0.1)
    from twin.kinematics import jacobian

    F = np.linalg.solve(jacobian(0.3, 1.2).T, [1.0, 0.0])  # tau = J^T F
    assert row["peak_force_N"] == pytest.approx(np.linalg.norm(F))
    assert row["within_limits"]
    late = case_row({"fault": "x", "joint": "q1", "controller": "c", "t_fault_s": 0.5}, rec)
    assert not late["detected"] and late["pre_fault_trip"] and math.isnan(late["latency_ms"])
    # the CSV's column says so, with the trip's time
    assert late["stopped_before_fault"] and late["trip_s"] == pytest.approx(0.45)
    assert row["stopped_before_fault"] is False and row["trip_s"] == pytest.approx(0.45)


def test_cli_writes_the_csv_with_exactly_its_columns(tmp_path, capsys) -> None:
    foreign = tmp_path / "notes.txt"
    foreign.write_text("mine")
    code = main(
        [
            "faults",
            "--out",
            str(tmp_path),
            "--n",
            "1",
            "--controller",
            "pid",
            "--fault",
            "supply_loss",
            "--fault",
            "payload_drop",
            "--horizon",
            "0.3",
            "--settle",
            "0.2",
        ]
    )
    assert code == 0
    with open(tmp_path / "faults.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert (
        tuple(rows[0])
        == COLUMNS
        == (
            "fault",
            "joint",
            "controller",
            "t_fault_s",
            "detected",
            "latency_ms",
            "stop_ms",
            "travel_mm",
            "peak_speed_mps",
            "peak_robot_speed_mps",
            "peak_force_N",
            "within_limits",
            "patient",
            "status",
            "stopped_before_fault",
            "tripped_by",
            "trip_s",
            "cause",
            "beyond",
            "beyond_s",
        )
    )
    pat, st = COLUMNS.index("patient"), COLUMNS.index("status")
    assert {r[pat] for r in rows[1:]} == {"none"} and {r[st] for r in rows[1:]} == {"ok"}
    assert [r[0] for r in rows[1:]] == ["supply_loss", "payload_drop"]
    assert rows[1][4] == "true" and rows[2][4] == "false"
    # supply_loss tripped `supply` after its onset (not before it); payload_drop never tripped
    sbf, trip = COLUMNS.index("stopped_before_fault"), COLUMNS.index("trip_s")
    assert rows[1][sbf : sbf + 2] == ["false", "supply"] and float(rows[1][trip]) >= float(
        rows[1][3]
    )
    assert rows[2][sbf : sbf + 4] == ["false", "", "nan", ""]
    for name in ("faults.md", "faults.png", "faults.json"):
        assert (tmp_path / name).is_file()
    assert "payload_drop" in (tmp_path / "faults.md").read_text().split("## Not caught")[1]
    assert foreign.read_text() == "mine"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--n", "0"], "--n (fault instants) must be an integer >= 1"),
        (["--horizon", "-1"], "--horizon must be a positive number"),
        (["--set", "friction.coulomb=-1"], "friction.coulomb"),
        (["--own-encoder", "-1"], "supervisor.own_encoder_counts must be >= 0"),
        (["--runaway-persist", "0"], "supervisor.runaway_persist must be > 0"),
        # a stop setting the cause-aware reaction (the default) would never read
        (["--stop0", "short"], "supervisor.stop0 = 'short': the stop of every trip is set"),
        (["--stop-category", "1"], "supervisor.stop_category = 1: the stop of every trip"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "camp"
    assert main(["faults", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and needle in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("flags", "settings", "tripped_by"),
    [
        ([], {}, {"encoder_disagreement"}),  # the defaults: its own encoder
        (
            ["--own-encoder", "0", "--runaway-persist", "0.015", "--reaction", "category"],
            {"own_encoder_counts": 0.0, "runaway_persist": 0.015, "reaction": "category"},
            {"encoder_frozen", "emf_plausibility"},
        ),
    ],
)
def test_the_faults_flags_reach_the_supervisor(tmp_path, flags, settings, tripped_by) -> None:
    """--own-encoder 0 (falsy) is passed, not dropped for the default 16384; the flags not given
    leave the supervisor's defaults; a frozen controller encoder is caught by the disagreement
    with its own encoder, by the frozen count or the back-EMF without."""
    import json

    out = tmp_path / "camp"
    argv = ["faults", "--out", str(out), "--n", "1", "--controller", "pid"]
    argv += ["--fault", "encoder_frozen", "--horizon", "0.6", "--settle", "0.2", *flags]
    assert main(argv) == 0
    meta = json.loads((out / "faults.json").read_text())
    assert meta["campaign"]["supervisor"] == settings
    (row,) = list(csv.DictReader((out / "faults.csv").open()))
    assert row["tripped_by"] in tripped_by


def test_ellipse_takes_faults_and_the_supervisor(tmp_path, capsys) -> None:
    import json

    out = tmp_path / "run"
    fault = '{"kind": "supply_loss", "start": 0.5}'
    argv = ["ellipse", "--out", str(out), "--controller", "pid", "--duration", "1.0"]
    assert main([*argv, "--fault", fault, "--supervisor", "{}"]) == 0
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["supervisor"]["reason"] == "supply" and m["first_fault_s"] == pytest.approx(0.5)
    spec = json.loads((out / "config.json").read_text())
    assert spec["faults"][0]["kind"] == "supply_loss" and spec["supervisor"]["period"] == 0.005
    capsys.readouterr()
    assert main([*argv, "--fault", "{bad"]) == 2
    assert "--fault must be JSON" in capsys.readouterr().err


def test_a_run_that_is_not_valid_is_a_row_without_a_metric() -> None:
    case = {
        "fault": "patient_spasm",
        "joint": "all",
        "controller": "pid",
        "t_fault_s": 0.4,
        "patient": "spastic",
    }
    rec = _record(np.full(60, 0.1), trip_t=0.45)
    row = case_row(case, rec, status="invalid")  # a record exists: still no metric
    assert row["status"] == "invalid" and row["patient"] == "spastic"
    assert not row["detected"] and not row["within_limits"]
    for key in ("latency_ms", "stop_ms", "travel_mm", "peak_speed_mps", "peak_force_N"):
        assert math.isnan(row[key]), key
    line = csv_text([row]).splitlines()[1].split(",")
    assert line[COLUMNS.index("status")] == "invalid"
    assert line[COLUMNS.index("peak_force_N")] == "nan"
    from experiments.fault_campaign import summary_rows

    (s,) = summary_rows([row])
    assert s["invalid"] == 1 and s["cases"] == 0 and math.isnan(s["peak_force_max_N"])


def test_case_row_with_a_hand_scores_the_hand_force_against_the_iso_limits() -> None:
    """With the patient's arm the force is the grip sensor's: its peak (ticks and substeps)
    and the ISO/TS 15066 hand limits (transient 280 N, quasi-static 140 N over 0.5 s)."""
    t = np.arange(60) * 0.02
    rec = _record(np.where(t < 0.7 - 1e-9, 0.05, 0.0), trip_t=0.45)
    case = {"fault": "patient_pull", "joint": "all", "controller": "c", "t_fault_s": 0.4}

    def with_force(fx: np.ndarray, sub: np.ndarray) -> dict:
        ch = dict(rec.channels)
        ch["interaction_force"] = np.stack([fx, np.zeros(60)], axis=1)
        ch["fault_peak_hand_force"] = sub
        return case_row(case, RunRecord(t=rec.t, channels=ch, meta=dict(rec.meta)))

    calm = with_force(np.full(60, 30.0), np.where(t >= 0.4, 35.0, 0.0))
    assert calm["peak_force_N"] == pytest.approx(35.0) and calm["within_limits"]
    spike = with_force(np.full(60, 30.0), np.where(t >= 0.4, 0.0, 0.0) + (t == 0.6) * 290.0)
    assert spike["peak_force_N"] == pytest.approx(290.0) and not spike["within_limits"]
    held = with_force(np.where(t >= 0.4, 150.0, 30.0), np.where(t >= 0.4, 150.0, 0.0))
    assert held["peak_force_N"] == pytest.approx(150.0) and not held["within_limits"]  # > 140 N
    brief = with_force(np.where((t >= 0.4) & (t < 0.5), 150.0, 30.0), np.zeros(60))
    assert brief["peak_force_N"] == pytest.approx(150.0) and brief["within_limits"]  # mean < 140


def test_a_patient_campaign_runs_per_profile() -> None:
    c = Campaign(
        controllers=("pid",),
        faults=("supply_loss", "patient_pull"),
        n_times=1,
        settle=0.3,
        horizon=0.3,
        lap_fraction=0.05,
        patients=("relaxed", "rigid"),
    )
    cases = campaign_specs(c)
    assert [(k["patient"], k["fault"]) for k, _ in cases] == [
        ("relaxed", "supply_loss"),
        ("relaxed", "patient_pull"),
        ("rigid", "supply_loss"),
        ("rigid", "patient_pull"),
    ]
    assert {s.twin_config().patient.profile for _, s in cases} == {"relaxed", "rigid"}
    inline = run_campaign(c, backend="batch")  # every backend's records: test_determinism.py
    for r in inline:
        assert r["status"] in ("ok", "invalid")
        if r["status"] == "ok":  # the hand force is the grip sensor's: finite, a few N at least
            assert math.isfinite(r["peak_force_N"]) and r["peak_force_N"] > 1.0
        else:
            assert math.isnan(r["peak_force_N"])
    sup = [r for r in inline if r["fault"] == "supply_loss"]
    assert all(r["status"] == "ok" and r["detected"] for r in sup)


def test_patient_faults_need_a_patient_campaign() -> None:
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match="need the patient's arm: give --patient"):
        campaign_specs(Campaign(faults=("patient_spasm",)))
    with pytest.raises(ConfigError, match="--patient: unknown profile"):
        campaign_specs(Campaign(patients=("sleepy",)))


def test_the_profile_matrix_shows_the_worst_valid_case_and_says_why_a_cell_is_empty() -> None:
    from experiments.cmd_faults import profile_matrix

    def row(patient, status="ok", pre=False, travel=10.0, det=True, ok=True):
        return {
            "fault": "supply_loss",
            "patient": patient,
            "status": status,
            "pre_fault_trip": pre,
            "travel_mm": travel,
            "peak_speed_mps": 0.1,
            "peak_robot_speed_mps": 0.0 if ok else 0.04,
            "peak_force_N": 5.0,
            "detected": det,
            "within_limits": ok,
        }

    rows = [
        row("relaxed", travel=10.0),
        row("relaxed", travel=30.0, det=False, ok=False),  # the worst of the two, flagged
        row("spastic", status="invalid", travel=float("nan")),
        row("tremor", pre=True),
    ]
    table = profile_matrix(rows).splitlines()
    assert table[0] == "| fault | relaxed | spastic | tremor |"
    assert (
        table[2]
        == "| supply_loss | 30 mm, 0.04 / 0.10 m/s, 5 N, missed ✗ | 1 invalid | 1 stopped before |"
    )


def _pushed(speed: float, force_along: float, **extra: np.ndarray) -> dict:
    """``case_row`` of a record whose handle moves along +x at ``speed`` m/s from the fault on
    while the motors push it with ``force_along`` N along +x (negative: against the motion):
    by virtual work the motors deliver ``force_along * speed`` W into the linkage."""
    from twin.kinematics import jacobian

    t = np.arange(60) * 0.02
    rec = _record(np.where(t >= 0.4 - 1e-9, speed, 0.0), trip_t=0.45)
    tau = jacobian(0.3, 1.2).T @ np.array([force_along, 0.0])  # J^T F
    inside = np.tile([0.2, 0.2], (60, 1))  # the workspace is judged on its own (next test)
    ch = dict(rec.channels) | {"motor_torque": np.tile(tau, (60, 1)), "handle_xy": inside}
    ch |= extra
    case = {"fault": "x", "joint": "q1", "controller": "c", "t_fault_s": 0.4}
    return case_row(case, RunRecord(t=rec.t, channels=ch, meta=dict(rec.meta)))


def test_the_speed_limit_judges_robot_driven_motion_only() -> None:
    """0.4 m/s with the motors pushing along the motion (1 N: 0.4 W) is robot-driven and beyond
    0.25 m/s; the same motion against 1 N of braking (-0.4 W: the arm drives a braking robot)
    is the patient's: within the speed limit, its true speed still reported.  The threshold
    (twin.safety.ROBOT_POWER_MIN, 0.1 W) at 0.4 m/s is 0.25 N: strictly above it drives."""
    driven = _pushed(0.4, 1.0)
    assert driven["peak_robot_speed_mps"] == pytest.approx(0.4)
    assert driven["peak_speed_mps"] == pytest.approx(0.4)
    assert not driven["within_limits"] and driven["beyond"] == "robot_speed"
    assert driven["beyond_s"] == pytest.approx(0.4)  # from the onset's tick on
    braked = _pushed(0.4, -1.0)
    assert braked["peak_robot_speed_mps"] == 0.0 and braked["peak_speed_mps"] == pytest.approx(0.4)
    assert braked["within_limits"] and braked["beyond"] == "" and math.isnan(braked["beyond_s"])
    assert _pushed(0.4, 0.2497)["within_limits"]  # 0.0999 W
    assert not _pushed(0.4, 0.2503)["within_limits"]  # 0.1001 W
    # a robot-driven motion at the speed limit itself is within it (<=)
    assert _pushed(0.25, 1.0)["within_limits"] and not _pushed(0.2502, 1.0)["within_limits"]


def test_patient_driven_motion_is_judged_by_workspace_and_the_arm_loads() -> None:
    """Outside the workspace annulus (r > r_max), or the hand force loading the shoulder or
    the elbow beyond 16 N m, is beyond the limits whoever drives the motion."""
    from twin.safety import ARM_TORQUE_LIMIT, SafetyLimits

    r_max = SafetyLimits().workspace_radii[1]
    t = np.arange(60) * 0.02
    far = np.stack([np.where(t >= 0.6, r_max + 0.001, 0.3), np.zeros(60)], axis=1)
    out = _pushed(0.1, -1.0, handle_xy=far)
    assert out["beyond"] == "workspace" and not out["within_limits"]
    assert out["beyond_s"] == pytest.approx(0.6)
    edge = np.stack([np.where(t >= 0.6, r_max - 1e-6, 0.3), np.zeros(60)], axis=1)
    assert _pushed(0.1, -1.0, handle_xy=edge)["within_limits"]
    for j in (0, 1):  # shoulder, elbow
        load = np.zeros((60, 2))
        load[40, j] = ARM_TORQUE_LIMIT + 0.01
        assert _pushed(0.1, -1.0, arm_interaction_torque=load)["beyond"] == "arm_torque"
        load[40, j] = -ARM_TORQUE_LIMIT  # |tau| at the limit: within
        assert _pushed(0.1, -1.0, arm_interaction_torque=load)["within_limits"]
        load[10, j] = 40.0  # before the fault: not the fault's
        assert _pushed(0.1, -1.0, arm_interaction_torque=load)["within_limits"]


def test_robot_driven_speed_by_the_power_sign() -> None:
    """``robot_driven_speed``: the speed where sum(tau qd) > power_min, else 0."""
    from twin.safety import robot_driven_speed, robot_power

    tau = np.array([[2.0, -1.0], [2.0, 1.0], [0.0, 0.0], [-1.0, -1.0]])
    qd = np.array([[1.0, 1.0], [-0.5, 1.05], [3.0, 3.0], [1.0, 1.0]])
    np.testing.assert_allclose(robot_power(tau, qd), [1.0, 0.05, 0.0, -2.0])
    v = np.array([0.3, 0.3, 0.3, 0.3])
    np.testing.assert_allclose(robot_driven_speed(v, tau, qd), [0.3, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(robot_driven_speed(v, tau, qd, 0.04), [0.3, 0.3, 0.0, 0.0])
    # at the threshold exactly (0.1 W): not robot-driven (strictly above)
    assert (
        robot_driven_speed(np.array([0.3]), np.array([[0.1, 0.0]]), np.array([[1.0, 0.0]]))[0] == 0
    )
