"""The patient arm's muscles (issue 27): moment arms vs OpenSim Arm26, the fibre and tendon lengths
derived from it, MuJoCo's force-length-velocity closed form, the posture model of the tendon
lengths, and the stretch reflex's length and velocity threshold.

Tests marked ``arm26`` need the optional reference ``myo-sim`` (``.venv/bin/pip install
myo-sim==0.2.3``) and skip without it.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin.batch import BatchedPlant
from twin.config import PatientConfig, TwinConfig

ARM = "models/arm/arm.xml"
HUMERUS_L = 0.31  # this arm's upper arm (Winter)
REF_Q = (-0.8308, math.pi / 2)  # the reference posture of models/arm/README.md
MUSCLES = ("sf", "se", "ef", "ee", "bf", "be")
HEADS = {
    "ef": ("BRA",),
    "ee": ("TRIlat", "TRImed"),
    "bf": ("BIClong", "BICshort"),
    "be": ("TRIlong",),
}


def _arm26() -> mujoco.MjModel:
    spec = importlib.util.find_spec("myo_sim")
    if spec is None or spec.origin is None:
        pytest.skip("optional reference missing: .venv/bin/pip install myo-sim==0.2.3")
    path = Path(spec.origin).parent / "models/legacy/elbow/myoelbow_2dof6muscles.xml"
    return mujoco.MjModel.from_xml_path(str(path))


def _lengths(m: mujoco.MjModel, d: mujoco.MjData, qpos: dict[int, float]) -> np.ndarray:
    for adr, v in qpos.items():
        d.qpos[adr] = v
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    mujoco.mj_transmission(m, d)
    return d.actuator_length.copy()


def _fd_arms(m: mujoco.MjModel, adr_s: int, adr_e: int, qs: float, qe: np.ndarray, joint: str):
    """Moment arms -dl/dq (m) by central differences of the tendon lengths (an independent
    expected value: MuJoCo's moment matrix is not used)."""
    d = mujoco.MjData(m)
    h = 1e-6
    out = []
    for q in qe:
        if joint == "elbow":
            lp = _lengths(m, d, {adr_s: qs, adr_e: q + h})
            lm = _lengths(m, d, {adr_s: qs, adr_e: q - h})
        else:
            lp = _lengths(m, d, {adr_s: q + h, adr_e: qs})
            lm = _lengths(m, d, {adr_s: q - h, adr_e: qs})
        out.append(-(lp - lm) / (2 * h))
    return np.array(out)


@pytest.fixture(scope="module")
def ref() -> dict:
    m26 = _arm26()
    d = mujoco.MjData(m26)
    mujoco.mj_kinematics(m26, d)
    humerus = float(
        np.linalg.norm(d.xpos[m26.body("r_ulna_radius_hand").id] - d.xpos[m26.body("r_humerus").id])
    )
    names = [m26.actuator(i).name for i in range(m26.nu)]
    th = np.radians(np.arange(0, 131, 10))  # Arm26's elbow range 0-130 deg
    re = _fd_arms(
        m26,
        m26.joint("r_shoulder_elev").qposadr[0],
        m26.joint("r_elbow_flex").qposadr[0],
        0.0,
        th,
        "elbow",
    )
    return {"m": m26, "names": names, "s": HUMERUS_L / humerus, "th": th, "re": re}


def _weighted(ref: dict, arr: np.ndarray, key: str) -> np.ndarray:
    F = np.array([ref["m"].actuator_gainprm[ref["names"].index(h), 2] for h in HEADS[key]])
    cols = [ref["names"].index(h) for h in HEADS[key]]
    return (arr[..., cols] * F).sum(axis=-1) / F.sum()


#: Tolerance of the elbow moment arms vs s x Arm26 (m): the flexors' paths are fitted to
#: Arm26's (2 mm: the brachialis' wrap-then-line path, Arm26's dip at 40-50 deg), the triceps
#: wrap a cylinder of one radius (Arm26's heads vary 19.4-24.1 mm, x s: 3.5 mm).
ELBOW_TOL = {"ef": 0.002, "bf": 0.0005, "ee": 0.0035, "be": 0.0035}


@pytest.mark.parametrize("key", sorted(HEADS))
def test_elbow_moment_arms_follow_arm26(ref: dict, key: str) -> None:
    """Elbow moment arm vs elbow angle 0-130 deg (shoulder at the reference posture), finite
    differences of the tendon length in both models; Arm26's scaled by s = 0.31 m / its humerus."""
    m = mujoco.MjModel.from_xml_path(ARM)
    mine = _fd_arms(m, 0, 1, REF_Q[0], ref["th"], "elbow")[:, MUSCLES.index(key)]
    want = ref["s"] * _weighted(ref, ref["re"], key)
    assert np.abs(mine - want).max() < ELBOW_TOL[key], (
        np.round(mine * 1e3, 1),
        np.round(want * 1e3, 1),
    )


def test_biarticular_shoulder_moment_arms_are_arm26_means(ref: dict) -> None:
    """The bi-articular pair's shoulder moment arm: constant, Arm26's elevation moment arm
    averaged over its shoulder range (-60..90 deg, elbow 90 deg) x s, within 2 % over this arm's
    horizontal range."""
    m26 = ref["m"]
    qs = np.radians(np.arange(-60, 91, 5))
    rs = _fd_arms(
        m26,
        m26.joint("r_shoulder_elev").qposadr[0],
        m26.joint("r_elbow_flex").qposadr[0],
        math.pi / 2,
        qs,
        "shoulder",
    )
    m = mujoco.MjModel.from_xml_path(ARM)
    mine = _fd_arms(m, 0, 1, math.pi / 2, np.linspace(-2.35, 0.78, 25), "shoulder")
    for key in ("bf", "be"):
        want = ref["s"] * float(np.mean(_weighted(ref, rs, key)))
        got = mine[:, MUSCLES.index(key)]
        np.testing.assert_allclose(got, want, rtol=0.02, err_msg=key)


def test_fibre_and_tendon_lengths_are_arm26_scaled(ref: dict) -> None:
    """L0 = s x Arm26's (force-weighted over the heads), peak forces added, and the fibre length
    at the reference posture equal to Arm26's at its (shoulder 0, elbow 90 deg), capped at L0
    (README: TRIlong)."""
    m26 = ref["m"]
    d26 = mujoco.MjData(m26)
    l26 = _lengths(
        m26,
        d26,
        {
            m26.joint("r_shoulder_elev").qposadr[0]: 0.0,
            m26.joint("r_elbow_flex").qposadr[0]: math.pi / 2,
        },
    )
    g26, lr26 = m26.actuator_gainprm, m26.actuator_lengthrange
    L0_26 = (lr26[:, 1] - lr26[:, 0]) / (g26[:, 1] - g26[:, 0])
    LT_26 = lr26[:, 0] - g26[:, 0] * L0_26
    fib26 = (l26 - LT_26) / L0_26
    m = mujoco.MjModel.from_xml_path(ARM)
    d = mujoco.MjData(m)
    lmine = _lengths(m, d, {0: REF_Q[0], 1: REF_Q[1]})
    g, lr = m.actuator_gainprm, m.actuator_lengthrange
    L0 = (lr[:, 1] - lr[:, 0]) / (g[:, 1] - g[:, 0])
    LT = lr[:, 0] - g[:, 0] * L0
    for key, heads in HEADS.items():
        i = MUSCLES.index(key)
        cols = [ref["names"].index(h) for h in heads]
        F = g26[cols, 2]
        assert g[i, 2] == pytest.approx(F.sum(), rel=1e-4)
        assert L0[i] == pytest.approx(ref["s"] * (L0_26[cols] * F).sum() / F.sum(), rel=1e-3)
        want = min(float((fib26[cols] * F).sum() / F.sum()), 1.0)
        assert (lmine[i] - LT[i]) / L0[i] == pytest.approx(want, abs=2e-3), key


def _mujoco_flv(L: float, V: float, act: float, prm: np.ndarray) -> float:
    """MuJoCo's muscle force (N, pulling < 0) written out from its documented closed form
    (modeling.rst "Muscles"; mju_muscleGain / mju_muscleBias): FL piecewise quadratic on
    [lmin, lmax] peaking at 1, FV = 0 / (V+1)^2 / fvmax - (y-V)^2/y, FP half-quadratic then
    linear beyond b = (1 + lmax) / 2.  V is in L0 per second over vmax."""
    F0, lmin, lmax, fpmax, fvmax = prm[2], prm[4], prm[5], prm[7], prm[8]
    a, b = 0.5 * (lmin + 1), 0.5 * (1 + lmax)
    if not lmin <= L <= lmax:
        FL = 0.0
    elif L <= a:
        FL = 0.5 * ((L - lmin) / (a - lmin)) ** 2
    elif L <= 1:
        FL = 1 - 0.5 * ((1 - L) / (1 - a)) ** 2
    elif L <= b:
        FL = 1 - 0.5 * ((L - 1) / (b - 1)) ** 2
    else:
        FL = 0.5 * ((lmax - L) / (lmax - b)) ** 2
    y = fvmax - 1
    FV = (
        0.0
        if V <= -1
        else (V + 1) ** 2
        if V <= 0
        else fvmax - (y - V) ** 2 / y
        if V <= y
        else fvmax
    )
    if L <= 1:
        FP = 0.0
    elif L <= b:
        FP = fpmax * 0.5 * ((L - 1) / (b - 1)) ** 2
    else:
        FP = fpmax * (0.5 + (L - b) / (b - 1))
    return -F0 * (FL * FV * act + FP)


def test_force_length_velocity_is_mujocos_closed_form() -> None:
    """Every muscle's force at random postures, joint speeds and activations equals the closed
    form at its normalised fibre length and velocity (L0 and LT from range / lengthrange)."""
    m = mujoco.MjModel.from_xml_path(ARM)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    g, lr = m.actuator_gainprm, m.actuator_lengthrange
    L0 = (lr[:, 1] - lr[:, 0]) / (g[:, 1] - g[:, 0])
    LT = lr[:, 0] - g[:, 0] * L0
    checked = {"passive": 0, "lengthening": 0, "shortening": 0}
    for _ in range(60):
        d.qpos[:] = [rng.uniform(-2.35, 0.78), rng.uniform(0.0, 2.6)]
        d.qvel[:] = rng.uniform(-6, 6, 2)
        d.act[:] = rng.uniform(0, 1, 6)
        mujoco.mj_forward(m, d)
        for i in range(6):
            L = (d.actuator_length[i] - LT[i]) / L0[i]
            V = d.actuator_velocity[i] / (L0[i] * g[i, 6])
            want = _mujoco_flv(L, V, d.act[i], g[i])
            assert d.actuator_force[i] == pytest.approx(want, rel=1e-9, abs=1e-9)
            checked["passive"] += L > 1
            checked["lengthening"] += V > 0
            checked["shortening"] += V < 0
    assert min(checked.values()) > 20, checked


def test_posture_model_of_tendon_lengths_matches_mujoco() -> None:
    """PatientIndex's polynomial tendon lengths and moment arms vs the compiled coupled scene's
    own (actuator_length, actuator_moment) at 200 random postures: 1e-4 m and 1.5 mm."""
    plant = BatchedPlant.from_scene(
        "coupled", TwinConfig().with_overrides({"patient.profile": "relaxed"})
    )
    ix = plant.patient_index
    m = plant.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(11)
    for _ in range(200):
        q = np.array([rng.uniform(-2.356, 0.785), rng.uniform(0.0, 2.618)])
        d.qpos[ix.qadr] = q
        mujoco.mj_forward(m, d)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind
        )
        np.testing.assert_allclose(ix.tendon_length(q), d.actuator_length[ix.muscles], atol=1e-4)
        np.testing.assert_allclose(
            ix.moment_arms(q), -moment[np.ix_(ix.muscles, ix.dadr)], atol=1.5e-3
        )


