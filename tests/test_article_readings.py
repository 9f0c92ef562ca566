"""Readings of the article's PDC law: sign conventions against hand-worked ticks, the compiled
study kernel against the controller in the loop, names, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.article_readings import (
    BEST_READING,
    Reading,
    ReadingError,
    ReadingPDC,
    enumerate_readings,
    parse_reading,
    reading_gains,
    reading_rmse_batch,
)
from experiments.running import build_parts
from twin.constants import ARTICLE_TS_ASSUMED_S as TS

#: The former default of ``pdc-article`` (the first pass's winner at Ts = 0.02 s): its q12 rule
#: loops are the worked example of a negated block.
FORMER = "M+-_K+-_E+_u1_A0_dz6_t6"

# ---- the article's numbers, typed in from the text (Table 4, §4.1 with the signs of
# docs/ts_reconstruction.md, Tables 6 and 8, Eq. 38) -- independent of the code's data files
MF = {  # input: ((centre Neg, sigma Neg), (centre Pos, sigma Pos))
    "th": ((-289.0366, 245.1064), (165.5040, 244.5231)),
    "th1": ((-294.3894, 240.4092), (169.8350, 230.1140)),
    "u": ((-156.2638, 173.1065), (167.7756, 199.8454)),
}
CONS = [  # a1, a2, b, c
    (1.3429, -0.3224, 0.0930, 28.9315),
    (2.2161, -1.2784, 0.0605, -35.1175),
    (-14.9584, 15.6563, 1.9878, -9.2235),
    (14.4779, -14.9297, 0.8762, -55.4237),
    (15.2692, -13.6119, -1.8353, 20.2845),
    (-7.8124, 9.3320, -0.7844, -67.6131),
    (2.0902, -1.1247, -0.0908, -18.8767),
    (0.3426, 0.4922, -0.0381, 90.6751),
]
TABLE6 = [
    (0.2676, 0.6735),
    (0.2180, 0.3513),
    (0.1654, 0.4146),
    (0.3994, 0.2308),
    (0.6410, 0.2691),
    (0.2778, 0.3491),
    (0.8130, 0.3941),
    (0.9900, 0.5299),
]
TABLE8_Q2 = [
    (0.3629, 0.2737),
    (0.9900, 0.9713),
    (0.2119, 0.7413),
    (0.1551, 0.5529),
    (0.4728, 0.3004),
    (0.0878, 0.0740),
    (0.9900, 0.9900),
    (0.3740, 0.4380),
]
EQ38 = [
    5.867,
    2.714,
    26.442,
    20.498,
    8.031,
    8.003,
    15.829,
    16.975,
    7.826,
    7.312,
    11.458,
    12.336,
    1.214,
    1.592,
    22.752,
    19.425,
]


def gauss(x: float, c: float, s: float) -> float:
    return math.exp(-((x - c) ** 2) / (2 * s * s))


def hand_firing(th: float, th1: float, u: float) -> list[float]:
    """Rule order of §4.1: θ(k) slowest, u(k) fastest; Neg = 0, Pos = 1."""
    w = []
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                w.append(
                    gauss(th, *MF["th"][i]) * gauss(th1, *MF["th1"][j]) * gauss(u, *MF["u"][k])
                )
    s = sum(w)
    return [x / s for x in w]


def hand_gains(poles: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Ackermann for a companion-form rule: K = [(a1 − p1 − p2)/b, (a2 + p1 p2)/b]."""
    return [
        ((a1 - p1 - p2) / b, (a2 + p1 * p2) / b)
        for (a1, a2, b, _), (p1, p2) in zip(CONS, poles, strict=True)
    ]


def hand_tick(th, th1, r, r1, rn, u1, *, K, sigma, affine, drive, premise, held=False) -> float:
    """One tick in the actuator frame (deg, counts) by the formulas of the module docstring."""
    u = u1
    for _ in range(5 if premise == "u0" else 1):
        h = hand_firing(th, th1, u)
        e, e1 = th - r, th1 - (r if held else r1)
        v = -sigma * sum(hi * (k[0] * e + k[1] * e1) for hi, k in zip(h, K, strict=True))
        bb = sum(hi * c[2] for hi, c in zip(h, CONS, strict=True))
        bb = bb if abs(bb) >= 0.01 else math.copysign(0.01, bb)
        cb = sum(hi * c[3] for hi, c in zip(h, CONS, strict=True))
        if affine == "Ac":
            v -= cb / bb
        elif affine == "Ae":
            v += (sum(hi * (1 - c[0] - c[1]) for hi, c in zip(h, CONS, strict=True)) * r - cb) / bb
        elif affine == "Af":
            pred = sum(hi * (c[0] * r + c[1] * r1) for hi, c in zip(h, CONS, strict=True))
            v += (rn - pred - cb) / bb
        if drive.startswith("dz"):  # inverse of a W-count dead zone, linear inside ±1 count
            w = float(drive[2:])
            v = v * (1 - w / 255) + w * max(-1.0, min(1.0, v))
        if drive != "free":
            v = max(-255.0, min(255.0, v))
        u = v
    return u


