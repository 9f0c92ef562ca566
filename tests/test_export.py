"""The controllers as C (controllers.export) and software in the loop (controllers.export.sil).

Independent expectations: hand-worked ticks (memberships, blend, gains, compensations written out
in the test from the model's numbers chosen here), the Python controllers the twin runs, the
data files read as JSON here.  Closed-loop runs are ONE ellipse lap (2 pi s at the article's
omega = 1 rad/s, Ts 0.02 s: the whole lap shape) on the coupled twin.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from twin.constants import ARTICLE_TS_ASSUMED_S

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

from controllers.export import (  # noqa: E402
    GCC_STRICT,
    ExportError,
    compile_object,
    export_object,
)
from experiments.exporting import export_controller  # noqa: E402
from experiments.running import build_parts, build_stages  # noqa: E402

CONTROLLERS = ("pdc", "pid", "pdc-article")
LAP_S = 2 * math.pi


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """One export per controller (nominal calibration twin) and a private SIL build cache."""
    root = tmp_path_factory.mktemp("exports")
    old = os.environ.get("REHABTWIN_SIL_CACHE")
    os.environ["REHABTWIN_SIL_CACHE"] = str(root / "cache")
    out = {name: export_controller(name, root / name, measure=False) for name in CONTROLLERS}
    yield out
    if old is None:
        os.environ.pop("REHABTWIN_SIL_CACHE", None)
    else:
        os.environ["REHABTWIN_SIL_CACHE"] = old


def _round_like_the_driver(u):
    """The integer duty the twin's driver takes (driver.pwm_resolution = 1: numpy's rint)."""
    return np.rint(np.asarray(u, dtype=float))


def _c_table(source: str, name: str) -> np.ndarray:
    """Numbers of ``static const float NAME[...] = {...};`` in a generated source."""
    m = re.search(rf"static const \w+ {name}(?:\[\d+\])+ = (\{{.*?\}});", source, re.S)
    assert m, f"no table {name}"
    return np.array([float(x.rstrip("f")) for x in re.findall(r"-?[\d.]+(?:e[-+]?\d+)?f?", m[1])])


# ------------------------------------------------------------------------------ compiles
@pytest.mark.parametrize("name", CONTROLLERS)
def test_exported_code_compiles_strict_and_calls_no_libm_beyond_expf_fabsf(exports, name, tmp_path):
    res = exports[name]
    # float32 only: no promotion to double, no silent conversions
    extra = (f"-I{res.directory}", "-Wdouble-promotion", "-Wconversion", "-Wshadow")
    for opt in ("-O0", "-O2", "-Os"):
        obj = tmp_path / f"x{opt}.o"
        compile_object(res.source, obj, flags=(opt,), extra=extra)
    assert "-pedantic" in GCC_STRICT and "-Werror" in GCC_STRICT and "-std=c99" in GCC_STRICT
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True).stdout
    symbols = {line.split()[-1] for line in undefined.splitlines() if line.strip()}
    assert symbols <= {"expf", "fabsf", "memcpy", "memset"}, symbols  # no heap, no other libm
    src = res.source.read_text()
    assert "double" not in src and "malloc" not in src


# ------------------------------------------------------------------------------ hand ticks
def _run_c(res, body: str, tmp_path: Path) -> list[str]:
    p = res.prefix
    main = tmp_path / "main.c"
    main.write_text(f'#include "{p}.h"\n#include <stdio.h>\nint main(void)\n{{\n{body}\n}}\n')
    exe = tmp_path / "t"
    cmd = [
        "gcc",
        *GCC_STRICT,
        "-O2",
        f"-I{res.directory}",
        str(main),
        str(res.source),
        "-o",
        str(exe),
        "-lm",
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()


def _tick_body(p: str, enc: int, rp: float, r: float, rn: float) -> str:
    return (
        f"    {p}_state s;\n    {p}_command c;\n    const int32_t enc[1] = {{{enc}}};\n"
        f"    const float rp[1] = {{{rp}f}}, r[1] = {{{r}f}}, rn[1] = {{{rn}f}};\n"
        f"    {p}_init(&s);\n    {p}_step(&s, enc, rp, r, rn, &c);\n"
        '    printf("%.9g %d %d\\n", (double)c.u[0], (int)c.pwm[0], (int)c.dir[0]);\n'
        "    return 0;"
    )


def _model(consequents):
    from identification.ts_model import TSModel

    return TSModel(
        input_names=("theta_k", "theta_km1", "u_k"),
        centers=[[10.0, 15.0], [10.0, 15.0], [0.0, 40.0]],
        sigmas=[[5.0, 5.0], [5.0, 5.0], [40.0, 40.0]],
        consequents=consequents,
        Ts=0.02,
    )


def test_hand_worked_pdc_tick_memberships_blend_gains_compensations(tmp_path):
    """Eq. 29 law with the pdc blend at the first tick, worked by hand.

    theta = 10 deg (1000 counts of 0.01 deg), theta(k-1) = theta (first tick), u(k-1) = 0:
    every input sits on its first MF centre and one sigma from its second, so rule r = 4i+2j+k
    (i, j, k the MF indices, the last input fastest) fires w = a^(i+j+k), a = exp(-1/2), and
    h = w / (1 + a)^3.  Gains K_r = [r + 1, 0.5]; e = e1 = 10 - 9 = 1 deg.
    """
    from controllers.tracking_pdc import TrackingPDC

    model = _model(np.tile([1.0, 0.0, 0.1, 0.0], (8, 1)))
    K = np.stack([np.arange(1.0, 9.0), np.full(8, 0.5)], axis=-1)[None]  # (1, 8, 2)
    ctrl = TrackingPDC(
        model,
        gains=K,
        n_joints=1,
        Ts=0.02,
        integral=False,
        ff_state="none",
        blend="pdc",
        deadzone=6.0,
        coulomb=3.0,
        deadzone_width=1.0,
        coulomb_velocity=2.0,
    )
    res = export_object(
        ctrl,
        tmp_path / "hand",
        name="hand",
        counts_per_rev=36000,
        joint_names=("q1",),
        measure=False,
    )
    a = math.exp(-0.5)
    h = [a ** (((r >> 2) & 1) + ((r >> 1) & 1) + (r & 1)) / (1 + a) ** 3 for r in range(8)]
    assert sum(h) == pytest.approx(1.0)
    e = e1 = 1.0
    v = -(sum(hr * (r + 1) for r, hr in enumerate(h)) * e + 0.5 * e1)
    rdot = (9.01 - 8.99) / (2 * 0.02)  # deg/s
    u = v * (1 - 6 / 255) + 6 * max(-1.0, min(1.0, v)) + 3 * math.tanh(rdot / 2.0)
    out = _run_c(res, _tick_body(res.prefix, 1000, 8.99, 9.0, 9.01), tmp_path)
    assert float(out[0]) == pytest.approx(u, abs=2e-5)
    assert int(out[1]) == round(abs(u)) and int(out[2]) == (1 if u > 0 else -1)
    # and it is the Python controller's first tick, with the same reference samples
    ctrl.reference = _Preview(8.99, 9.01)
    u_py = ctrl.compute(0.0, np.radians([10.0]), np.radians([9.0]))
    assert float(out[0]) == pytest.approx(float(u_py[0]), abs=1e-4)


class _Preview:
    """A one-joint reference (deg in, rad out): ``before`` for t < 0, ``after`` for t > 0."""

    joint_names = ("q1",)

    def __init__(self, before: float, after: float, at: float = 9.0):
        self.before, self.after, self.at = before, after, at

    def joint(self, t):
        t = np.asarray(t, dtype=float)
        deg = np.where(t < 0, self.before, np.where(t > 0, self.after, self.at))
        return np.radians(deg)[:, None]


def test_hand_worked_inverse_tick_solves_the_linear_map(tmp_path):
    """ff_state inverse on a model whose rules coincide: f = a1 th + a2 th1 + b u + c, so the
    command is (target - a1 th - a2 th1 - c) / b with target = r(k+1) + g . [e, e1, z] and
    g = [a1 - b K0, a2 - b K1, -b K2] (z = 0 at the first tick); times ff_scale."""
    from controllers.tracking_pdc import TrackingPDC

    a1, a2, b, c = 1.5, -0.5, 0.2, 0.3
    model = _model(np.tile([a1, a2, b, c], (8, 1)))
    K = np.tile([2.0, -0.5, 0.1], (1, 8, 1))
    ctrl = TrackingPDC(
        model,
        gains=K,
        n_joints=1,
        Ts=0.02,
        integral=True,
        ff_state="inverse",
        ff_scale=1.25,
        deadzone=0.0,
        coulomb=0.0,
    )
    res = export_object(
        ctrl, tmp_path / "inv", name="inv", counts_per_rev=36000, joint_names=("q1",), measure=False
    )
    th = th1 = 10.0
    r, rn = 9.0, 9.5
    e = e1 = th - r
    target = rn + (a1 - b * 2.0) * e + (a2 - b * -0.5) * e1
    u = 1.25 * (target - a1 * th - a2 * th1 - c) / b
    out = _run_c(res, _tick_body(res.prefix, 1000, 8.5, r, rn), tmp_path)
    assert float(out[0]) == pytest.approx(u, abs=1e-3)  # the root, to float32 round-off
    assert int(out[1]) == round(abs(u))
    ctrl.reference = _Preview(8.5, rn)
    assert float(ctrl.compute(0.0, np.radians([th]), np.radians([r]))[0]) == pytest.approx(u)


def test_hand_worked_pid_tick(tmp_path):
    """First tick of the PID: no derivative (no past sample), integrator 0; e in rad."""
    from controllers.pid import PID

    ctrl = PID(
        Ts=0.02,
        kp=100.0,
        ki=50.0,
        kd=3.0,
        kv=20.0,
        kc=4.0,
        deadzone=5.0,
        coulomb_velocity=0.03,
        n_joints=1,
    )
    res = export_object(
        ctrl,
        tmp_path / "pid",
        name="pidh",
        counts_per_rev=36000,
        joint_names=("q1",),
        measure=False,
    )
    e = math.radians(9.0 - 10.0)
    rdot = math.radians((9.2 - 8.8) / (2 * 0.02))  # rad/s
    v = 100.0 * e + 20.0 * rdot + 4.0 * math.tanh(rdot / 0.03)
    u = v * (1 - 5 / 255) + 5 * max(-1.0, min(1.0, v))
    out = _run_c(res, _tick_body(res.prefix, 1000, 8.8, 9.0, 9.2), tmp_path)
    assert float(out[0]) == pytest.approx(u, abs=1e-4)
    assert int(out[1]) == round(abs(u)) and int(out[2]) == (1 if u > 0 else -1)


# ------------------------------------------------------------------------------ SIL
def _coupled(name: str, duration: float = LAP_S):
    from experiments.spec import RunSpec

    return RunSpec(controller=name, duration=duration)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_sil_in_the_loop_is_the_python_controller_tick_for_tick(exports, name):
    """The compiled C drives the coupled twin over one lap (with the spec's sensing and command
    stages: encoder noise, integer duty, computation delay); on every tick the Python controller
    is fed the same measurement (lockstep): the PWM agrees within 1 count with the Python command
    rounded as the driver takes it, the float command within 0.05 counts (float32 against
    float64)."""
    from controllers.export.sil import SILController
    from twin.loop import ClosedLoop

    spec = _coupled(name)
    plant, py, ref = build_parts(spec)
    sil = SILController(
        exports[name].directory, reference=ref, Ts=spec.Ts, joint_names=plant.joint_names
    )

    class Shadow:
        def reset(self):
            sil.reset()
            py.reset()
            self.u_py, self.u_c, self.pwm = [], [], []

        def compute(self, t, y, r):
            out = sil.compute(t, y, r)
            self.u_py.append(py.compute(t, y, r))
            self.u_c.append(sil.u_float.astype(float))
            self.pwm.append(out)
            return out

    shadow = Shadow()
    stages = build_stages(spec)
    assert [st.name for st in stages] == ["encoder_noise", "duty", "compute_delay"]
    loop = ClosedLoop(plant, shadow, ref, Ts=spec.Ts, duration=spec.duration, stages=stages)
    loop.reset()
    while not loop.done:
        loop.step()
    rec = loop.record()
    u_py, u_c, pwm = (np.array(x) for x in (shadow.u_py, shadow.u_c, shadow.pwm))
    assert len(pwm) == round(LAP_S / spec.Ts)
    assert np.all(pwm == np.round(pwm)) and np.all(np.abs(pwm) <= 255)  # whole counts
    assert np.array_equal(rec["u_ctrl"], pwm)  # what the command path got
    assert np.max(np.abs(pwm - _round_like_the_driver(u_py))) <= 1
    assert np.max(np.abs(u_c - u_py)) < 0.05
    assert sil.fallback == getattr(py, "fallback", 0)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_sil_and_python_closed_loops_agree_until_a_rounding_tie(exports, name):
    """Two independent closed loops, Python (command rounded like the driver) and SIL: the same
    PWM and the same joint angles on every tick until the first tick where the Python command
    lies within float32 round-off of a half count (there float32 and float64 round to different
    duties, and the loops part: one count, once, is enough to move a lap's RMSE by more than
    1e-3 deg on these loops, docs/export.md); before it the joint RMSE agrees within 1e-3 deg
    (exactly)."""
    from controllers.export.sil import SILController
    from twin.loop import run_closed_loop

    spec = _coupled(name)
    plant, py, ref = build_parts(spec)
    rp = run_closed_loop(
        plant, py, ref, duration=spec.duration, Ts=spec.Ts, stages=build_stages(spec)
    )
    plant2, _, ref2 = build_parts(spec)
    sil = SILController(exports[name].directory, reference=ref2, Ts=spec.Ts)
    rs = run_closed_loop(
        plant2, sil, ref2, duration=spec.duration, Ts=spec.Ts, stages=build_stages(spec)
    )
    duty_py, duty_c = _round_like_the_driver(rp["u_ctrl"]), rs["u_ctrl"]
    differ = np.flatnonzero(np.any(duty_py != duty_c, axis=-1))
    k = int(differ[0]) if differ.size else len(rp.t)
    n = min(k + 1, len(rp.t))  # the measurement at k still comes from equal commands
    assert np.array_equal(rp["q"][:n], rs["q"][:n]) and np.array_equal(rp["pwm"][:n], rs["pwm"][:n])
    if differ.size:
        u = np.abs(rp["u_ctrl"][k])
        tie = np.abs(u - np.floor(u) - 0.5)
        assert np.min(tie[duty_py[k] != duty_c[k]]) < 0.05, "parted without a tie"
        assert np.max(np.abs(duty_py[k] - duty_c[k])) == 1
    if k > 0:
        sl = slice(0, k)
        err = [np.sqrt(np.mean(np.degrees(r["q"][sl] - r["q_ref"][sl]) ** 2, 0)) for r in (rp, rs)]
        assert np.max(np.abs(err[0] - err[1])) <= 1e-3


def test_counting_build_matches_the_static_operation_count(exports):
    """Operations per tick of the inverse-law pdc, by hand from the algorithm: per joint 4 expf
    for the theta, theta1 memberships (2 MFs each), 2 per evaluation of the TS firing (the two u
    MFs), 1 for the tanh of the Coulomb term; the firing is evaluated once at u(k-1), then by the
    inverse (at least the 2 ends of one grid cell, at most the whole grid of n_grid points,
    n_bisect + n_newton refinements) and once more for df/du at the root, when the map has one."""
    import inspect

    from controllers.export.sil import SILController
    from controllers.ts_inverse import invert_input
    from twin.loop import run_closed_loop

    d = json.loads(exports["pdc"].manifest.read_text())["parameters"]["inverse"]
    sig = inspect.signature(invert_input).parameters  # the Python inverse's own settings
    assert all(sig[k].default == v for k, v in d.items() if k in sig)
    spec = _coupled("pdc", duration=0.5)
    plant, _, ref = build_parts(spec)
    sil = SILController(
        exports["pdc"].directory, reference=ref, Ts=spec.Ts, extra_flags=("-DREHAB_PDC_COUNT_OPS",)
    )

    class Counted:
        def reset(self):
            sil.reset()
            sil.op_counts(reset=True)
            self.n = []

        def compute(self, t, y, r):
            before = sil.fallback
            out = sil.compute(t, y, r)
            if sil.fallback == before:  # ticks with a root on both joints
                self.n.append(sil.op_counts(reset=True))
            sil.op_counts(reset=True)
            return out

    c = Counted()
    run_closed_loop(plant, c, ref, duration=spec.duration, Ts=spec.Ts)
    assert len(c.n) >= 10
    nj = 2
    refine = d["n_bisect"] + d["n_newton"]
    for n in c.n:
        assert n["expf"] == 2 * n["map"] + nj * (4 + 1)
        assert nj * (1 + 2 + refine + 1) <= n["map"] <= nj * (1 + d["n_grid"] + refine + 1)
    assert min(n["map"] for n in c.n) < nj * (1 + d["n_grid"] + refine + 1)  # the lazy grid


# ------------------------------------------------------------------------------ generated
def test_changing_a_gain_in_the_data_file_changes_the_exported_table(tmp_path):
    shipped = Path(str(resources.files("controllers").joinpath("data/tuned_pid.json")))
    data = json.loads(shipped.read_text())
    kp_new = data["params"]["kp"][0] * 1.5 + 0.125
    data["params"]["kp"][0] = kp_new
    mod = tmp_path / "tuned_pid.json"
    mod.write_text(json.dumps(data))
    base = export_controller("pid", tmp_path / "a", measure=False)
    new = export_controller("pid", tmp_path / "b", data_file=mod, measure=False)
    kp_a = _c_table(base.source.read_text(), "KP")
    kp_b = _c_table(new.source.read_text(), "KP")
    assert kp_a[0] == pytest.approx(json.loads(shipped.read_text())["params"]["kp"][0], rel=1e-7)
    assert kp_b[0] == pytest.approx(kp_new, rel=1e-7) and kp_b[1] == kp_a[1]
    prov = json.loads(new.manifest.read_text())["provenance"][0]
    assert prov["file"] == str(mod.resolve())
    assert prov["sha256"] == __import__("hashlib").sha256(mod.read_bytes()).hexdigest()
    # the PDC: a Coulomb compensation and a pole of the tuning file
    shipped = Path(str(resources.files("controllers").joinpath("data/tuned_pdc.json")))
    data = json.loads(shipped.read_text())
    data["params"]["coulomb"][1] = 7.25
    data["params"]["poles"][0][0] = 0.5
    mod = tmp_path / "tuned_pdc.json"
    mod.write_text(json.dumps(data))
    a = export_controller("pdc", tmp_path / "c", measure=False).source.read_text()
    b = export_controller("pdc", tmp_path / "d", data_file=mod, measure=False).source.read_text()
    assert _c_table(b, "COULOMB")[1] == 7.25 and _c_table(a, "COULOMB")[1] != 7.25
    rows_a, rows_b = _c_table(a, "ROW").reshape(2, 8, 3), _c_table(b, "ROW").reshape(2, 8, 3)
    assert not np.allclose(rows_a[0], rows_b[0]) and np.array_equal(rows_a[1], rows_b[1])


def test_compensation_is_fixed_from_the_calibration_twin(tmp_path):
    """The dead-zone compensation scales with the calibration twin's dead zone (shipped
    compensation_reference: 6 counts) and the README states the twin."""
    from twin.config import TwinConfig

    shipped = json.loads(resources.files("controllers").joinpath("data/tuned_pid.json").read_text())
    cfg = TwinConfig().with_overrides({"driver.deadzone": 3.0})
    res = export_controller("pid", tmp_path / "dz3", twin_config=cfg, measure=False)
    dz = _c_table(res.source.read_text(), "DZ")
    ref_dz = shipped["compensation_reference"]["deadzone_counts"]
    assert dz[0] == pytest.approx(shipped["params"]["deadzone"][0] * 3.0 / ref_dz, rel=1e-6)
    assert "dead zone 3.0 counts" in res.readme.read_text()


def test_bad_exports_and_sil_specs_are_refused(exports, tmp_path):
    from experiments.spec import RunSpec, SpecError
    from twin.config import TwinConfig

    with pytest.raises(ExportError, match="counts_per_rev"):
        cfg = TwinConfig().with_overrides({"encoder.counts_per_rev": 0})
        export_controller("pid", tmp_path / "x", measure=False, twin_config=cfg)
    with pytest.raises(ExportError, match="pdc-article"):
        export_controller("pdc-article", tmp_path / "x", data_file=__file__, measure=False)
    with pytest.raises(SpecError, match="holds the export of controller 'pid'"):
        RunSpec(controller="pdc", sil=str(exports["pid"].directory))
    with pytest.raises(SpecError, match="no exported controller"):
        RunSpec(controller="pdc", sil=str(tmp_path))
    plain = RunSpec(controller="pid")
    assert "sil" not in plain.to_dict()  # the hashes of Python-controller runs are unchanged
    s = RunSpec(controller="pid", sil=str(exports["pid"].directory))
    assert s.hash != plain.hash and RunSpec.from_json(s.to_json()) == s
    other = export_controller("pid", tmp_path / "kp", params={"kp": 100.0}, measure=False)
    moved = tmp_path / "same_path"
    shutil.copytree(exports["pid"].directory, moved)
    h1 = RunSpec(controller="pid", sil=str(moved)).hash
    for f in other.directory.iterdir():  # re-export into the same directory: another case
        shutil.copy(f, moved / f.name)
    assert RunSpec(controller="pid", sil=str(moved)).hash != h1
    from experiments.sweep_def import SweepDefinition

    sweep = SweepDefinition(
        grid={"payload.mass": [0.0, 1.0]},
        controllers=["pid"],
        sil=str(exports["pid"].directory),
        Ts=ARTICLE_TS_ASSUMED_S,
    )
    assert {spec.sil for _, spec in sweep.cases()} == {str(exports["pid"].directory)}
    assert sweep.to_dict()["sil"] == str(exports["pid"].directory)
    assert "sil" not in SweepDefinition(controllers=["pid"]).to_dict()


def test_cli_export_and_ellipse_sil(exports, tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "pid"
    assert main(["export", "--controller", "pid", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == {
        "rehab_pid.h",
        "rehab_pid.c",
        "README.md",
        "manifest.json",
    }
    readme = (out / "README.md").read_text()
    assert "tuned_pid.json" in readme and f"Ts = {ARTICLE_TS_ASSUMED_S:g} s" in readme
    assert "rehab_pid_step" in readme
    assert (
        main(
            [
                "ellipse",
                "--controller",
                "pid",
                "--sil",
                str(out),
                "--duration",
                "0.4",
                "--out",
                str(tmp_path / "run"),
            ]
        )
        == 0
    )
    assert "SIL" in capsys.readouterr().out
    assert main(["export", "--controller", "nope", "--out", str(tmp_path / "n")]) == 2
    assert "unknown controller" in capsys.readouterr().err


def test_sil_on_the_batch_backend_gives_the_inline_rows(exports):
    """A batched plant runs one C state per twin: the rows equal the inline ones."""
    from experiments.execute import execute
    from experiments.spec import RunSpec

    sil = str(exports["pid"].directory)
    specs = [
        RunSpec(controller="pid", duration=0.6, sil=sil, twin={"payload": {"mass": m}})
        for m in (0.0, 2.0)
    ]
    batch = {r.spec.hash: r for r in execute(specs, backend="batch")}
    for r in execute(specs, backend="inline"):
        b = batch[r.spec.hash]
        assert r.ok and b.ok
        assert np.array_equal(r.record["pwm"], b.record["pwm"])
        assert r.metrics["joint_rmse_deg"] == b.metrics["joint_rmse_deg"]
        assert r.record.meta["sil"]["source_sha256"] == exports["pid"].source_sha256


@pytest.mark.parametrize(
    "params",
    [
        {"ff_state": "measured"},
        {"ff_state": "reference", "blend": "pdc", "integral": False, "poles": [0.5, 0.6]},
    ],
    ids=["measured-fallback", "reference-pdc-blend-no-integral"],
)
def test_other_structures_export_and_match_in_lockstep(params, tmp_path):
    """Other TrackingPDC structures (given as parameters) export and run as the Python law; the
    measured-state inverse hits the no-root fallback (golden section) on the same ticks."""
    from controllers.export.sil import SILController
    from experiments.spec import RunSpec
    from twin.loop import ClosedLoop

    res = export_controller("pdc", tmp_path / "v", params=params, measure=False)
    spec = RunSpec(controller="pdc", controller_params=params, duration=2.0)
    plant, py, ref = build_parts(spec)
    sil = SILController(res.directory, reference=ref, Ts=spec.Ts)
    du = []

    class Shadow:
        def reset(self):
            sil.reset()
            py.reset()

        def compute(self, t, y, r):
            out = sil.compute(t, y, r)
            du.append(np.max(np.abs(sil.u_float - py.compute(t, y, r))))
            return out

    loop = ClosedLoop(
        plant, Shadow(), ref, Ts=spec.Ts, duration=spec.duration, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    assert max(du) < 0.05
    assert sil.fallback == py.fallback
    if params["ff_state"] == "measured":
        assert py.fallback > 0


def test_fixed_point_pid_hand_tick_and_lockstep(tmp_path):
    """The integer-only PID: the hand-worked first tick of the float test (reference in 1/256
    counts), and one lap of the coupled twin in lockstep with the Python PID: the duty within 1
    count on every tick, the command within 0.05 counts."""
    from controllers.export.sil import SILController
    from controllers.pid import PID
    from experiments.spec import RunSpec
    from twin.loop import ClosedLoop

    ctrl = PID(
        Ts=0.02,
        kp=100.0,
        ki=50.0,
        kd=3.0,
        kv=20.0,
        kc=4.0,
        deadzone=5.0,
        coulomb_velocity=0.03,
        n_joints=1,
    )
    res = export_object(
        ctrl,
        tmp_path / "fx",
        name="pidfx",
        counts_per_rev=36000,
        joint_names=("q1",),
        measure=False,
        fixed_point=True,
    )
    src = res.source.read_text()
    assert "float" not in src.replace("(float)u / 65536.0f", "")  # integers only, but cmd.u
    e = math.radians(9.0 - 10.0)
    rdot = math.radians((9.2 - 8.8) / (2 * 0.02))
    v = 100.0 * e + 20.0 * rdot + 4.0 * math.tanh(rdot / 0.03)
    u = v * (1 - 5 / 255) + 5 * max(-1.0, min(1.0, v))
    q = 256 * 100  # 1/256 counts per deg at 0.01 deg per count
    rp, r, rn = round(8.8 * q), 9 * q, round(9.2 * q)
    body = _tick_body(res.prefix, 1000, 0, 0, 0).replace(
        "const float rp[1] = {0f}, r[1] = {0f}, rn[1] = {0f};",
        f"const int32_t rp[1] = {{{rp}}}, r[1] = {{{r}}}, rn[1] = {{{rn}}};",
    )
    out = _run_c(res, body, tmp_path)
    assert float(out[0]) == pytest.approx(u, abs=2e-3)
    assert int(out[1]) == round(abs(u)) and int(out[2]) == (1 if u > 0 else -1)
    with pytest.raises(ExportError, match="pid only"):
        export_controller("pdc", tmp_path / "no", fixed_point=True, measure=False)
    lap = export_controller("pid", tmp_path / "lap", fixed_point=True, measure=False)
    spec = RunSpec(controller="pid", duration=LAP_S)
    plant, py, ref = build_parts(spec)
    sil = SILController(lap.directory, reference=ref, Ts=spec.Ts)
    du, dp = [], []

    class Shadow:
        def reset(self):
            sil.reset()
            py.reset()

        def compute(self, t, y, r):
            out = sil.compute(t, y, r)
            u_py = py.compute(t, y, r)
            du.append(np.max(np.abs(sil.u_float - u_py)))
            dp.append(np.max(np.abs(out - _round_like_the_driver(u_py))))
            return out

    loop = ClosedLoop(
        plant, Shadow(), ref, Ts=spec.Ts, duration=spec.duration, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    # inside the dead-zone blend (|v| < w) u = v (1 - d/255) + d v / w: a fixed-point error in v
    # reaches u multiplied by about 1 + d/w (9.8 at the re-tuned pid's 8.8-count compensation)
    slope = 1.0 + float(np.max(py.deadzone)) / py.deadzone_width
    assert max(dp) <= 1 and max(du) < 0.01 * slope


def _reading(**choice):
    from controllers.article_readings import enumerate_readings

    for r in enumerate_readings():
        if all(getattr(r, k) == v for k, v in choice.items()):
            return r.name
    raise AssertionError(f"no reading {choice}")


@pytest.mark.parametrize(
    "choice",
    [{"premise": "u0", "affine": "Af", "drive": "free"}, {"affine": "Ae", "drive": "dz6"}],
    ids=["u0-Af-free", "Ae-dz6"],
)
def test_other_readings_of_the_article_law_export_and_match_in_lockstep(choice, tmp_path):
    """pdc-article under other readings (controller_params reading=NAME): the fixed-point
    premise, the affine terms, the unclipped and dead-zone drives run as the Python law."""
    from controllers.export.sil import SILController
    from experiments.spec import RunSpec
    from twin.loop import ClosedLoop

    params = {"reading": _reading(**choice)}
    res = export_controller("pdc-article", tmp_path / "r", params=params, measure=False)
    spec = RunSpec(controller="pdc-article", controller_params=params, duration=2.0)
    plant, py, ref = build_parts(spec)
    sil = SILController(res.directory, reference=ref, Ts=spec.Ts)
    du, dp = [], []

    class Shadow:
        def reset(self):
            sil.reset()
            py.reset()

        def compute(self, t, y, r):
            out = sil.compute(t, y, r)
            u = np.clip(py.compute(t, y, r), -255, 255)  # the bridge's full scale
            du.append(np.max(np.abs(sil.u_float - u)))
            dp.append(np.max(np.abs(out - _round_like_the_driver(u))))
            return out

    loop = ClosedLoop(
        plant, Shadow(), ref, Ts=spec.Ts, duration=spec.duration, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    assert max(dp) <= 1 and max(du) < 0.05