def _onset_angle(theta_lambda: float, mu: float, w: float, delay: float) -> float:
    """Where a reflex muscle's dynamic stretch ``l + mu dl/dt`` first reaches its length at the
    static threshold angle, extending at ``w`` rad/s (Feldman's ``lambda* = lambda - mu w`` in
    the muscle's own length), from MuJoCo's tendon lengths of the arm at the reference shoulder
    angle (not PatientIndex's posture model); the reflex acts ``delay`` s later."""
    m = mujoco.MjModel.from_xml_path(ARM)
    d = mujoco.MjData(m)
    th = np.linspace(2.6, 0.2, 4801)
    L = np.array([_lengths(m, d, {0: REF_Q[0], 1: q}) for q in th])[:, [2, 4]]  # ef, bf
    r = -np.gradient(L, th, axis=0)  # moment arms; extension lengthens at r w
    lam = np.array([np.interp(theta_lambda, th[::-1], L[::-1, j]) for j in range(2)])
    dyn = L + mu * r * w
    first = [th[np.flatnonzero(dyn[:, j] > lam[j])[0]] for j in range(2)]
    return float(max(first)) - delay * w


def test_reflex_threshold_is_feldmans_lambda_minus_mu_w() -> None:
    """On the stretch bench the reflex starts where the elbow passes Feldman's dynamic threshold
    (rad of flexion, about ``theta_lambda + mu w``; :func:`_onset_angle`) and is silent before it,
    within 0.01 rad; slowly (0.05 rad/s) the onset is the static threshold."""
    from twin import stretch as S

    cfg = PatientConfig(
        profile="relaxed",
        reflex_gain=0.2,
        reflex_threshold_angle=1.9,
        reflex_mu=0.25,
        reflex_delay=0.02,
    )
    model = S.arm_model(cfg)
    for w in (0.05, 1.0, 2.0):
        tr = S.stretch_trial(cfg, w, model=model, start=2.4 if w > 0.1 else 2.0)
        on = tr.excitation.max(axis=1) > 0
        onset = float(tr.angle[np.flatnonzero(on)[0]])
        want = _onset_angle(1.9, 0.25, w, 0.02)
        assert onset == pytest.approx(want, abs=0.01), (w, onset, want)
        assert not on[tr.angle > want + 0.01].any()
        if w < 0.1:
            assert onset == pytest.approx(1.9, abs=0.02)
        else:
            assert onset > 1.9 + 0.15 * w  # the faster the stretch, the earlier the catch