CASES = [  # reading, joint
    ("M++_K++_E+_u1_A0_clip_t6", "q1"),  # the plain reading (PDCController(law="article"))
    (BEST_READING, "q12"),
    ("M-+_K-+_E-_u1_Ae_dz6_t6", "q1"),
    ("M+-_K+-_E+_u0_Ac_free_t6", "q12"),
    ("M--_K++_E-_u1_Af_clip_eq38", "q1"),
    ("M+-_K++_E+_u1_A0_dz4.5_t6_Sh", "q1"),  # second pass: fitted width, held reference
    ("M-+_K+-_E+_u0_Ae_dz2_t6_q6_Sh", "q12"),  # Table 6's block on q12
]


@pytest.mark.parametrize(("name", "joint"), CASES)
def test_two_ticks_by_hand(name: str, joint: str) -> None:
    rd = parse_reading(name)
    j = ("q1", "q12").index(joint)
    d = rd.mount[j]
    sigma = rd.gain[j] * rd.error  # u = −gain·K·(error·(θ − r)) = −σ K (θ − r)
    if joint == "q12":
        K = hand_gains(TABLE6 if rd.block12 == "q6" else TABLE8_Q2)
    elif rd.single == "eq38":  # printed magnitudes, signs of the Table 6 gains
        K6 = hand_gains(TABLE6)
        K = [
            (math.copysign(EQ38[2 * i], K6[i][0]), math.copysign(EQ38[2 * i + 1], K6[i][1]))
            for i in range(8)
        ]
    else:
        K = hand_gains(TABLE6)
    ctrl = ReadingPDC(rd, Ts=TS, joint_names=(joint,))
    # tick 0: memory reset (θ(−1) = θ(0), r(−1) = r(0), u(−1) = 0); tick 1 uses tick 0
    q = [(12.0, 14.5), (13.0, 16.0)]  # (measured, reference) in deg, joint frame
    u_prev_m = 0.0
    th1 = r1 = None
    for k, (th, r) in enumerate(q):
        thm, rm = d * th, d * r
        t1, rr1 = (thm, rm) if th1 is None else (th1, r1)
        rn = 2 * rm - rr1  # no preview: linear extrapolation
        um = hand_tick(
            thm,
            t1,
            rm,
            rr1,
            rn,
            u_prev_m,
            K=K,
            sigma=sigma,
            affine=rd.affine,
            drive=rd.drive,
            premise=rd.premise,
            held=rd.state == "Sh",
        )
        got = ctrl.compute(TS * k, np.radians([th]), np.radians([r]))
        assert got[0] == pytest.approx(d * um, rel=1e-9, abs=1e-9)  # joint-frame command
        if rd.premise == "u1":  # firing at (θ(k), θ(k−1), u(k−1)), actuator frame
            np.testing.assert_allclose(
                ctrl.last_firing[0], hand_firing(thm, t1, u_prev_m), rtol=1e-9
            )
        u_prev_m, th1, r1 = um, thm, rm


def test_error_sign_alias_is_the_same_law() -> None:
    a = ReadingPDC("M+-_K-+_E-_u1_A0_dz6_t6", Ts=TS)
    b = ReadingPDC("M+-_K+-_E+_u1_A0_dz6_t6", Ts=TS)
    assert parse_reading("M+-_K-+_E-_u1_A0_dz6_t6").canonical().name == b.reading.name
    rng = np.random.default_rng(3)
    for k in range(10):
        y, r = rng.normal(0, 0.3, 2), rng.normal(0, 0.3, 2)
        np.testing.assert_allclose(a.compute(TS * k, y, r), b.compute(TS * k, y, r))


def test_former_reading_equals_the_former_article_pdc() -> None:
    from controllers.tracking_pdc import former_article_pdc
    from twin.references import EllipseReference

    ref = EllipseReference()
    old = former_article_pdc(Ts=TS, reference=ref)
    new = ReadingPDC("M++_K++_E+_u1_A0_clip_t6", Ts=TS, reference=ref)
    rng = np.random.default_rng(7)
    for k in range(40):
        t = TS * k
        r = ref.joint([t])[0]
        y = r + rng.normal(0, 0.02, 2)
        np.testing.assert_allclose(
            new.compute(t, y, r), old.compute(t, y, r), rtol=1e-10, atol=1e-9
        )


