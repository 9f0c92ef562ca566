"""Fault injection (twin.faults): each kind changes exactly what it claims, at its layer; the
definitions are validated naming section and key; a batch gives every twin its inline run."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from experiments.execute import execute
from experiments.running import build_parts, build_stages, run_spec
from experiments.spec import RunSpec
from twin.config import ConfigError
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.driver import pwm_to_voltage
from twin.faults import FAULT_KINDS, FaultError, fault_bits, parse_faults
from twin.loop import ClosedLoop
from twin.stages import TickStage

#: A twin with a noise-free counter, so a measurement fault is the only thing between the true
#: quantised angle and the reported one (the sensing stages' other effects stay on).
TWIN = {"payload": {"mass": 1.5}, "encoder": {"noise_counts": 0.0}}
T_FAULT = 0.4
K_FAULT = round(T_FAULT / ARTICLE_TS_ASSUMED_S)  # the tick at T_FAULT (16 at Ts = 0.025 s)
RES = 2 * math.pi / 60000  # encoder resolution (rad per count)


def _spec(*faults: dict, **kw) -> RunSpec:
    return RunSpec(controller="pid", duration=0.8, twin=TWIN, faults=list(faults), **kw)


@pytest.fixture(scope="module")
def baseline():
    return run_spec(_spec()).record


def _run(*faults: dict, **kw):
    res = run_spec(_spec(*faults, **kw))
    assert res.status == "ok", res.reason
    return res.record


def _quantised(q: np.ndarray) -> np.ndarray:
    return np.floor(q / RES + 1e-9) * RES


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("event", "needle"),
    [
        ({"kind": "encoder_melt", "start": 1.0}, "faults[0].kind: unknown fault kind"),
        ({"kind": "phase_open", "start": 1.0, "pwm": 3}, "faults[0]: unknown key(s) ['pwm']"),
        ({"kind": "phase_open", "joint": "q3", "start": 1.0}, "faults[0].joint must be one of"),
        ({"kind": "supply_sag", "joint": "q1", "start": 1.0}, "faults[0].joint: a supply_sag"),
        ({"kind": "phase_open"}, "faults[0].start (s) is required"),
        ({"kind": "phase_open", "start": -1.0}, "faults[0].start must be >= 0"),
        ({"kind": "phase_open", "start": 5.0}, "< the run's duration"),
        ({"kind": "phase_open", "start": "1"}, "faults[0].start must be a finite number"),
        ({"kind": "phase_open", "start": 1.0, "duration": 0}, "faults[0].duration must be > 0"),
        ({"kind": "supply_sag", "start": 1.0, "fraction": 1.2}, "faults[0].fraction"),
        ({"kind": "driver_stuck", "start": 1.0, "pwm": 300.0}, "faults[0].pwm must lie in"),
        ({"kind": "encoder_jump", "start": 1.0, "counts": 2.5}, "faults[0].counts must be an"),
        ({"kind": "encoder_noise", "start": 1.0, "counts": True}, "faults[0].counts must be a"),
        ({"kind": "overrun", "start": 1.0, "miss_every": 0}, "faults[0].miss_every"),
    ],
)
def test_bad_fault_definitions_are_refused_naming_section_and_key(event, needle) -> None:
    with pytest.raises(FaultError) as exc:
        parse_faults([event], duration=2.0)
    assert needle in str(exc.value)
    # the same through a run spec (a ConfigError: the CLI prints one line, exit 2)
    with pytest.raises(ConfigError) as exc2:
        RunSpec(controller="pid", duration=2.0, faults=[event])
    assert needle in str(exc2.value)


def test_unknown_kind_lists_the_valid_kinds() -> None:
    with pytest.raises(FaultError, match="valid kinds") as exc:
        parse_faults([{"kind": "x", "start": 0.0}])
    for kind in FAULT_KINDS:
        assert kind in str(exc.value)


def test_faults_round_trip_through_json_and_hash() -> None:
    spec = _spec({"kind": "encoder_jump", "joint": "q1", "start": 0.4, "counts": 50})
    back = RunSpec.from_json(spec.to_json())
    assert back == spec and back.hash == spec.hash
    assert back.faults[0]["counts"] == 50 and back.faults[0]["duration"] is None
    # an empty fault list and no supervisor leave the spec (and its hash) as before
    assert "faults" not in _spec().to_dict() and "supervisor" not in _spec().to_dict()
    assert _spec(supervisor={}).hash != _spec().hash


# ---------------------------------------------------------------------- each kind
def test_encoder_frozen_holds_the_measured_angle_while_the_shaft_moves(baseline) -> None:
    rec = _run({"kind": "encoder_frozen", "joint": "q1", "start": T_FAULT})
    i = rec.joint_names.index("q1")
    after = slice(K_FAULT, None)
    assert np.all(rec["q_meas"][after, i] == rec["q_meas"][K_FAULT, i])
    assert np.ptp(rec["q"][after, i]) > 50 * RES  # the shaft moved by many counts
    np.testing.assert_array_equal(rec["q_meas"][:K_FAULT], baseline["q_meas"][:K_FAULT])
    assert np.all(rec["fault_active"][after, i] == fault_bits("encoder_frozen"))
    assert np.all(rec["fault_active"][:K_FAULT] == 0) and np.all(rec["fault_active"][:, 1 - i] == 0)


def test_encoder_jump_offsets_the_count(baseline) -> None:
    rec = _run({"kind": "encoder_jump", "joint": "q12", "start": T_FAULT, "counts": -250})
    i = rec.joint_names.index("q12")
    offset = rec["q_meas"][:, i] - _quantised(rec["q"][:, i])
    np.testing.assert_allclose(offset[K_FAULT:], -250 * RES, atol=1e-12)
    np.testing.assert_allclose(offset[:K_FAULT], 0.0, atol=1e-12)
    np.testing.assert_allclose(  # the other joint's encoder is untouched
        rec["q_meas"][:, 1 - i], _quantised(rec["q"][:, 1 - i]), atol=1e-12
    )


def test_encoder_noise_burst_adds_whole_counts_inside_its_window_only() -> None:
    rec = _run(
        {"kind": "encoder_noise", "joint": "q1", "start": 0.2, "duration": 0.4, "counts": 40.0}
    )
    i = rec.joint_names.index("q1")
    counts = (rec["q_meas"][:, i] - _quantised(rec["q"][:, i])) / RES
    inside = (rec.t >= 0.2 - 1e-9) & (rec.t < 0.6 - 1e-9)
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    assert np.all(np.abs(counts[~inside]) < 1e-6)
    assert 20 < np.std(counts[inside]) < 80  # std 40 counts over 20 samples


def test_encoder_sign_flip_reports_the_motion_reversed() -> None:
    rec = _run({"kind": "encoder_sign", "joint": "q1", "start": T_FAULT})
    i = rec.joint_names.index("q1")
    dq_true = _quantised(rec["q"][:, i]) - _quantised(rec["q"][K_FAULT, i])
    dq_meas = rec["q_meas"][:, i] - rec["q_meas"][K_FAULT, i]
    np.testing.assert_allclose(dq_meas[K_FAULT:], -dq_true[K_FAULT:], atol=1e-12)
    assert np.ptp(dq_true[K_FAULT:]) > 20 * RES


def test_driver_stuck_applies_its_duty_whatever_the_command() -> None:
    rec = _run({"kind": "driver_stuck", "joint": "q12", "start": T_FAULT, "pwm": -180.0})
    i = rec.joint_names.index("q12")
    assert np.all(rec["pwm"][K_FAULT + 1 :, i] == -180.0)
    assert np.all(rec["pwm"][:K_FAULT, i] != -180.0)
    assert not np.allclose(rec["u_ctrl"][K_FAULT + 1 :, i], -180.0)  # the controller commands on


def test_phase_open_gives_zero_current_and_motor_torque() -> None:
    rec = _run({"kind": "phase_open", "joint": "q1", "start": T_FAULT + 0.003})  # mid-tick
    i = rec.joint_names.index("q1")
    after = slice(K_FAULT + 1, None)
    assert np.all(rec["motor_torque"][after, i] == 0.0)
    assert np.all(rec["current"][after, i] == 0.0)
    assert np.all(np.abs(rec["motor_torque"][after, 1 - i]) > 0)  # the other motor drives on
    assert np.all(np.abs(rec["qd"][after, i]) > 0)  # the joint still moves (no back-EMF brake)


def test_winding_short_gives_zero_volts_and_the_back_emf_braking_current() -> None:
    spec = _spec({"kind": "winding_short", "joint": "q1", "start": T_FAULT})
    rec = run_spec(spec).record
    cfg = spec.twin_config()
    i = rec.joint_names.index("q1")
    # from the third tick on: while the short first brakes the joint hard, the winding's L/R lag
    # (0.26 ms) shifts the current by K N qdd L / R^2, which the quasi-static law below omits
    after = slice(K_FAULT + 3, None)
    assert np.all(rec["voltage"][K_FAULT + 2 :, i] == 0.0)
    r_hot = cfg.motor.resistance * (
        1 + cfg.motor.tempcoef * (rec["temperature"][after, i] - cfg.motor.reference_temperature)
    )
    expected = -cfg.motor.output_constant * rec["qd"][after, i] / r_hot  # i = -K N qd / R(T)
    np.testing.assert_allclose(rec["current"][after, i], expected, rtol=0.02, atol=2e-3)


def test_supply_sag_scales_the_terminal_voltage() -> None:
    spec = _spec({"kind": "supply_sag", "start": T_FAULT, "fraction": 0.6})
    rec = run_spec(spec).record
    driver = spec.twin_config().driver
    after = slice(K_FAULT + 1, None)
    np.testing.assert_allclose(
        rec["voltage"][after], 0.6 * pwm_to_voltage(rec["pwm"][after], driver), rtol=1e-12
    )
    np.testing.assert_allclose(
        rec["voltage"][:K_FAULT], pwm_to_voltage(rec["pwm"][:K_FAULT], driver), rtol=1e-12
    )


def test_supply_loss_opens_every_winding() -> None:
    rec = _run({"kind": "supply_loss", "start": T_FAULT})
    after = slice(K_FAULT + 1, None)
    assert np.all(rec["voltage"][after] == 0.0) and np.all(rec["current"][after] == 0.0)
    assert np.all(rec["motor_torque"][after] == 0.0)


def test_overrun_holds_the_command_on_missed_ticks() -> None:
    rec = _run({"kind": "overrun", "start": T_FAULT, "duration": 0.2, "miss_every": 2})
    # the compute delay latches tick k's command mid-tick: u_ctrl is what the controller made;
    # the command the driver got after the stages is the record's pwm at the next tick
    u_sent = rec["pwm"][1:]  # pwm at t_{k+1} = tick k's command (after its delayed latch)
    k = np.arange(len(rec.t) - 1)
    window = (k >= K_FAULT) & (k < K_FAULT + round(0.2 / ARTICLE_TS_ASSUMED_S))  # the fault's ticks
    missed = window & ((k - K_FAULT) % 2 == 0)
    held = np.all(u_sent[missed] == u_sent[np.flatnonzero(missed) - 1], axis=1)
    assert held.all()
    ran = window & ~missed
    assert np.all(np.any(u_sent[ran] != u_sent[np.flatnonzero(ran) - 1], axis=1))


def test_payload_drop_equals_a_twin_without_payload() -> None:
    """A 1.5 kg payload dropped at t = 0 runs as the 0 kg twin (the mass is the model's)."""
    dropped = _run({"kind": "payload_drop", "start": 0.0})
    light = run_spec(
        RunSpec(
            controller="pid",
            duration=0.8,
            twin={"payload": {"mass": 0.0}, "encoder": {"noise_counts": 0.0}},
        )
    ).record
    np.testing.assert_allclose(dropped["q"], light["q"], atol=1e-9)
    heavy = _run()
    assert np.abs(heavy["q"] - light["q"]).max() > 1e-5  # the payload matters


def test_payload_drop_changes_the_handle_mass_and_reset_restores_it() -> None:
    spec = _spec({"kind": "payload_drop", "start": 0.2})
    plant, controller, reference = build_parts(spec)
    b = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "handle")
    m0 = float(plant.model.body_mass[b])
    loop = ClosedLoop(
        plant, controller, reference, Ts=spec.Ts, duration=0.4, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    assert plant.model.body_mass[b] == pytest.approx(m0 - 1.5)
    loop.reset()
    assert plant.model.body_mass[b] == m0


def test_the_peak_force_probe_sees_a_transient_shorter_than_a_tick() -> None:
    """A bridge stuck at full duty 3 ms into a tick and stopped by the supervisor 2 ms later:
    no tick sees the force, the substep probe does, bounded by the stall torque."""
    from experiments.fault_campaign import _handle_force
    from twin.kinematics import jacobian

    spec = _spec(
        {"kind": "driver_stuck", "joint": "q1", "start": T_FAULT + 0.003, "pwm": 255.0},
        supervisor={"reaction": "category"},  # driver off (cause-aware: shorted, braking)
    )
    rec = run_spec(spec).record
    after = slice(K_FAULT + 1, None)
    assert _handle_force(rec)[after].max() < 1e-9  # the ticks see nothing (stopped in between)
    peak = rec["fault_peak_force"]
    assert np.all(peak[: K_FAULT + 1] == 0.0)
    cfg = spec.twin_config()
    i = rec.joint_names.index("q1")
    stall = cfg.motor.output_constant * cfg.driver.supply_voltage / cfg.motor.resistance
    q = rec["q"][K_FAULT]
    tau = np.zeros(2)
    tau[i] = stall
    bound = np.linalg.norm(np.linalg.solve(jacobian(q[0], q[1]).T, tau)) * 1.2
    assert 0.3 * bound < peak.max() <= bound  # most of a stall torque, never more


def test_patient_spasm_raises_the_named_muscles() -> None:
    from twin.patient import MUSCLES

    specs = [
        RunSpec(
            controller="pid",
            duration=0.7,
            twin={"patient": {"profile": profile}},
            seed=n,
            faults=[{"kind": "patient_spasm", "start": 0.4, "muscles": muscles, "level": 0.4}],
        )
        for n, (profile, muscles) in enumerate((("relaxed", "flexors"), ("spastic", "extensors")))
    ]
    inline = {r.spec.hash: r for r in execute(specs)}
    relaxed = inline[specs[0].hash].record
    ex = relaxed["muscle_excitation"]
    flex = np.array([m.endswith("f") for m in MUSCLES])
    assert np.all(ex[:K_FAULT] == 0.0)  # a relaxed arm: no drive before the spasm
    np.testing.assert_array_equal(ex[K_FAULT + 1 :][:, flex], 0.4)
    np.testing.assert_array_equal(ex[K_FAULT + 1 :][:, ~flex], 0.0)
    spastic = inline[specs[1].hash].record["muscle_excitation"]
    assert np.all(spastic[K_FAULT + 1 :][:, ~flex] >= 0.4)  # at least the spasm's level
    assert np.any(relaxed["fault_active"][K_FAULT:] == fault_bits("patient_spasm"))


def test_patient_spasm_needs_the_arm() -> None:
    with pytest.raises(ConfigError, match=r"faults\[0\].kind: a patient_spasm needs"):
        RunSpec(controller="pid", duration=1.0, faults=[{"kind": "patient_spasm", "start": 0.5}])
    with pytest.raises(FaultError, match=r"faults\[0\].muscles must be one of"):
        parse_faults([{"kind": "patient_spasm", "start": 0.5, "muscles": "biceps"}])


class _SubstepRecorder(TickStage):
    """Test probe: the true joint angles at every physics substep, read off MjData."""

    name = "substep_recorder"

    def reset(self, loop) -> None:
        m = loop.plant.model
        self.adr = [int(m.jnt_qposadr[m.joint(n).id]) for n in ("q1", "q12")]
        self.dt, self.Ts = loop.plant.timestep, loop.Ts
        self.t: list[float] = []
        self.q: list[np.ndarray] = []

    def interrupts(self, k, nstep):
        return range(nstep)

    def on_interrupt(self, k, j, plant) -> None:
        self.t.append(k * self.Ts + j * self.dt)
        self.q.append(plant.data.qpos[self.adr].copy())


def test_the_substep_probes_see_a_runaway_stopped_within_a_tick() -> None:
    """q1's bridge stuck at full reverse duty 3 ms into a tick, the supervisor opens it 2 ms
    later: the handle's speed peaks between two ticks.  The probes (fault_peak_speed,
    fault_peak_robot_speed, fault_travel) match a finite difference of the handle path over
    every substep (closed-form forward kinematics of the true angles); the ticks alone see a
    peak at least 10 % lower."""
    from experiments.assemble import parts
    from twin.kinematics import forward
    from twin.loop import ClosedLoop
    from twin.safety import handle_speed

    t_f = T_FAULT + 0.003
    spec = _spec(
        {"kind": "driver_stuck", "joint": "q1", "start": t_f, "pwm": -255.0}, supervisor={}
    )
    a = parts(spec)
    probe = _SubstepRecorder()
    loop = ClosedLoop(
        a.plant,
        a.controller,
        a.reference,
        Ts=spec.Ts,
        duration=spec.duration,
        meta=spec.record_meta(),
        limits=spec.safety_limits(),
        stages=[*a.stages, probe],
        single=True,
    )
    rec = loop.run()
    plain = run_spec(spec).record  # the recorder changes nothing
    np.testing.assert_array_equal(rec["fault_peak_speed"], plain["fault_peak_speed"])
    t, q = np.array(probe.t), np.array(probe.q)
    keep = (t >= t_f - 1e-9) & (t <= rec.t[-1] + 1e-9)  # onset .. the last recorded tick
    xy = forward(q[keep, 0], q[keep, 1])
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    v_fd = step / probe.dt
    after = rec.t >= t_f
    peak = float(np.nanmax(rec["fault_peak_speed"][after]))
    assert peak == pytest.approx(v_fd.max(), rel=0.03)
    assert handle_speed(rec)[after].max() < 0.9 * v_fd.max()  # the ticks miss the peak
    assert np.all(rec["fault_peak_speed"][~after] == 0.0)
    assert float(rec["fault_travel"].sum()) == pytest.approx(step.sum(), rel=1e-6)
    assert np.isnan(rec["fault_peak_hand_force"]).all()  # no arm
    # the runaway is robot-driven up to the open bridge (its peak, the speed's); over every
    # tick whose whole interval follows the stop (driver off: no current, no torque, 0 W)
    # the coasting handle is not
    robot = rec["fault_peak_robot_speed"]
    assert float(np.nanmax(robot[after])) == pytest.approx(v_fd.max(), rel=0.03)
    stopped = np.concatenate([[False], rec["supervisor_state"][:-1] == 2])
    assert stopped.sum() >= 3 and np.all(robot[stopped] == 0.0)
    assert np.all(rec["fault_peak_speed"][stopped] > 0.0)  # while the handle still moves


#: The arm's elbow flexor (models/arm/arm.xml, README's muscle table): peak force (N), optimal
#: fibre and tendon slack lengths (m), lmin / lmax; the force-length curve is MuJoCo's documented
#: piecewise quadratic (FL = 1 at L0, 0 at lmin / lmax).  Its moment arm and tendon length at a
#: posture: central differences of the standalone arm's spatial tendon (_ef_geometry).
EF_F0, EF_L0, EF_LT, LMIN, LMAX = 976.17, 0.0915, 0.0570, 0.3574, 3.0


def _ef_geometry(qs: float, qe: float) -> tuple[float, float]:
    """(moment arm m, tendon length m) of the elbow flexor, from MuJoCo's tendon of arm.xml."""
    import mujoco

    m = mujoco.MjModel.from_xml_path("models/arm/arm.xml")
    d = mujoco.MjData(m)
    tid = m.tendon("ef_tendon").id

    def length(q: float) -> float:
        d.qpos[:] = [qs, q]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        return float(d.ten_length[tid])

    h = 1e-6
    return -(length(qe + h) - length(qe - h)) / (2 * h), length(qe)


def _fl(L: float) -> float:
    a, b = 0.5 * (LMIN + 1), 0.5 * (1 + LMAX)
    if L <= LMIN or L >= LMAX:
        return 0.0
    if L <= a:
        return 0.5 * ((L - LMIN) / (a - LMIN)) ** 2
    if L <= 1:
        return 1 - 0.5 * ((1 - L) / (1 - a)) ** 2
    if L <= b:
        return 1 - 0.5 * ((L - 1) / (b - 1)) ** 2
    return 0.5 * ((LMAX - L) / (LMAX - b)) ** 2


def test_patient_pull_is_a_hand_force_toward_the_body_and_nothing_before() -> None:
    """A 40 N pull toward the body (rise 0.1 s) while the robot holds the handle (an ellipse at
    omega = 1e-3 rad/s: it stands still): before the onset the run is the run without it; during
    the rise only the elbow flexor is excited, at the closed form F s(t) |J_e . d| / (F0 r FL)
    (a force through the shoulder needs no shoulder torque); once held, the robot's force on the
    hand has changed by -F d within 8 %, d = (shoulder - grip) / |shoulder - grip|."""
    from twin.config import TwinConfig
    from twin.patient import MUSCLES, hand_jacobian, hand_position

    hold = {"kind": "ellipse", "omega": 1e-3}
    twin = {"patient": {"profile": "relaxed"}}
    pull = {
        "kind": "patient_pull",
        "start": T_FAULT,
        "force": 40.0,
        "direction": "toward_body",
        "rise": 0.1,
    }
    base, pulled = (
        RunSpec(controller="pid", duration=1.0, twin=twin, reference=hold, faults=f, seed=3)
        for f in ([], [pull])
    )
    rb, rp = run_spec(base).record, run_spec(pulled).record
    for name in ("q", "interaction_force", "muscle_excitation", "arm_q"):
        np.testing.assert_array_equal(rp[name][: K_FAULT + 1], rb[name][: K_FAULT + 1], name)
    assert np.all(rp["fault_active"][:K_FAULT] == 0)
    assert np.all(rp["fault_active"][K_FAULT:] == fault_bits("patient_pull"))
    pat = TwinConfig.from_dict(twin).patient
    shoulder = np.array([pat.shoulder_x, pat.shoulder_y])
    ex = rp["muscle_excitation"]
    ef = MUSCLES.index("ef")
    for k in range(K_FAULT, K_FAULT + 6):  # the rise: 0.40 .. 0.50 s
        qs, qe = rp["arm_q"][k]
        grip = hand_position(qs, qe, shoulder, pat.heading)
        d = (shoulder - grip) / np.linalg.norm(shoulder - grip)
        s = 0.5 * (1 - math.cos(math.pi * min((rp.t[k] - T_FAULT) / 0.1, 1.0)))
        tau_e = hand_jacobian(qs, qe, pat.heading)[:, 1] @ (40.0 * s * d)
        r, length = _ef_geometry(qs, qe)
        L = (length - EF_LT) / EF_L0
        # the drive uses the arm's posture model of the tendon (twin.patient.PatientIndex:
        # within 0.1 % of MuJoCo's moment arm here) and the table's rounded L0 / LT
        assert ex[k, ef] == pytest.approx(tau_e / (EF_F0 * r * _fl(L)), rel=3e-3, abs=1e-12)
        others = np.delete(ex[k], ef)
        np.testing.assert_allclose(others, 0.0, atol=1e-12)
    F = np.linalg.norm(rp["interaction_force"] - rb["interaction_force"], axis=1)
    assert np.all(np.diff(F[K_FAULT : K_FAULT + 6]) > 0)  # rises through the rise time
    held = rp.t >= 0.8  # 0.3 s after the rise
    dF = (rp["interaction_force"] - rb["interaction_force"])[held].mean(axis=0)
    qs, qe = rp["arm_q"][held].mean(axis=0)
    grip = hand_position(qs, qe, shoulder, pat.heading)
    d = (shoulder - grip) / np.linalg.norm(shoulder - grip)
    assert np.linalg.norm(dF - (-40.0 * d)) < 0.08 * 40.0
    assert rp["hand_gap"].max() < 1e-5  # the hand stayed connected (a valid run)


def test_patient_pull_pulls_the_hand() -> None:
    specs = [
        RunSpec(
            controller="pid",
            duration=0.6,
            twin={"patient": {"profile": p}},
            seed=n,
            faults=[{"kind": "patient_pull", "start": 0.3, "direction": dn, "force": 25.0}],
        )
        for n, (p, dn) in enumerate((("relaxed", "+x"), ("spastic", "away_from_body")))
    ]
    inline = {r.spec.hash: r for r in execute(specs)}
    hand = inline[specs[0].hash].record["fault_peak_hand_force"]
    k0 = round(0.3 / ARTICLE_TS_ASSUMED_S)  # the onset's tick
    assert np.all(hand[:k0] == 0.0) and np.all(np.isfinite(hand)) and hand[k0 + 1 :].max() > 5.0


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ({"direction": "up"}, r"faults\[0\].direction must be one of"),
        ({"force": 0.0}, r"faults\[0\].force \(peak hand force, N\) must lie in \(0, 280"),
        ({"force": "40"}, r"faults\[0\].force must be a finite number"),
        ({"rise": -0.1}, r"faults\[0\].rise \(rise time, s\) must be >= 0"),
        ({"rise": 0.3, "duration": 0.2}, r"faults\[0\].rise \(0.3 s\) must not exceed"),
        ({"joint": "q1"}, r"faults\[0\].joint: a patient_pull fault acts on the whole robot"),
        ({"torque": 3.0}, r"faults\[0\]: unknown key\(s\) \['torque'\]"),
    ],
)
def test_bad_patient_pulls_are_refused_naming_the_key(extra, needle) -> None:
    with pytest.raises(FaultError, match=needle):
        parse_faults([{"kind": "patient_pull", "start": 0.5, **extra}])


def test_patient_pull_needs_the_arm() -> None:
    with pytest.raises(ConfigError, match=r"faults\[0\].kind: a patient_pull needs"):
        RunSpec(controller="pid", duration=1.0, faults=[{"kind": "patient_pull", "start": 0.5}])
