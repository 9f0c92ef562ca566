# ruff: noqa: E501 (the MJCF template keeps one tendon per line)
"""Derive the patient arm's muscles (``models/arm/arm.xml``) from the OpenSim Arm26 model.

Run: ``.venv/bin/pip install myo-sim==0.2.3 && .venv/bin/python scripts/derive_arm.py``
(writes ``models/arm/arm.xml``; prints the numbers ``models/arm/README.md`` quotes).

The reference is Arm26 (Holzbaur et al. 2005 muscle set) as MyoConverter put it into MuJoCo in
myo-sim 0.2.3 (``legacy/elbow/myoelbow_2dof6muscles.xml``, Apache-2.0), read here only for its
numbers: per head the peak force, the optimal fibre length ``L0 = diff(lengthrange) /
diff(range)``, the tendon slack length ``LT = lengthrange[0] - range[0] L0``, the force-length
shape (``lmin``, ``lmax``, ``fpmax``), ``vmax`` / ``fvmax``, the moment arms ``-dl/dq`` (central
difference of the tendon length) over the elbow's range and the normalised fibre length at the
reference posture (shoulder 0, elbow 90 deg).  Everything is scaled by ``s`` = this arm's upper
arm (0.31 m, Winter) over Arm26's humerus (shoulder-elbow joint centres): lengths and moment
arms times ``s``, forces unchanged.  Two heads that share a muscle of this arm are combined:
forces added, ``L0``, the shape parameters and the reference fibre length force-weighted.

The tendon paths are planar (the arm's joint axes are vertical) and fitted to ``s`` times
Arm26's elbow moment arms: the biceps as a straight line between a humerus and a radius site
(Arm26's own path is one), the brachialis as a straight line over a cylinder at the elbow (Arm26
wraps it over its ``TRI_wrap``), the triceps over a cylinder at the elbow (radius = the heads'
mean moment arm).  At the shoulder every muscle wraps a cylinder on the joint axis, so its
shoulder moment arm is the cylinder's radius: for the bi-articular pair Arm26's shoulder
*elevation* moment arms averaged over its shoulder range (a proxy: Arm26 has no horizontal
flexion), for the mono-articular pair (Arm26 has none) the MyoArm deltoids' (myo-sim
``arm/assets/myoarm_r_muscle.xml``, after Holzbaur 2005 / Saul 2015) optimal fibre length and
operating range spread over this arm's shoulder range.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "models" / "arm" / "arm.xml"
L_UPPER = 0.31
SHOULDER = (-2.356194, 0.785398)
ELBOW = (0.0, 2.617994)
REF = (-0.8308, math.pi / 2)  # reference posture of this arm: the handle at the robot's home
#: MyoArm deltoids (myo-sim 0.2.3 arm/assets/myoarm_r_muscle.xml gainprm): range0, range1,
#: lengthrange0, lengthrange1, lmin, lmax, vmax, fpmax, fvmax.
MYOARM = {
    "DELT1": (0.33707, 1.53316, 0.123363, 0.240922, 0.0, 1.8, 10.0, 0.518315, 1.4),
    "DELT3": (0.236598, 1.33978, 0.0701623, 0.192737, 0.0, 1.8, 10.0, 0.873711, 1.4),
}
#: Peak isometric force of the shoulder's mono-articular pair (N) [S]: see models/arm/README.md.
F_SHOULDER_MONO = 800.0


def arm26_path() -> Path:
    spec = importlib.util.find_spec("myo_sim")
    if spec is None or spec.origin is None:
        sys.exit("myo-sim is not installed: .venv/bin/pip install myo-sim==0.2.3")
    return Path(spec.origin).parent / "models" / "legacy" / "elbow" / "myoelbow_2dof6muscles.xml"


def tendon_lengths(m: mujoco.MjModel, d: mujoco.MjData, q: dict[int, float]) -> np.ndarray:
    for adr, v in q.items():
        d.qpos[adr] = v
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    mujoco.mj_transmission(m, d)
    return d.actuator_length.copy()


def arm26() -> dict:
    """Arm26's numbers per head, its humerus length and moment-arm curves."""
    m = mujoco.MjModel.from_xml_path(str(arm26_path()))
    d = mujoco.MjData(m)
    js, je = m.joint("r_shoulder_elev").qposadr[0], m.joint("r_elbow_flex").qposadr[0]
    heads = {}
    lref = tendon_lengths(m, d, {js: 0.0, je: math.pi / 2})
    for i in range(m.nu):
        g, lr = m.actuator_gainprm[i], m.actuator_lengthrange[i]
        L0 = (lr[1] - lr[0]) / (g[1] - g[0])
        LT = lr[0] - g[0] * L0
        heads[m.actuator(i).name] = dict(
            F=g[2],
            L0=L0,
            LT=LT,
            lmin=g[4],
            lmax=g[5],
            vmax=g[6],
            fpmax=g[7],
            fvmax=g[8],
            lref=(lref[i] - LT) / L0,
        )
    mujoco.mj_kinematics(m, d)
    humerus = float(
        np.linalg.norm(d.xpos[m.body("r_ulna_radius_hand").id] - d.xpos[m.body("r_humerus").id])
    )
    h = 1e-6
    th = np.radians(np.arange(0, 131, 5))
    re = np.array(
        [
            -(
                tendon_lengths(m, d, {js: 0.0, je: q + h})
                - tendon_lengths(m, d, {js: 0.0, je: q - h})
            )
            / (2 * h)
            for q in th
        ]
    )
    qs = np.radians(np.arange(-60, 91, 5))
    rs = np.array(
        [
            -(
                tendon_lengths(m, d, {js: q + h, je: math.pi / 2})
                - tendon_lengths(m, d, {js: q - h, je: math.pi / 2})
            )
            / (2 * h)
            for q in qs
        ]
    )
    names = [m.actuator(i).name for i in range(m.nu)]
    return dict(heads=heads, humerus=humerus, th=th, re=re, rs=rs, names=names)