@pytest.mark.parametrize(
    "name",
    [
        BEST_READING,
        "M-+_K++_E+_u0_Af_free_eq38",
        "M++_K-+_E+_u1_Ae_dz6_t6",
        "M--_K--_E+_u1_Ac_clip_t6",
        "M+-_K++_E+_u0_Ae_dz3.5_t6_i0_q6_Sh",
        "M-+_K+-_E+_u1_A0_dz8_t6_i0",
    ],
)
def test_kernel_equals_controller_on_a_mounted_ts_plant(name: str) -> None:
    """The study's compiled kernel = ReadingPDC on TSPlant(direction = the reading's mount)."""
    from experiments.assemble import JointOf
    from identification.ts_plant import TSPlant
    from twin.loop import run_closed_loop
    from twin.metrics import joint_rmse_deg
    from twin.references import EllipseReference
    from twin.units import rad_to_deg

    rd = parse_reading(name)
    ref = EllipseReference()
    n = 200
    R = rad_to_deg(ref.joint(np.arange(n + 1) * TS)).T
    for j, joint in enumerate(("q1", "q12")):
        K = reading_gains((joint,), single=rd.single, block12=rd.block12)[0]
        kern = reading_rmse_batch([rd], [j], K, R)[0]
        one = JointOf(ref, joint)
        c = ReadingPDC(rd.law(), Ts=TS, joint_names=(joint,), reference=one)
        plant = TSPlant(Ts=TS, joint_name=joint, direction=rd.mount[j])
        q0 = np.zeros(1) if rd.init == "i0" else None  # at rest at 0: the run's start
        rec = run_closed_loop(plant, c, one, duration=n * TS, Ts=TS, q0=q0)
        assert kern == pytest.approx(joint_rmse_deg(rec)[joint], rel=1e-8)


def test_names_round_trip_and_bad_names() -> None:
    rs = enumerate_readings()
    assert len(rs) == 1536 and len({r.name for r in rs}) == 1536
    assert len({r.canonical().name for r in rs}) == 768
    for r in rs[::37]:
        assert parse_reading(r.name) == r
    with pytest.raises(ReadingError, match=r"M<q1><q12>"):
        parse_reading("M++_K++_E+_u1_A0_clip")
    with pytest.raises(ReadingError, match=r"reading\.affine"):
        Reading(affine="A9")


def test_registry_default_and_reading_parameter() -> None:
    from experiments.registry import RegistryError, make_controller

    c = make_controller("pdc-article", Ts=TS, joint_names=("q1", "q12"))
    assert c.reading.name == BEST_READING
    c = make_controller(
        "pdc-article", Ts=TS, joint_names=("q1",), reading="M++_K++_E+_u1_A0_clip_t6"
    )
    assert c.reading.name == "M++_K++_E+_u1_A0_clip_t6"
    with pytest.raises(RegistryError, match="unknown reading"):
        make_controller("pdc-article", Ts=TS, joint_names=("q1",), reading="best")


def test_default_reading_is_a_local_optimum_of_its_ts_runs() -> None:
    """Flipping any one choice of the default reading (mount, gain block per joint, premise,
    affine term, drive, single-actuator gains, q12 block, delayed state) does not lower its
    TS-run distance under the TS hypothesis at the assumed Ts (each distinct run once)."""
    from dataclasses import replace

    from experiments.readings import distance_of, run_terms, ts_model_runs

    best = parse_reading(BEST_READING)
    alts = [best]
    for j in (0, 1):
        for key in ("mount", "gain"):
            v = list(getattr(best, key))
            v[j] = -v[j]
            alts.append(replace(best, **{key: tuple(v)}))
    for key, options in (
        ("affine", ("A0", "Ac", "Ae", "Af")),
        ("drive", ("clip", "free", "dz3", "dz5", "dz6")),
        ("premise", ("u0", "u1")),
        ("single", ("t6", "eq38")),
        ("block12", ("q8", "q6")),
        ("state", ("Sr", "Sh")),
    ):
        alts += [replace(best, **{key: o}) for o in options if o != getattr(best, key)]
    res = ts_model_runs(alts, TS)
    d = [
        distance_of(run_terms({k: float(res[k][i]) for k in res}, "ts", alts[i]))
        for i in range(len(alts))
    ]
    assert d[0] <= min(d[1:]) + 1e-12, [(a.name, x) for a, x in zip(alts, d, strict=True)]