def test_stretch_bench_matches_the_published_regressions() -> None:
    """The calibrated grades 1 and 3 on the bench: McCrea et al.'s spring-damper fit within 5 %
    of the published K and B (as increments over the relaxed arm, twin.stretch.calibrate)."""
    from twin import stretch as S
    from twin.patient import ashworth_data

    speeds = S.SPEEDS
    relaxed = S._bench_fit(S.grade_config(0.0), speeds)
    z = ashworth_data(0.0)
    for grade in (1.0, 3.0):
        fit = S._bench_fit(S.grade_config(grade), speeds)
        d = ashworth_data(grade)
        assert fit["damping"] == pytest.approx(
            relaxed["damping"] + d["damping"] - z["damping"], rel=0.05
        )
        assert fit["stiffness"] == pytest.approx(
            relaxed["stiffness"] + d["stiffness"] - z["stiffness"], rel=0.05
        )


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--grade", "5"], "Ashworth grade '5'"),
        (["--grade", "2", "--speed", "0"], "--speed"),
        (["--grade", "2", "--set", "patient.reflex_mu=3"], "patient.reflex_mu"),
        (["--grade", "2", "--set", "patient.strength=0"], "patient.strength"),
    ],
)
def test_patient_stretch_refuses_bad_input(tmp_path, capsys, argv: list[str], named: str) -> None:
    """An unknown grade, a speed or a muscle/reflex parameter out of its range: one line naming
    it, exit 2, nothing written."""
    from experiments.cli import main

    out = tmp_path / "stretch"
    assert main(["patient-stretch", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0]
    assert not out.exists()


def test_patient_stretch_writes_its_report(tmp_path) -> None:
    """Grade 1+ at one speed: the report's files, listed in the folder's manifest; the onset at
    3 rad/s lies above the static threshold (the catch comes earlier on a fast stretch)."""
    import json

    from experiments.cli import main

    out = tmp_path / "stretch"
    assert main(["patient-stretch", "--grade", "1+", "--speed", "3", "--out", str(out)]) == 0
    files = {p.name for p in out.iterdir()}
    assert {"stretch.md", "stretch.json", "stretch.csv", "stretch.png", "status.json"} <= files
    rep = json.loads((out / "stretch.json").read_text())
    assert (
        rep["grade"] == 1.5 and rep["onsets"][0]["onset_angle_rad"] > rep["data"]["threshold_angle"]
    )
    assert json.loads((out / "status.json").read_text())["status"] == "ok"


def test_cocontraction_adds_no_net_torque_at_the_reference_posture() -> None:
    """The rigid profile's co-contraction pattern: MuJoCo's joint torques of the muscles at that
    activation minus at rest, at the reference posture, below 0.01 N m (uniform excitation gives
    2.0 / 2.7 N m); every muscle takes part (> 0.5 of the largest)."""
    from twin.patient import REFLEX_SHOULDER, cocontraction_pattern

    plant = BatchedPlant.from_scene(
        "coupled", TwinConfig().with_overrides({"patient.profile": "rigid"})
    )
    ix, m = plant.patient_index, plant.model
    w = cocontraction_pattern(ix, m)
    d = mujoco.MjData(m)
    d.qpos[ix.qadr] = [REFLEX_SHOULDER, math.pi / 2]
    mujoco.mj_forward(m, d)
    rest = d.qfrc_actuator[ix.dadr].copy()
    d.act[m.actuator_actadr[ix.muscles]] = 0.15 * w
    mujoco.mj_forward(m, d)
    assert np.abs(d.qfrc_actuator[ix.dadr] - rest).max() < 0.01
    assert w.max() == 1.0 and w.min() > 0.5