def combine(heads: dict, names: list[str]) -> dict:
    F = np.array([heads[n]["F"] for n in names])
    w = F / F.sum()
    out = {
        k: float(sum(wi * heads[n][k] for wi, n in zip(w, names, strict=True)))
        for k in ("L0", "lmin", "lmax", "fpmax", "vmax", "fvmax", "lref")
    }
    out["F"] = float(F.sum())
    return out


def line_arm(p: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Moment arm (m) of a straight tendon from (-a, c) (humerus, elbow at 0) to the forearm
    point (b, e) rotated by th: -dl/dth."""
    a, c, b, e = p
    Q = np.stack([b * np.cos(th) - e * np.sin(th), b * np.sin(th) + e * np.cos(th)], -1)
    dQ = np.stack([-b * np.sin(th) - e * np.cos(th), b * np.cos(th) - e * np.sin(th)], -1)
    v = Q - np.array([-a, c])
    return -np.sum(v * dQ, axis=-1) / np.linalg.norm(v, axis=-1)


def main() -> None:
    ref = arm26()
    s = L_UPPER / ref["humerus"]
    H, names, re, rs, th = ref["heads"], ref["names"], ref["re"], ref["rs"], ref["th"]
    col = {n: i for i, n in enumerate(names)}

    def wmean(arr: np.ndarray, hs: list[str]) -> np.ndarray:
        F = np.array([H[n]["F"] for n in hs])
        return (arr[:, [col[n] for n in hs]] * F).sum(axis=1) / F.sum()

    groups = {
        "ef": ["BRA"],
        "ee": ["TRIlat", "TRImed"],
        "bf": ["BIClong", "BICshort"],
        "be": ["TRIlong"],
    }
    mus = {k: combine(H, v) for k, v in groups.items()}
    target = {k: s * wmean(re, v) for k, v in groups.items()}
    bic = least_squares(
        lambda p: line_arm(p, th) - target["bf"],
        [0.2, 0.02, 0.05, 0.01],
        bounds=([0.02, 0.0, 0.01, -0.02], [0.3, 0.06, 0.1, 0.04]),
    )
    bra = least_squares(
        lambda p: np.maximum(p[4], line_arm(p[:4], th)) - target["ef"],
        [0.1, 0.02, 0.03, 0.01, 0.014],
        bounds=([0.02, 0.0, 0.01, -0.02, 0.005], [0.3, 0.06, 0.1, 0.04, 0.03]),
    )
    r_tri = float(-np.mean(np.concatenate([target["ee"], target["be"]])))
    r_bf_s = float(s * np.mean(wmean(rs, groups["bf"])))
    r_be_s = float(-s * np.mean(wmean(rs, groups["be"])))
    mono = _shoulder_monoarticulars(s)
    xml = _scene_xml(s, bic.x, bra.x, r_tri, mono, r_bf_s, r_be_s)
    # compile once to measure the tendon lengths, then set each muscle's range / lengthrange
    OUT.write_text(xml.replace("{muscles}", ""))
    print(f"scale s = {L_UPPER} / {ref['humerus']:.4f} = {s:.4f}")
    lines = _muscle_lines(mono, mus, s)
    OUT.write_text(xml.replace("{muscles}", "\n".join(lines)))
    print(
        "bic line fit (a, c, b, e):",
        np.round(bic.x, 4),
        "max err mm",
        round(float(np.abs(bic.fun).max()) * 1e3, 3),
    )
    print(
        "bra fit (a, c, b, e, R):",
        np.round(bra.x, 4),
        "max err mm",
        round(float(np.abs(bra.fun).max()) * 1e3, 3),
    )
    print(
        f"triceps cylinder {r_tri * 1e3:.2f} mm; shoulder radii sf {mono['sf']['R'] * 1e3:.2f} "
        f"se {mono['se']['R'] * 1e3:.2f} bf {r_bf_s * 1e3:.2f} be {r_be_s * 1e3:.2f} mm"
    )
    print(f"wrote {OUT}")
    _table(ref, s, target)


def _shoulder_monoarticulars(s: float) -> dict[str, dict[str, float]]:
    """The shoulder flexor (DELT1) and extensor (DELT3) from MyoArm: optimal fibre length L0
    (m, scaled by ``s``), moment arm R (m) over this arm's shoulder range, force-length and
    velocity parameters."""
    span = SHOULDER[1] - SHOULDER[0]
    mono = {}
    for key, name in (("sf", "DELT1"), ("se", "DELT3")):
        r0, r1, lr0, lr1, lmin, lmax, vmax, fpmax, fvmax = MYOARM[name]
        L0 = (lr1 - lr0) / (r1 - r0) * s
        mono[key] = dict(
            F=F_SHOULDER_MONO,
            L0=L0,
            lmin=lmin,
            lmax=lmax,
            vmax=vmax,
            fpmax=fpmax,
            fvmax=fvmax,
            R=(r1 - r0) * L0 / span,
            lo=r0,
            hi=r1,
        )
    return mono


def _scene_xml(
    s: float,
    bic: np.ndarray,
    bra: np.ndarray,
    r_tri: float,
    mono: dict[str, dict[str, float]],
    r_bf_s: float,
    r_be_s: float,
) -> str:
    """The arm's MJCF from :data:`TEMPLATE`, the muscles left as ``{muscles}``: the biceps'
    line fit (a, c, b, e, m), the brachialis' (with its wrap radius, m), the triceps cylinder
    and the shoulder moment arms (m)."""
    a, c, b, e = bic
    ab, cb, bb, eb, rb = bra
    E = L_UPPER
    return TEMPLATE.format(
        s=s,
        bf_hx=E - a,
        bf_hy=c,
        bf_fx=b,
        bf_fy=e,
        ef_hx=E - ab,
        ef_hy=cb,
        ef_fx=bb,
        ef_fy=eb,
        r_bra=rb,
        r_tri=r_tri,
        r_bra3=3 * rb,
        m_sf=-mono["sf"]["R"],
        r_se=mono["se"]["R"],
        r_bfs=r_bf_s,
        r_bes=r_be_s,
        bf_torso=_torso("bf", mono, r_bf_s, r_be_s),
        bf_side=_side("bf", mono, r_bf_s, r_be_s),
        bf_h0=1.02 * r_bf_s,
        muscles="{muscles}",
    )


def _muscle_lines(
    mono: dict[str, dict[str, float]], mus: dict[str, dict[str, float]], s: float
) -> list[str]:
    """Each muscle's MJCF element, its range and lengthrange from the tendon lengths (m) of
    the model in :data:`OUT` over the arm's range of motion; prints each muscle's parameters."""
    m = mujoco.MjModel.from_xml_path(str(OUT))
    d = mujoco.MjData(m)
    qs = np.linspace(*SHOULDER, 91)
    qe = np.linspace(*ELBOW, 91)
    grid = np.array([[_tlen(m, d, a_, b_) for b_ in qe] for a_ in qs])  # (ns, ne, ntendon)
    lref = _tlen(m, d, *REF)
    order = ["sf", "se", "ef", "ee", "bf", "be"]
    lines = []
    for i, k in enumerate(order):
        lo, hi = float(grid[..., i].min()), float(grid[..., i].max())
        if k in mono:
            p = mono[k]
            L0 = p["L0"]
            LT = lo - p["lo"] * L0  # MyoArm's operating range over this arm's shoulder range
        else:
            p = mus[k]
            L0 = p["L0"] * s
            # Arm26's fibre length at the reference posture, capped at L0 (no passive force
            # there): Arm26's TRIlong at 1.263 L0 would pull the relaxed elbow with 4.1 N m of
            # extension at 90 deg, against a relaxed elbow's neutral angle of 107 +- 10 deg [WW86]
            LT = lref[i] - min(p["lref"], 1.0) * L0
        r0, r1 = (lo - LT) / L0, (hi - LT) / L0
        F = p["F"]
        print(
            f"{k}: F0 {F:.1f} N  L0 {L0:.4f} m  LT {LT:.4f} m  range {r0:.3f}-{r1:.3f} L0  "
            f"lmin {p['lmin']:.3f} lmax {p['lmax']:.3f} fpmax {p['fpmax']:.3f} vmax "
            f"{p['vmax']:.1f} fvmax {p['fvmax']:.2f}"
        )
        lines.append(
            f'    <muscle name="{k}" class="arm" tendon="{k}_tendon" force="{F:.2f}" '
            f'range="{r0:.6f} {r1:.6f}" lengthrange="{lo:.6f} {hi:.6f}" lmin="{p["lmin"]:.4f}" '
            f'lmax="{p["lmax"]:.4f}" fpmax="{p["fpmax"]:.4f}" vmax="{p["vmax"]:.1f}" '
            f'fvmax="{p["fvmax"]:.2f}"/>'
        )
    return lines


def _table(ref: dict, s: float, target: dict) -> None:
    """Markdown: this arm's elbow moment arms (central differences of its tendon lengths, shoulder
    at the reference posture) vs s x Arm26's (shoulder 0), mm."""
    m = mujoco.MjModel.from_xml_path(str(OUT))
    d = mujoco.MjData(m)
    h = 1e-6
    th = ref["th"]
    mine = np.array(
        [-(_tlen(m, d, REF[0], q + h) - _tlen(m, d, REF[0], q - h)) / (2 * h) for q in th]
    )
    cols = {"ef": 2, "ee": 3, "bf": 4, "be": 5}
    print("\n| elbow (deg) | " + " | ".join(f"{k} here / Arm26 x s" for k in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for j in range(0, len(th), 2):
        cells = [f"{mine[j, c] * 1e3:.1f} / {target[k][j] * 1e3:.1f}" for k, c in cols.items()]
        print(f"| {math.degrees(th[j]):.0f} | " + " | ".join(cells) + " |")
    err = {k: float(np.abs(mine[:, c] - target[k]).max() * 1e3) for k, c in cols.items()}
    print("max |difference| (mm): " + ", ".join(f"{k} {v:.2f}" for k, v in err.items()))


def _tlen(m: mujoco.MjModel, d: mujoco.MjData, qs: float, qe: float) -> np.ndarray:
    d.qpos[:] = [qs, qe]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    return d.ten_length.copy()


def _rot(deg: float, x: float, y: float) -> str:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return f"{c * x - s * y:.6f} {s * x + c * y:.6f} 0"


#: The shoulder angle (deg) at which each muscle's shoulder wrap has zero arc, 10 deg inside the
#: range end where the muscle is shortest: MuJoCo's cylinder wrap takes arcs below 180 deg, the
#: range is 180 deg; over the last 10 deg the path leaves the cylinder (moment arm within 2 %).
_ZERO_ARC = {"sf": 35.0, "bf": 35.0, "se": -125.0, "be": -125.0}


def _torso(k: str, mono: dict, r_bf: float, r_be: float) -> str:
    R = {"sf": mono["sf"]["R"], "se": -mono["se"]["R"], "bf": r_bf, "be": -r_be}[k]
    return _rot(_ZERO_ARC[k], -0.08, R)


def _side(k: str, mono: dict, r_bf: float, r_be: float) -> str:
    R = {"sf": mono["sf"]["R"], "se": mono["se"]["R"], "bf": r_bf, "be": r_be}[k]
    return f"0 {3 * R:.6f} 0" if k in ("sf", "bf") else f"{-3 * R:.6f} 0 0"


TEMPLATE = """\
<!-- Patient arm: a planar shoulder-elbow arm (upper arm, forearm + hand) with six MuJoCo muscles on
     spatial tendons.  GENERATED by scripts/derive_arm.py from the OpenSim Arm26 values (myo-sim
     0.2.3, scale s = {s:.4f} = this arm's upper arm / Arm26's humerus); every number is sourced
     in README.md ([W] Winter 2009, [A26] Arm26 as shipped in myo-sim 0.2.3, [MA] MyoArm
     deltoids, [AAOS] joint ranges, [M13] MuJoCo's muscle model, [WW86] passive elbow stiffness,
     [S] assumption).  The arm moves in the horizontal plane of the robot's handle (vertical
     joint axes).  twin.config.PatientConfig attaches the body `shoulder_base` (prefix `arm_`) to
     the coupled scene and ties the site `arm_hand` to the robot's handle; this file alone is a
     valid model (tests). -->
<mujoco model="patient arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast"/>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1"/>
      <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.93 0.78 0.66 1"/>
      <site size="0.004" group="4" rgba="0.2 0.8 0.3 1"/>
      <!-- [M13] muscle: activation 10 ms / deactivation 40 ms (as Arm26 / OpenSim); the
           force-length-velocity shape and L0 / LT of each muscle below ([A26], [MA]) -->
      <muscle ctrlrange="0 1" timeconst="0.01 0.04"/>
    </default>
    <default class="wrap">
      <geom type="cylinder" contype="0" conaffinity="0" group="4" density="0" rgba="0.5 0.5 0.9 0.3"/>
    </default>
  </default>

  <worldbody>
    <body name="shoulder_base" childclass="arm">
      <geom name="torso_visual" type="box" size="0.1 0.18 0.02" pos="-0.12 0.14 0" rgba="0.3 0.45 0.6 0.5"/>
      <!-- the biceps' shoulder wrap: a cylinder on the joint axis (constant shoulder moment arm,
           its radius), the torso site placed so that it wraps over the range -->
      <geom name="wrap_bf" class="wrap" size="{r_bfs:.6f} 0.02"/>
      <site name="bf_torso" pos="{bf_torso}"/>
      <site name="bf_side" pos="{bf_side}"/>
      <body name="upper">
        <!-- [W] upper arm of a 68 kg, 1.67 m adult: m = 0.028 M = 1.904 kg, L = 0.186 H = 0.31 m,
             CoM 0.436 L = 0.1352 m from the shoulder, I_cm = m (0.322 L)^2 = 0.01897 kg m2 -->
        <inertial pos="0.1352 0 0" mass="1.904" diaginertia="0.0015 0.01897 0.01897"/>
        <!-- [AAOS] horizontal extension 45 deg behind the frontal plane, horizontal flexion 135 deg
             from it (0 = arm pointing forward, toward the robot); passive stiffness/damping
             (README: [S] shoulder, [WW86] elbow); springref: the rest posture holding the handle
             at the robot's home (README) -->
        <joint name="shoulder" range="-2.356194 0.785398" stiffness="2.0" damping="0.2"
               springref="-0.8308"/>
        <geom name="upper_visual" type="capsule" fromto="0 0 0 0.31 0 0" size="0.045"/>
        <!-- elbow flexors: the biceps' line from the distal humerus to the radius fits s x Arm26's
             BIClong/BICshort moment arms; the brachialis wraps a cylinder at the elbow (Arm26
             TRI_wrap) before its line takes over -->
        <site name="bf_head" pos="0 {bf_h0:.6f} 0"/>
        <site name="bf_humerus" pos="{bf_hx:.6f} {bf_hy:.6f} 0"/>
        <site name="ef_humerus" pos="{ef_hx:.6f} {ef_hy:.6f} 0"/>
        <geom name="wrap_bra" class="wrap" pos="0.31 0 0" size="{r_bra:.6f} 0.02"/>
        <site name="bra_side" pos="0.31 {r_bra3:.6f} 0"/>
        <body name="forearm" pos="0.31 0 0">
          <!-- [W] forearm + hand: m = 0.022 M = 1.496 kg, reference length (elbow - ulnar styloid)
               0.146 H = 0.244 m, CoM 0.682 of it = 0.1664 m, I_cm = m (0.468 x 0.244)^2 =
               0.01951 kg m2; the grip (hand centre) at l2 = 0.34 m -->
          <inertial pos="0.1664 0 0" mass="1.496" diaginertia="0.0008 0.01951 0.01951"/>
          <!-- [AAOS] elbow flexion 0-150 deg -->
          <joint name="elbow" range="0 2.617994" stiffness="1.5" damping="0.15"
                 springref="1.5708"/>
          <geom name="forearm_visual" type="capsule" fromto="0 0 0 0.3 0 0" size="0.035"/>
          <geom name="hand_visual" type="ellipsoid" size="0.05 0.035 0.02" pos="0.32 0 0"/>
          <site name="hand" pos="0.34 0 0"/>
          <site name="bf_radius" pos="{bf_fx:.6f} {bf_fy:.6f} 0"/>
          <site name="ef_ulna" pos="{ef_fx:.6f} {ef_fy:.6f} 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- constant moment arms (the shoulder pair: MyoArm's operating range over the range; the
         triceps: the heads' mean, one radius; TRIlong's shoulder arm: Arm26's mean) are fixed
         tendons: a path wrapped on a cylinder centred on the joint axis has exactly this length
         up to a constant, at a fraction of the cost; length = -r q for a flexor -->
    <fixed name="sf_tendon"><joint joint="shoulder" coef="{m_sf:.6f}"/></fixed>
    <fixed name="se_tendon"><joint joint="shoulder" coef="{r_se:.6f}"/></fixed>
    <spatial name="ef_tendon"><site site="ef_humerus"/><geom geom="wrap_bra" sidesite="bra_side"/><site site="ef_ulna"/></spatial>
    <fixed name="ee_tendon"><joint joint="elbow" coef="{r_tri:.6f}"/></fixed>
    <spatial name="bf_tendon"><site site="bf_torso"/><geom geom="wrap_bf" sidesite="bf_side"/><site site="bf_head"/><site site="bf_humerus"/><site site="bf_radius"/></spatial>
    <fixed name="be_tendon"><joint joint="shoulder" coef="{r_bes:.6f}"/><joint joint="elbow" coef="{r_tri:.6f}"/></fixed>
  </tendon>

  <actuator>
    <!-- [A26] elbow flexor = BRA, elbow extensor = TRIlat + TRImed, bi-articular flexor =
         BIClong + BICshort, bi-articular extensor = TRIlong (forces added, L0 and the FLV shape
         force-weighted, L0 and LT scaled by s; LT sets Arm26's fibre length at the reference
         posture); [MA] + [S] shoulder pair.  range / lengthrange: the fibre (L0) and tendon (m)
         lengths over the joint ranges, so MuJoCo's L0 and LT are the ones derived. -->
{muscles}
  </actuator>
</mujoco>
"""

if __name__ == "__main__":
    main()