def test_the_initial_condition_and_the_ellipse_start() -> None:
    """i0 starts at rest at 0: its first-tick error is the reference itself (30.9° / 29.7° on
    the ellipse per the article's Fig. 22 start), so its RMSE over the first tick alone is
    |r(0)|; on the sine (r(0) = 0) i0 and ir are the same run."""
    from twin.references import EllipseReference, SinusoidReference
    from twin.units import rad_to_deg

    R = rad_to_deg(EllipseReference().joint(np.array([0.0, TS]))).T  # (2, 2): one tick
    np.testing.assert_allclose(R[:, 0], [30.9, 29.7], atol=0.06)
    for j in (0, 1):
        rd = parse_reading("M++_K++_E+_u1_A0_clip_t6_i0")
        K = reading_gains(("q1", "q12"))[j]
        assert reading_rmse_batch([rd], [j], K, R)[0] == pytest.approx(abs(R[j, 0]), rel=1e-12)
        assert reading_rmse_batch([rd.law()], [j], K, R)[0] == pytest.approx(0.0, abs=1e-12)
    S = rad_to_deg(SinusoidReference().joint(np.arange(301) * TS))[:, 0]
    K = reading_gains(("q1",))[0]
    a, b = reading_rmse_batch(
        [parse_reading("M++_K++_E+_u1_A0_dz4_t6_i0"), parse_reading("M++_K++_E+_u1_A0_dz4_t6")],
        [0, 0],
        K,
        S,
    )
    assert a == b


def test_rule_loops_by_hand() -> None:
    """Each rule's loop: σ = +1 places the printed poles (Ackermann); the negated block's
    loop matrix [[a1 + b k0, a2 + b k1], [1, 0]] worked from the typed-in numbers."""
    from controllers.article_readings import rule_loops

    plain = rule_loops("M++_K++_E+_u1_A0_clip_t6", "q12")
    assert all(x["places"] and x["table"] == "table8_q2" for x in plain)
    np.testing.assert_allclose([x["rho"] for x in plain], [max(p) for p in TABLE8_Q2], rtol=1e-6)
    neg = rule_loops(FORMER, "q12")
    K = hand_gains(TABLE8_Q2)
    for x, (a1, a2, b, _c), (k0, k1) in zip(neg, CONS, K, strict=True):
        M = np.array([[a1 + b * k0, a2 + b * k1], [1.0, 0.0]])
        assert x["rho"] == pytest.approx(max(abs(np.linalg.eigvals(M))), rel=1e-3)
        assert not x["places"]
    assert min(x["rho"] for x in neg) > 1.1  # every rule loop of the former q12 block unstable
    q6 = rule_loops("M++_K++_E+_u1_A0_clip_t6_q6", "q12")
    assert all(x["places"] and x["table"] == "table6" for x in q6)
    eq = rule_loops("M++_K++_E+_u1_A0_clip_eq38", "q1", two_joint=False)
    assert not any(x["places"] for x in eq)


def test_second_pass_names_and_the_width_range() -> None:
    rs = enumerate_readings(second_pass=True, dz_widths=(0.5, 4.0, 10.0))
    assert len(rs) == 4 * 4 * 2 * 2 * 4 * 5 * 2 * 8 and len({r.name for r in rs}) == len(rs)
    for r in rs[::101]:
        assert parse_reading(r.name) == r
    assert parse_reading("M+-_K+-_E+_u1_A0_dz6_t6").dz_width == 6.0
    assert parse_reading("M+-_K+-_E+_u1_A0_dz4.50_t6_i0").name == "M+-_K+-_E+_u1_A0_dz4.5_t6_i0"
    for bad in ("M+-_K+-_E+_u1_A0_dz10.5_t6", "M+-_K+-_E+_u1_A0_dz12_t6"):
        with pytest.raises(ReadingError, match=r"\[0, 10\] counts, got '1"):
            parse_reading(bad)
    with pytest.raises(ReadingError, match="i0"):
        ReadingPDC("M+-_K+-_E+_u1_A0_dz6_t6_i0", Ts=TS)


def test_ellipse_cli_passes_the_reading() -> None:
    from experiments.cli import build_parser
    from experiments.cmd_ellipse import spec_from_args

    name = "M++_K++_E+_u1_A0_clip_t6"
    args = build_parser(only="ellipse").parse_args(
        ["ellipse", "--controller", "pdc-article", "--controller-param", f"reading={name}"]
    )
    spec = spec_from_args(args)
    assert dict(spec.controller_params) == {"reading": name}
    _plant, ctrl, _ = build_parts(spec)
    assert ctrl.reading.name == name
