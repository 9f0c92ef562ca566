"""The patient at the handle: arm model, closed chain, force sensor, passive and reflex forces,
profiles, batch = inline, refused parameters (docs/patient.md)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.batch import BatchedPlant
from twin.config import ConfigError, PatientConfig, TwinConfig
from twin.patient import (
    ASHWORTH_GRADES,
    PROFILES,
    REFLEX_SHOULDER,
    MuscleDrive,
    ashworth_data,
    ashworth_fields,
    ashworth_grade,
    profile_overrides,
)

# independent values: the arm's README (Winter 2009 for a 68 kg, 1.67 m adult)
L1, L2 = 0.31, 0.34
HEADING = -math.pi / 2
REST = np.array([-0.8308, 1.5708])


def _twin(profile: str, **fields: float) -> dict:
    cfg = TwinConfig().with_overrides(
        profile_overrides(profile) | {f"patient.{k}": v for k, v in fields.items()}
    )
    return cfg.to_dict()


def _run(profile: str, *, duration: float = 2.0, omega: float = 1.0, **fields: float):
    spec = RunSpec(
        twin=_twin(profile, **fields),
        controller="pid",
        duration=duration,
        reference={"kind": "ellipse", "omega": omega},
        score_start=duration / 2,
    )
    res = run_spec(spec)
    assert res.ok, res.reason
    return res


def _jacobian(q: np.ndarray) -> np.ndarray:
    """Textbook two-link planar Jacobian of the grip (base frame), written out here."""
    a1 = HEADING + q[:, 0]
    a2 = a1 + q[:, 1]
    J = np.zeros((len(q), 2, 2))
    J[:, 0, 0] = -L1 * np.sin(a1) - L2 * np.sin(a2)
    J[:, 0, 1] = -L2 * np.sin(a2)
    J[:, 1, 0] = L1 * np.cos(a1) + L2 * np.cos(a2)
    J[:, 1, 1] = L2 * np.cos(a2)
    return J


def test_arm_model_matches_its_sources() -> None:
    """Masses (Winter: 0.028 M and 0.022 M of 68 kg), lengths and six muscles with activation."""
    m = mujoco.MjModel.from_xml_path("models/arm/arm.xml")
    assert m.nu == 6 and m.na == 6
    assert all(m.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_MUSCLE for i in range(6))
    assert m.body("upper").mass[0] == pytest.approx(0.028 * 68, rel=1e-3)
    assert m.body("forearm").mass[0] == pytest.approx(0.022 * 68, rel=1e-3)
    assert m.body("forearm").pos[0] == pytest.approx(L1)
    assert m.site("hand").pos[0] == pytest.approx(L2)
    # spatial tendons: each muscle pulls on the joints it crosses, flexors shorten as the joint
    # flexes (moment arms vs Arm26 in tests/test_arm_muscles.py)
    d = mujoco.MjData(m)
    d.qpos[:] = REST
    mujoco.mj_forward(m, d)
    moment = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(
        moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind
    )
    sign = np.sign(np.where(np.abs(moment) > 1e-9, -moment, 0.0))  # moment arm = -dl/dq
    np.testing.assert_array_equal(sign, [[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [-1, -1]])


def test_no_patient_leaves_the_twin_unchanged() -> None:
    """Profile none: no arm, no new channel, the same structure key as before the section."""
    base = TwinConfig()
    assert base.structure_key() == tuple(
        (n, s.structure_key())
        for n, s in zip(base.section_types(), base.sections(), strict=True)
        if n != "patient" and s.structure_key()
    )
    plant = BatchedPlant.from_scene("coupled", base)
    assert plant.patient_index is None and plant.model.nu == 2
    assert "interaction_force" not in plant.readouts()
    withp = TwinConfig.from_dict(_twin("relaxed"))
    assert withp.structure_key() != base.structure_key()


def test_closed_chain_holds_along_the_ellipse() -> None:
    """Hand–handle gap < 1e-5 m (and the robot's loop) on every tick, relaxed and spastic."""
    for profile in ("spastic", "rigid"):
        rec = _run(profile, duration=2.0).record
        assert rec["hand_gap"].max() < 1e-5, profile
        assert rec["loop_gap"].max() < 1e-5, profile


def test_force_sensor_is_the_constraint_force() -> None:
    """The sensor's force equals the connect's constraint force, and Jᵀ F the arm-side joint
    torques of the constraint (qfrc_constraint), within 1e-3 relative, at driven states."""
    plant = BatchedPlant.from_scene("coupled", TwinConfig.from_dict(_twin("rigid")))
    m, d = plant.model, plant.data
    ix = plant.patient_index
    eq = m.equality("arm_hand_cuff").id
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(12):
        plant.apply(rng.uniform(-120, 120, 2))
        plant.apply_muscles(rng.uniform(0, 0.3, 6))
        plant.advance(20)
        values = {k: v[0] for k, v in plant.readouts().items()}  # the one twin
        F = values["interaction_force"]
        rows = [
            i
            for i in range(d.nefc)
            if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_EQUALITY and d.efc_id[i] == eq
        ]
        efc = d.efc_force[rows][:2]  # connect rows: world x, y, z of the force on body 1 (hand)
        assert np.linalg.norm(F) > 0.1
        np.testing.assert_allclose(F, efc, rtol=1e-3, atol=1e-3 * np.linalg.norm(efc))
        # arm joints away from their limits: the constraint torque is the connect's alone
        limits = [
            i for i in range(d.nefc) if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
        ]
        if not limits:
            tau = d.qfrc_constraint[ix.dadr]
            np.testing.assert_allclose(
                values["arm_interaction_torque"], tau, rtol=1e-3, atol=1e-3 * np.abs(tau).max()
            )
            J = _jacobian(values["arm_q"][None])[0]
            np.testing.assert_allclose(J.T @ F, tau, rtol=1e-3, atol=1e-3 * np.abs(tau).max())
            checked += 1
    assert checked >= 6


def test_relaxed_arm_moved_slowly_feels_its_passive_stiffness() -> None:
    """Moved slowly (omega 0.1 rad/s), a relaxed arm's force is ``J^-T (K (q - q_rest) + B qd -
    tau_muscles)`` (closed form of the static arm, textbook Jacobian; ``tau_muscles`` the
    muscles' passive force-length torque, recorded): 0.5 s means within 3 %."""
    K, B = np.array([20.0, 15.0]), np.array([0.2, 0.15])
    rec = _run(
        "relaxed", duration=4.0, omega=0.1, stiffness_shoulder=K[0], stiffness_elbow=K[1]
    ).record
    q, qd, F = rec["arm_q"], rec["arm_qd"], rec["interaction_force"]
    tau = K * (q - REST) + B * qd - rec["arm_muscle_torque"]
    Fp = np.linalg.solve(np.transpose(_jacobian(q), (0, 2, 1)), tau[..., None])[..., 0]
    sel = np.flatnonzero(rec.t >= 1.0)
    win = 25  # 0.5 s
    for i in range(0, len(sel) - win + 1, win):
        w = sel[i : i + win]
        got, want = F[w].mean(axis=0), Fp[w].mean(axis=0)
        assert np.linalg.norm(want) > 3.0
        assert np.linalg.norm(got - want) < 0.03 * np.linalg.norm(want)


def test_spastic_arm_flexes_its_elbow_along_the_ellipse() -> None:
    """Along the same stretch of the path (ellipse phase 0.5-2 rad) the spastic arm (MAS 2, no
    noise) holds a flexing elbow torque the relaxed arm has not, at every speed: the ellipse keeps
    the elbow (up to 114 deg) past MAS 2's static threshold (118 deg), so the reflex's length term
    acts there (docs/patient.md, "relaxed vs spastic")."""
    for omega in (0.5, 2.0):
        tau = {}
        for profile in ("relaxed", "spastic"):
            rec = _run(profile, duration=2.0 / omega, omega=omega, noise=0.0).record
            sel = rec.t * omega > 0.5
            assert rec["arm_q"][sel, 1].max() < ashworth_data(2.0)["threshold_angle"]
            tau[profile] = rec["arm_muscle_torque"][sel, 1].mean()
            if profile == "relaxed":
                assert rec["muscle_excitation"].max() == 0.0
            else:
                active = rec["muscle_excitation"][sel][:, [2, 4]].max(axis=1) > 0
                assert active.mean() > 0.8  # tonic: silent only while the elbow flexes fast
        assert tau["spastic"] > tau["relaxed"] + 0.05, tau


def test_reflex_law_by_hand() -> None:
    """One update of the drive: e = gain (l + mu v - lambda)+ of the stretch ``delay`` ago on the
    elbow flexors only, lambda their fibre length at the threshold angle (hand-worked from the
    plant's own fibre lengths; no noise, no tremor, no voluntary drive)."""
    cfg = TwinConfig.from_dict(
        _twin(
            "relaxed",
            reflex_gain=0.3,
            reflex_threshold_angle=2.0,
            reflex_mu=0.25,
            reflex_delay=0.002,
        )
    )

    class FakeLoop:
        plant = BatchedPlant.from_scene("coupled", cfg)
        nstep = 40
        handle_ref = None

    drive = MuscleDrive([cfg], Ts=0.02)
    drive.reset(FakeLoop())  # type: ignore[arg-type]
    ix = FakeLoop.plant.patient_index
    lam = ix.fibre_length(np.array([REFLEX_SHOULDER, 2.0]))
    qs = [np.array([-0.8, 1.2 + 0.1 * i]) for i in range(4)]
    vs = [np.array([0.3, -0.2, 0.5, 0.1, 0.8, -0.4]) * (i + 1) for i in range(4)]
    e = [
        drive.excitation(0.001 * i, {"q": q[None], "stretch_velocity": v[None]})[0]
        for i, (q, v) in enumerate(zip(qs, vs, strict=True))
    ]
    gain = 0.3 * np.array([0, 0, 1, 0, 1, 0])
    # delay 2 ms = 2 updates: the excitation at update 3 uses the stretch of update 1
    for k, src in ((0, 0), (3, 1)):
        s = ix.fibre_length(qs[src]) + 0.25 * vs[src]
        want = np.clip(gain * np.maximum(s - lam, 0), 0, 1)
        np.testing.assert_allclose(e[k], want, atol=1e-12)
    assert e[3][[2, 4]].min() > 0 and e[3][[0, 1, 3, 5]].max() == 0


def test_ashworth_grades_follow_the_published_regressions() -> None:
    """Grades 0, 1, 1+, 2, 3, 4: the threshold angle 180 - (73.37 - 5.70 G) deg, K and B of
    McCrea et al.'s regressions at 68 kg; the calibrated gain and non-neural stiffness rise with
    the grade; 1+ is 1.5; anything else is refused."""
    th = [ashworth_data(g)["threshold_angle"] for g in ASHWORTH_GRADES]
    np.testing.assert_allclose(
        np.degrees(th), [106.63, 112.33, 115.18, 118.03, 123.73, 129.43], atol=1e-9
    )
    assert ashworth_data("1+")["stiffness"] == pytest.approx(
        (2.22e-4 * 1.5 + 1.62e-4) * 68 * 180 / math.pi
    )
    gains = [ashworth_fields(g)["reflex_gain"] for g in ASHWORTH_GRADES]
    knn = [ashworth_fields(g)["nonneural_stiffness"] for g in ASHWORTH_GRADES]
    assert gains == sorted(gains) and knn == sorted(knn) and gains[0] == 0 == knn[0]
    assert ashworth_grade("1+") == 1.5
    for bad in ("2.5", "5", "x", "-1"):
        with pytest.raises(ConfigError, match="Ashworth"):
            ashworth_grade(bad)


@pytest.mark.parametrize("profile", sorted(p for p in PROFILES if p != "none"))
def test_profiles_are_deterministic_with_their_seed(profile: str) -> None:
    a = _run(profile, duration=0.6).record
    b = _run(profile, duration=0.6).record
    np.testing.assert_array_equal(a["interaction_force"], b["interaction_force"])
    if PROFILES[profile].get("noise", 0) > 0:
        c = _run(profile, duration=0.6, seed=7).record
        assert not np.array_equal(a["muscle_excitation"], c["muscle_excitation"])


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"patient.profile": "sleepy"}, "patient.profile"),
        ({"patient.cocontraction": 0.2}, "patient.cocontraction"),  # profile none
        ({"patient.profile": "relaxed", "patient.strength": 0.0}, "patient.strength"),
        ({"patient.profile": "relaxed", "patient.reflex_delay": 0.5}, "patient.reflex_delay"),
        (
            {"patient.profile": "relaxed", "patient.tremor_frequency": 40.0},
            "patient.tremor_frequency",
        ),
        ({"patient.profile": "relaxed", "patient.shoulder_y": 2.0}, "patient.shoulder_x"),
        ({"patient.profile": "relaxed", "patient.heading": 1.57}, "patient.heading"),
        ({"patient.profile": "relaxed", "patient.noise": -0.1}, "patient.noise"),
        ({"patient.profile": "relaxed", "patient.seed": 1.5}, "patient.seed"),
        ({"patient.profile": 3}, "patient.profile"),
    ],
)
def test_bad_patient_parameters_are_refused(override: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        TwinConfig().with_overrides(override)


def test_cli_patient_flag_and_set(tmp_path) -> None:
    from experiments.cli import main

    out = tmp_path / "run"
    rc = main(
        [
            "ellipse",
            "--patient",
            "rigid",
            "--set",
            "patient.cocontraction=0.1",
            "--duration",
            "0.4",
            "--controller",
            "pid",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    import json

    spec = json.loads((out / "config.json").read_text())
    pat = spec["spec"]["twin"]["patient"] if "spec" in spec else spec["twin"]["patient"]
    assert pat["profile"] == "rigid" and pat["cocontraction"] == 0.1
    assert PatientConfig(**pat).enabled
    assert main(["ellipse", "--patient", "sleepy", "--duration", "0.4", "--out", str(out)]) == 2


def test_a_profile_named_in_a_file_means_its_preset() -> None:
    """``{"patient": {"profile": "spastic"}}`` is the spastic preset; ``--set
    patient.profile=tremor`` on it resets the drive fields to tremor's, keeps the geometry."""
    cfg = TwinConfig.from_dict({"patient": {"profile": "spastic", "shoulder_x": 0.12}})
    assert cfg.patient.reflex_gain == PROFILES["spastic"]["reflex_gain"] > 0
    tremor = cfg.with_overrides({"patient.profile": "tremor"})
    assert tremor.patient.reflex_gain == 0.0
    assert tremor.patient.tremor_amplitude == PROFILES["tremor"]["tremor_amplitude"]
    assert tremor.patient.shoulder_x == 0.12
    assert TwinConfig.from_dict(tremor.to_dict()) == tremor


def test_patient_metrics_and_force_limits() -> None:
    """Metrics from the record's channels (hand-computed here), and the ISO/TS 15066 hand
    limits flag a run whose force exceeds them (limits lowered to a value the run crosses)."""
    from twin.metrics import patient_metrics
    from twin.safety import SafetyLimits, assess

    res = _run("rigid", duration=1.0)
    rec = res.record
    m = res.metrics["patient"]
    sel = rec.t >= 0.5
    F = rec["interaction_force"][sel]
    mag = np.hypot(F[:, 0], F[:, 1])
    assert m["peak_force_n"] == pytest.approx(mag.max())
    assert m["rms_force_n"] == pytest.approx(math.sqrt(float(np.mean(mag**2))))
    i = int(np.argmax(mag))
    assert m["peak_force_direction_deg"] == pytest.approx(
        math.degrees(math.atan2(F[i, 1], F[i, 0]))
    )
    # work = sum of F . v_hand Ts, v_hand from the textbook Jacobian and the arm's velocities
    J = _jacobian(rec["arm_q"][sel])
    v = np.einsum("nij,nj->ni", J, rec["arm_qd"][sel])
    assert m["work_on_patient_j"] == pytest.approx(float(np.sum(F * v) * rec.Ts), rel=1e-9)
    assert patient_metrics(rec, start=0.5) == m
    ok = res.safety
    assert "interaction_force_transient" in ok["checked"] and not [
        v for v in ok["violations"] if v["name"].startswith("interaction_force")
    ]
    assert SafetyLimits().interaction_force_quasi_static_max == 140.0  # ISO/TS 15066 Table A.2
    low = SafetyLimits(
        interaction_force_transient_max=0.5 * mag.max(),
        interaction_force_quasi_static_max=0.5 * mag.mean(),
    )
    names = {v["name"] for v in assess(rec, low, start=0.5)["violations"]}
    assert {"interaction_force_transient", "interaction_force_quasi_static"} <= names
    near = SafetyLimits(arm_range_margin=3.0)  # no arm posture is 3 rad inside both ends
    assert "arm_range:shoulder" in {v["name"] for v in assess(rec, near)["violations"]}
    # a hand torn off the handle makes the run invalid, like an open loop closure
    assert ok["valid"] and "hand_gap" in ok["checked"]
    rec.channels["hand_gap"] = rec["hand_gap"].copy()
    rec.channels["hand_gap"][-1] = 2e-5
    assert not assess(rec)["valid"]


def test_joint_loads_on_the_patient_and_their_limits() -> None:
    """Shoulder / elbow torques of the hand force: r x F by hand from the segment lengths of the
    arm's README (shoulder -> grip and elbow -> grip lever arms), against the record and the
    metrics; the default 16 N m limits (half of 32 N m = 3.0 N m / 9.4 %, Ekstrand et al. 2015)
    hold on this run, a limit below the run's peak is flagged with that peak as its worst."""
    from twin.safety import ARM_TORQUE_LIMIT, SafetyLimits, assess

    res = _run("rigid", duration=1.0)
    rec, m = res.record, res.metrics["patient"]
    q, F = rec["arm_q"], rec["interaction_force"]
    a1 = HEADING + q[:, 0]
    a2 = a1 + q[:, 1]
    fx, fy = (L2 * np.cos(a2), L2 * np.sin(a2))  # elbow -> grip
    ux, uy = (L1 * np.cos(a1) + fx, L1 * np.sin(a1) + fy)  # shoulder -> grip
    tau_s = ux * F[:, 1] - uy * F[:, 0]
    tau_e = fx * F[:, 1] - fy * F[:, 0]
    np.testing.assert_allclose(rec["arm_interaction_torque"], np.c_[tau_s, tau_e], atol=1e-9)
    sel = rec.t >= 0.5
    assert m["peak_shoulder_torque_nm"] == pytest.approx(np.abs(tau_s[sel]).max(), rel=1e-9)
    assert m["peak_elbow_torque_nm"] == pytest.approx(np.abs(tau_e[sel]).max(), rel=1e-9)
    assert m["peak_arm_torque_nm"] == [m["peak_shoulder_torque_nm"], m["peak_elbow_torque_nm"]]
    assert ARM_TORQUE_LIMIT == 16.0 == round(0.5 * 3.0 / 0.094)
    ok = res.safety
    assert {"arm_torque:shoulder", "arm_torque:elbow"} <= set(ok["checked"])
    assert not [v for v in ok["violations"] if v["name"].startswith("arm_torque")]
    peak_e = m["peak_elbow_torque_nm"]
    low = SafetyLimits(elbow_torque_max=0.5 * peak_e)
    bad = {v["name"]: v for v in assess(rec, low, start=0.5)["violations"]}
    assert set(bad) == {"arm_torque:elbow"}
    assert bad["arm_torque:elbow"]["worst"] == pytest.approx(peak_e)
    assert bad["arm_torque:elbow"]["unit"] == "N m"
    with pytest.raises(ConfigError, match="shoulder_torque_max"):
        SafetyLimits(shoulder_torque_max=-1.0).validate()


def test_videos_draw_the_arm_and_the_force_arrow() -> None:
    """A record of a run with a patient poses a twin with the arm (the hand follows the
    handle); the force arrow is drawn from the hand along the force."""
    from PIL import Image, ImageDraw

    from twin.visual.render import FORCE_RGBA, draw_arrow, poser_for

    rec = _run("rigid", duration=0.4).record
    poser = poser_for(rec)
    assert poser.patient_index is not None
    poser.set_joint_angles(rec["q"][-1])
    hand = poser.data.site_xpos[poser.model.site("arm_hand").id]
    handle = poser.data.site_xpos[poser.model.site("handle").id]
    assert np.linalg.norm(hand - handle) < 1e-9
    img = Image.new("RGB", (100, 100))
    draw_arrow(ImageDraw.Draw(img), np.array([[10.0, 50.0], [90.0, 50.0]]), FORCE_RGBA, 3)
    px = np.asarray(img)
    rgb = [round(255 * c) for c in FORCE_RGBA[:3]]
    assert (px[50, 20] == rgb).all() and (px[50, 88] == rgb).all() and not px[10, 50].any()


def test_sweep_over_patient_profiles(tmp_path) -> None:
    """``--grid patient.profile=...`` (a named dimension) runs on the batch backend; the summary
    lists every profile (no figure over a non-numeric axis)."""
    from experiments.cli import main

    out = tmp_path / "sweep"
    rc = main(
        [
            "sweep",
            "--grid",
            "patient.profile=relaxed,resist",
            "--controller",
            "pid",
            "--duration",
            "0.4",
            "--backend",
            "batch",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = (out / "summary.md").read_text()
    assert "| relaxed |" in text and "| resist |" in text


def test_compiled_drive_and_cached_fit_give_the_numpy_numbers() -> None:
    """The drive's compiled one-arm path (state + excitation) gives the numpy path's bits over
    30 updates of a spastic, noisy arm; the tendon fit's cache returns a fresh fit's numbers and
    a changed geometry misses it."""
    import copy

    from experiments.assemble import assemble
    from twin.patient import _fit_lengths, _geometry_key, fit_lengths

    spec = RunSpec(twin=_twin("spastic"), controller="pid", duration=0.2)
    loop = assemble(spec)
    loop.reset()
    drive = next(st for st in loop.stages if isinstance(st, MuscleDrive))
    plant, ix = loop.plant, loop.plant.patient_index
    assert drive._reflex and drive._noisy and not (drive._vol or drive._tremor)
    slow = copy.deepcopy(drive)
    rng = np.random.default_rng(3)
    for n in range(30):
        plant.data.qpos[ix.qadr] = np.array([-0.8, 1.2]) + rng.uniform(-0.3, 0.3, 2)
        plant.data.qvel[ix.dadr] = rng.uniform(-2.0, 2.0, 2)
        state = plant.patient_state()  # rows of the one twin
        q, qd = state["q"][0], state["qd"][0]
        fl_np, v_np = (
            ix.fibre_length(q),
            (ix.length_jacobian(q)[:, 0] * qd[0] + ix.length_jacobian(q)[:, 1] * qd[1]) / ix.L0,
        )
        assert np.array_equal(state["fibre_length"][0], fl_np)
        assert np.array_equal(state["stretch_velocity"][0], v_np)
        numpy_state = {k: v for k, v in state.items() if k != "fibre_length"}
        t = 0.001 * n
        assert np.array_equal(drive.excitation(t, state), slow.excitation(t, numpy_state))
    m = plant.model
    tendons = m.actuator_trnid[ix.muscles, 0]
    assert np.array_equal(fit_lengths(m, ix.qadr, tendons), _fit_lengths(m, ix.qadr, tendons))
    key = _geometry_key(m, ix.qadr, tendons)
    m.site_pos[ix.hand_site, 0] += 1e-3
    assert _geometry_key(m, ix.qadr, tendons) != key
