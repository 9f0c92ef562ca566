"""The C tables and state fields of each exported structure (from the controller's own arrays)."""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from controllers.export.common import ExportError
from controllers.export.literals import c_array, c_define, c_scalar
from controllers.pid import PID

_FF = {"none": 0, "inverse": 1, "reference": 2, "measured": 3}
_BLEND = {"input": 0, "pdc": 1}
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


def controller_kind(controller: Any) -> str:
    """``"pdc"`` (a :class:`~controllers.tracking_pdc.TrackingPDC`) or ``"pid"``
    (:class:`~controllers.pid.PID`); anything else raises :class:`ExportError`."""
    from controllers.tracking_pdc import TrackingPDC

    if isinstance(controller, TrackingPDC):
        return "pdc"
    if isinstance(controller, PID):
        return "pid"
    try:
        from controllers.article_readings import ReadingPDC
    except ImportError:  # pragma: no cover - older trees
        ReadingPDC = ()  # type: ignore[assignment,misc]
    if ReadingPDC != () and isinstance(controller, ReadingPDC):
        return "reading"
    raise ExportError(
        f"no C generator for a {type(controller).__name__}; the generator exports "
        "TrackingPDC (pdc and its variants), ReadingPDC (pdc-article) and PID (pid)"
    )


def _per_joint(value: Any, nj: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(a, (nj,)).copy()
    except ValueError:
        raise ExportError(
            f"{what} has shape {a.shape}: one value per twin cannot be exported (the target is "
            f"one robot); export a controller built for one twin"
        ) from None


def _inverse_settings() -> dict[str, int]:
    """Grid, bisection, Newton and golden-section counts of ``invert_input``'s defaults."""
    from controllers.ts_inverse import invert_input

    params = inspect.signature(invert_input).parameters
    out = {}
    for key, fallback in (("n_grid", 33), ("n_bisect", 16), ("n_newton", 4), ("n_golden", 40)):
        p = params.get(key)
        out[key] = int(p.default) if p is not None and isinstance(p.default, int) else fallback
    return out


def _pdc_inverse(inverse: Mapping[str, int] | None) -> dict[str, int]:
    """The TS inverse's iteration counts: ``invert_input``'s defaults, or the given ones
    checked (a reduced inverse for a slow target: not the Python law; the README says so)."""
    inv = _inverse_settings()
    if inverse:  # a reduced inverse for a slow target: not the Python law (README says so)
        bad = sorted(set(inverse) - set(inv))
        if bad or any(
            not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in inverse.values()
        ):
            raise ExportError(
                f"inverse settings {dict(inverse)}: valid keys {sorted(inv)} with whole counts "
                ">= 0 (n_grid >= 2)"
            )
        inv = inv | {k: int(v) for k, v in inverse.items()}
        if inv["n_grid"] < 2:
            raise ExportError(f"inverse n_grid must be >= 2, got {inv['n_grid']}")
    return inv


def _pdc_defines(
    ctrl: Any, *, nr: int, n_mf: list[int], nk: int, inv: Mapping[str, int], cpr: int, pwm: float
) -> list[str]:
    """The PDC's macros: sizes, switches, the inverse's counts, the scalar constants."""
    t: list[str] = []
    t.append(c_define("NR", nr, comment="rules"))
    for v, label in enumerate(("theta(k)", "theta(k-1)", "u(k)")):
        t.append(c_define(f"NMF{v}", n_mf[v], comment=f"membership functions on {label}"))
    t.append(c_define("MAXMF", max(n_mf)))
    t.append(c_define("NK", nk, comment="gains per rule: e(k), e(k-1)" + (", z(k)" * (nk == 3))))
    t.append(c_define("INTEGRAL", int(ctrl.integral)))
    t.append(c_define("FF_NONE", 0) + c_define("FF_INVERSE", 1))
    t.append(c_define("FF_REFERENCE", 2) + c_define("FF_MEASURED", 3))
    t.append(c_define("FF_STATE", _FF[ctrl.ff_state], comment=f"ff_state = {ctrl.ff_state}"))
    t.append(c_define("NEEDS_INVERSE", int(ctrl.ff_state != "none")))
    t.append(c_define("BLEND_INPUT", 0) + c_define("BLEND_PDC", 1))
    t.append(c_define("BLEND", _BLEND[ctrl.blend], comment=f"blend = {ctrl.blend}"))
    for key in ("n_grid", "n_bisect", "n_newton", "n_golden"):
        t.append(c_define(key.upper(), inv[key], comment="controllers.ts_inverse.invert_input"))
    t.append(c_scalar("GOLDEN", _GOLDEN, comment="(sqrt 5 - 1) / 2"))
    t.append(c_scalar("DEG_PER_COUNT", 360.0 / cpr, comment=f"encoder: {cpr} counts/rev"))
    t.append(c_scalar("RDOT_SCALE", 1.0 / (2.0 * ctrl.Ts), comment="1 / (2 Ts), 1/s"))
    t.append(c_scalar("PWM_LIMIT", pwm, comment="saturation, counts"))
    t.append(c_scalar("B_MIN", ctrl.b_min, comment="smallest |blended b|, deg/count"))
    t.append(c_scalar("DZ_WIDTH_INV", 1.0 / ctrl.deadzone_width, comment="1/counts"))
    t.append(c_scalar("CV_INV", 1.0 / ctrl.coulomb_velocity, comment="1 / (deg/s)"))
    return t


def _pdc_arrays(
    ctrl: Any,
    *,
    cen: list[Any],
    iv: list[Any],
    rows: Any,
    K: Any,
    ff_scale: Any,
    dz: Any,
    coulomb: Any,
    pwm: float,
) -> list[str]:
    """The PDC's const tables: the TS model, the gains or closed-loop rows, the compensations."""
    tm = ctrl.tsmap
    t: list[str] = []
    for v, label in enumerate(("theta(k), deg", "theta(k-1), deg", "u(k), counts")):
        t.append(c_array(f"CEN{v}", "float", cen[v], comment=f"MF centres on {label}"))
        t.append(c_array(f"IV{v}", "float", iv[v], comment=f"1/sigma^2 on {label}"))
    t.append(c_array("RULE", "uint8_t", tm.rules, comment="MF index per premise input, per rule"))
    t.append(c_array("COEF", "float", tm.coef, comment="consequents a1, a2 (-), b (deg/count), c"))
    t.append(c_array("SUM12", "float", tm.coef[..., 0] + tm.coef[..., 1], comment="a1 + a2"))
    if ctrl.ff_state == "inverse":  # the law needs the designed closed loops' first rows only
        t.append(
            c_array(
                "ROW",
                "float",
                rows,
                comment="first rows of A_a - B_a K per rule (K: manifest.json)",
            )
        )
    else:
        t.append(
            c_array("K", "float", K, comment="PDC gains per rule (counts/deg; z: per deg.tick)")
        )
    t.append(c_array("FF_SCALE", "float", ff_scale, comment="feed-forward scale"))
    t.append(c_array("DZ", "float", dz, comment="dead-zone compensation, counts"))
    t.append(c_array("DZ_SCALE", "float", 1.0 - dz / pwm, comment="1 - deadzone / pwm_limit"))
    t.append(c_array("COULOMB", "float", coulomb, comment="Coulomb compensation, counts"))
    return t


def pdc_tables(
    ctrl: Any, cpr: int, inverse: Mapping[str, int] | None = None
) -> tuple[str, str, dict[str, Any]]:
    """C tables and state fields of a TrackingPDC (every number from the object's arrays)."""
    tm = ctrl.tsmap
    nj, nr = ctrl.n_joints, tm.n_rules
    K = np.asarray(ctrl.K, dtype=float)
    if K.shape != (nj, nr, K.shape[-1]):
        raise ExportError(
            f"gains of shape {K.shape}: one gain set per twin cannot be exported (the target is "
            "one robot); export a controller built for one twin"
        )
    nk = K.shape[-1]
    rows = np.broadcast_to(np.asarray(ctrl.closed_loop_rows, dtype=float), K.shape)
    n_mf = [int(tm.centers.shape[-1])] * 3
    cen = [tm.centers[:, v, :] for v in range(3)]
    iv = [tm.inv_var[:, v, :] for v in range(3)]
    pwm = float(ctrl.pwm_limit)
    dz = _per_joint(ctrl.deadzone, nj, "deadzone")
    coulomb = _per_joint(ctrl.coulomb, nj, "coulomb")
    ff_scale = _per_joint(ctrl.ff_scale, nj, "ff_scale")
    inv = _pdc_inverse(inverse)
    t = _pdc_defines(ctrl, nr=nr, n_mf=n_mf, nk=nk, inv=inv, cpr=cpr, pwm=pwm)
    t += _pdc_arrays(
        ctrl, cen=cen, iv=iv, rows=rows, K=K, ff_scale=ff_scale, dz=dz, coulomb=coulomb, pwm=pwm
    )
    fields = (
        "    float th1[NJ_]; /* theta(k-1), deg */\n"
        "    float r1[NJ_];  /* r(k-1), deg */\n"
        "    float u1[NJ_];  /* u(k-1), counts (saturated) */\n"
        "    float z[NJ_];   /* integral of the error, deg.ticks */\n"
        "    int32_t enc1[NJ_]; /* encoder count at k-1 */"
    )
    facts = {
        "rules": nr,
        "n_mf": n_mf,
        "n_gains": nk,
        "integral": bool(ctrl.integral),
        "ff_state": ctrl.ff_state,
        "blend": ctrl.blend,
        "b_min": float(ctrl.b_min),
        "inverse": inv,
        "inverse_reduced": bool(inverse),
        "pwm_limit": pwm,
        "deadzone_counts": dz.tolist(),
        "coulomb_counts": coulomb.tolist(),
        "ff_scale": ff_scale.tolist(),
        "deadzone_width_counts": float(ctrl.deadzone_width),
        "coulomb_velocity_deg_s": float(ctrl.coulomb_velocity),
        "K": K.tolist(),
    }
    return "".join(t), fields, facts


_AFFINE = {"A0": 0, "Ac": 1, "Ae": 2, "Af": 3}
_DRIVE = {"clip": 0, "free": 1, "dz6": 2}


def reading_tables(ctrl: Any, cpr: int) -> tuple[str, str, dict[str, Any]]:
    """C tables and state of the article's PDC under one reading (``ReadingPDC``)."""
    from controllers import article_readings as ar

    tm, rd = ctrl.tsmap, ctrl.reading
    if rd.state != "Sr":  # the C law keeps r(k-1) in its state: the Sr delayed error only
        raise ExportError(
            f"reading {rd.name!r}: the exported law has no held-reference state "
            "(_Sh); export a reading without it"
        )
    drive = "dz6" if rd.drive_kind == "dz" else rd.drive  # C: one dead-zone code, width below
    dzw = rd.dz_width if rd.drive_kind == "dz" else ar.DZ_COUNTS
    nj, nr = ctrl.n_joints, tm.n_rules
    K = np.asarray(ctrl.K, dtype=float)
    if K.shape != (nj, nr, 2):
        raise ExportError(f"reading gains of shape {K.shape}, expected {(nj, nr, 2)}")
    m = int(tm.centers.shape[-1])
    pwm = float(ctrl.pwm_limit)
    t = [c_define("NR", nr, comment="rules")]
    for v in range(3):
        t.append(c_define(f"NMF{v}", m))
    t.append(c_define("MAXMF", m))
    for name, code in _AFFINE.items():
        t.append(c_define(f"AFFINE_{name.upper()}", code))
    t.append(c_define("AFFINE", _AFFINE[rd.affine], comment=f"affine = {rd.affine}"))
    for name, code in _DRIVE.items():
        t.append(c_define(f"DRIVE_{name.upper()}", code))
    t.append(c_define("DRIVE", _DRIVE[drive], comment=f"drive = {rd.drive}"))
    iters = int(ar.N_FIXED_POINT) if rd.premise == "u0" else 1
    t.append(c_define("PREMISE_ITERS", iters, comment=f"premise = {rd.premise}"))
    t.append(c_scalar("DEG_PER_COUNT", 360.0 / cpr, comment=f"encoder: {cpr} counts/rev"))
    t.append(c_scalar("PWM_LIMIT", pwm, comment="saturation, counts"))
    t.append(c_scalar("B_MIN", ar.B_MIN, comment="smallest |blended b|, deg/count"))
    t.append(c_scalar("DZ_COUNTS", dzw, comment="dz drive: dead zone, counts"))
    t.append(c_scalar("DZ_SCALE", 1.0 - dzw / pwm, comment="1 - DZ / pwm_limit"))
    for v, label in enumerate(("theta(k), deg", "theta(k-1), deg", "u(k), counts")):
        t.append(c_array(f"CEN{v}", "float", tm.centers[:, v, :], comment=f"MF centres, {label}"))
        t.append(c_array(f"IV{v}", "float", tm.inv_var[:, v, :], comment=f"1/sigma^2, {label}"))
    t.append(c_array("RULE", "uint8_t", tm.rules, comment="MF index per premise input, per rule"))
    if rd.affine != "A0":  # the affine terms read the consequents
        t.append(c_array("COEF", "float", tm.coef, comment="consequents a1, a2, b, c"))
    t.append(c_array("K", "float", K, comment="signed gains per rule (counts/deg)"))
    t.append(c_array("MOUNT", "float", ctrl.mount, comment="actuator mounting per joint"))
    t.append(c_array("SIGMA", "float", ctrl.sigma, comment="feedback sign (gain x error)"))
    fields = (
        "    float th1[NJ_]; /* theta(k-1), motor frame, deg */\n"
        "    float r1[NJ_];  /* r(k-1), motor frame, deg */\n"
        "    float u1[NJ_];  /* u(k-1), motor frame, counts */\n"
        "    int32_t enc1[NJ_]; /* encoder count at k-1 */"
    )
    facts = {
        "reading": rd.name,
        "rules": nr,
        "n_mf": [m, m, m],
        "premise_iterations": iters,
        "affine": rd.affine,
        "drive": rd.drive,
        "mount": np.asarray(ctrl.mount).tolist(),
        "sigma": np.asarray(ctrl.sigma).tolist(),
        "pwm_limit": pwm,
        "K": K.tolist(),
    }
    return "".join(t), fields, facts


def pid_tables(ctrl: Any, cpr: int) -> tuple[str, str, dict[str, Any]]:
    """C tables and state fields of a PID."""
    nj, Ts = ctrl.n_joints, ctrl.Ts
    g = {k: _per_joint(getattr(ctrl, k), nj, k) for k in ("kp", "ki", "kd", "kv", "kc", "kaw")}
    dz = _per_joint(ctrl.deadzone, nj, "deadzone")
    tf, umax = float(ctrl.tf), float(ctrl.u_max)
    t = []
    t.append(c_scalar("DEG_PER_COUNT", 360.0 / cpr, comment=f"encoder: {cpr} counts/rev"))
    t.append(c_scalar("RAD_PER_COUNT", 2.0 * math.pi / cpr, comment="rad per count"))
    t.append(c_scalar("RAD_PER_DEG", math.pi / 180.0))
    t.append(c_scalar("RDOT_SCALE", (math.pi / 180.0) / (2.0 * Ts), comment="rad/deg / (2 Ts)"))
    t.append(c_scalar("TS", Ts, comment="control period, s"))
    t.append(c_scalar("D_A", tf / (tf + Ts), comment=f"Tf / (Tf + Ts), Tf = {tf:g} s"))
    t.append(c_scalar("U_MAX", umax, comment="saturation, counts"))
    t.append(c_scalar("DZ_WIDTH_INV", 1.0 / ctrl.deadzone_width, comment="1/counts"))
    t.append(c_scalar("CV_INV", 1.0 / ctrl.coulomb_velocity, comment="1 / (rad/s)"))
    t.append(c_array("KP", "float", g["kp"], comment="counts/rad"))
    t.append(c_array("KI", "float", g["ki"], comment="counts/(rad s)"))
    t.append(c_array("D_B", "float", g["kd"] / (tf + Ts), comment="kd / (Tf + Ts), counts/rad"))
    t.append(c_array("KV", "float", g["kv"], comment="velocity feed-forward, counts/(rad/s)"))
    t.append(c_array("KC", "float", g["kc"], comment="Coulomb compensation, counts"))
    t.append(c_array("KAW", "float", g["kaw"], comment="back-calculation gain, 1/s"))
    t.append(c_array("DZ", "float", dz, comment="dead-zone compensation, counts"))
    t.append(c_array("DZ_SCALE", "float", 1.0 - dz / umax, comment="1 - deadzone / u_max"))
    fields = (
        "    float i[NJ_];      /* integrator, counts */\n"
        "    float d[NJ_];      /* filtered derivative, counts */\n"
        "    int32_t enc1[NJ_]; /* encoder count at k-1 */"
    )
    facts = {k: v.tolist() for k, v in g.items()} | {
        "tf_s": tf,
        "u_max": umax,
        "deadzone_counts": dz.tolist(),
        "deadzone_width_counts": float(ctrl.deadzone_width),
        "coulomb_velocity_rad_s": float(ctrl.coulomb_velocity),
    }
    return "".join(t), fields, facts


#: Fixed-point PID: the reference in 1/REF_ONE encoder counts, Q32 / Q16 coefficients.
REF_ONE = 256
_Q16, _Q32 = 2.0**16, 2.0**32
#: tanh table of the fixed-point PID: TANH_PER_UNIT entries per unit of x on [0, TANH_X_MAX].
TANH_PER_UNIT, TANH_X_MAX = 16, 8


def _q(v: Any, scale: float) -> np.ndarray:
    a = np.rint(np.asarray(v, dtype=float) * scale)
    if np.any(np.abs(a) >= 2.0**62):
        raise ExportError(f"a fixed-point coefficient overflows int64: {v!r}")
    return a.astype(np.int64)


def pid_fixed_tables(ctrl: Any, cpr: int) -> tuple[str, str, dict[str, Any]]:
    """Integer tables and state of the fixed-point PID (module docstring of pid_fixed.c.in)."""
    nj, Ts = ctrl.n_joints, ctrl.Ts
    g = {k: _per_joint(getattr(ctrl, k), nj, k) for k in ("kp", "ki", "kd", "kv", "kc", "kaw")}
    dz = _per_joint(ctrl.deadzone, nj, "deadzone")
    tf, umax = float(ctrl.tf), float(ctrl.u_max)
    res = 2.0 * math.pi / cpr  # rad per count
    ref_rad = res / REF_ONE  # rad per reference unit
    rdot = ref_rad / (2.0 * Ts)  # rad/s per reference-unit difference r(k+1) - r(k-1)
    xs = np.arange(TANH_PER_UNIT * TANH_X_MAX + 1) / TANH_PER_UNIT
    t = []
    t.append(c_define("REF_ONE", f"{REF_ONE}LL", comment="reference units per encoder count"))
    t.append(c_define("TANH_PER_UNIT", f"{TANH_PER_UNIT}LL") + c_define("TANH_N", len(xs)))
    t.append(c_array("TANH_Q16", "int32_t", _q(np.tanh(xs), _Q16), comment="tanh on the grid"))
    t.append(c_define("D_A_Q32", f"{int(_q(tf / (tf + Ts), _Q32))}LL", comment="Tf / (Tf + Ts)"))
    t.append(
        c_define(
            "X_Q32",
            f"{int(_q(rdot / ctrl.coulomb_velocity, _Q32))}LL",
            comment="rdot / v_c per reference unit",
        )
    )
    t.append(c_define("U_MAX_Q16", f"{int(_q(umax, _Q16))}LL", comment="saturation"))
    t.append(c_define("DZ_WIDTH_INV_Q16", f"{int(_q(1.0 / ctrl.deadzone_width, _Q16))}LL"))
    t.append(c_array("KP_Q32", "int64_t", _q(g["kp"] * ref_rad, _Q32), comment="kp"))
    t.append(c_array("KI_Q32", "int64_t", _q(Ts * g["ki"] * ref_rad, _Q32), comment="Ts ki"))
    t.append(
        c_array(
            "D_B_Q32",
            "int64_t",
            _q(g["kd"] / (tf + Ts) * res, _Q32),
            comment="kd / (Tf + Ts) per count",
        )
    )
    t.append(c_array("KV_Q32", "int64_t", _q(g["kv"] * rdot, _Q32), comment="kv"))
    t.append(c_array("KC_Q16", "int64_t", _q(g["kc"], _Q16), comment="Coulomb, counts"))
    t.append(c_array("KAW_Q32", "int64_t", _q(Ts * g["kaw"], _Q32), comment="Ts kaw"))
    t.append(c_array("DZ_Q16", "int64_t", _q(dz, _Q16), comment="dead zone, counts"))
    t.append(c_array("DZ_SCALE_Q16", "int64_t", _q(1.0 - dz / umax, _Q16)))
    fields = (
        "    int32_t i[NJ_];    /* integrator, Q16 counts */\n"
        "    int32_t d[NJ_];    /* filtered derivative, Q16 counts */\n"
        "    int32_t enc1[NJ_]; /* encoder count at k-1 */"
    )
    facts = {k: v.tolist() for k, v in g.items()} | {
        "tf_s": tf,
        "u_max": umax,
        "deadzone_counts": dz.tolist(),
        "deadzone_width_counts": float(ctrl.deadzone_width),
        "coulomb_velocity_rad_s": float(ctrl.coulomb_velocity),
        "ref_one": REF_ONE,
        "tanh_table": {"per_unit": TANH_PER_UNIT, "x_max": TANH_X_MAX},
    }
    return "".join(t), fields, facts
