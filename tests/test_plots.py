"""Figures: every function writes a PNG, axes carry units, one colour per joint / level /
controller across figures, ranges fitted to the data, captions from the record's metadata."""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_hex

from experiments import plots
from identification.data_io import IOData
from identification.ts_model import TSModel
from twin.record import RunRecord
from twin.references import EllipseReference

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: A label's unit: the last parenthesised group.
UNIT_RE = re.compile(r"\(([^()]+)\)\s*$")
UNITS = {"deg", "mm", "s", "PWM counts", "A", "°C", "kg", "–", "PWM counts/rad", "N·m", "%"}
TS = 0.05


def _png_ok(path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000, f"{path} is not a drawn PNG"


def _axes(fig):
    """The data axes of a figure (colour bars excluded)."""
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _assert_units(fig) -> None:
    """Every axis label ends in a known unit in parentheses; an unlabelled x axis is a time axis
    above a panel whose x label is ``time (s)``."""
    xlabels = [ax.get_xlabel() for ax in _axes(fig)]
    for ax in _axes(fig):
        labels = [ax.get_ylabel()] + ([ax.get_xlabel()] if ax.get_xlabel() else [])
        if hasattr(ax, "get_zlabel"):
            labels.append(ax.get_zlabel())
        for label in labels:
            m = UNIT_RE.search(label)
            assert m and m.group(1) in UNITS, f"axis label {label!r} has no unit"
        if not ax.get_xlabel():
            assert "time (s)" in xlabels, "an unlabelled x axis outside a time-series figure"


def _line_colors(fig, pattern: str) -> set[str]:
    rx = re.compile(pattern)
    return {
        to_hex(line.get_color())
        for ax in fig.axes
        for line in ax.get_lines()
        if rx.search(str(line.get_label()))
    }


def _record(
    joints=("q1", "q12"),
    *,
    offset_deg=(1.0, -2.0),
    meta_extra=None,
    handle=True,
    duration=4.0,
) -> RunRecord:
    """A synthetic run: sinusoidal references, measured = reference - offset (deg)."""
    t = np.arange(round(duration / TS)) * TS
    nj = len(joints)
    q_ref = np.deg2rad(np.stack([30 + 20 * np.sin(t + j) for j in range(nj)], axis=1))
    q_meas = q_ref - np.deg2rad(np.asarray(offset_deg[:nj]))
    ch = {"q_ref": q_ref, "q_meas": q_meas, "pwm": 50 * np.cos(t)[:, None] * np.ones(nj)}
    if handle and nj == 2:
        ch["handle_ref_xy"] = np.stack([0.1 + 0.06 * np.cos(t), 0.32 + 0.11 * np.sin(t)], axis=1)
        ch["handle_xy"] = ch["handle_ref_xy"] + 0.002
    meta = {"Ts": TS, "joint_names": list(joints)} | (meta_extra or {})
    return RunRecord(t=t, channels=ch, meta=meta)


SPEC_META = {
    "spec": {
        "controller": "pid",
        "plant": "coupled",
        "Ts": TS,
        "twin": {"payload": {"mass": 2.0}},
        "score_start": 1.0,
        "score_stop": 3.0,
    }
}


@pytest.fixture(scope="module")
def real_run() -> RunRecord:
    """2 s of the coupled twin along the ellipse under a joint PID."""
    from controllers.pid import JointPID
    from twin.batch import BatchedPlant
    from twin.loop import run_closed_loop

    plant = BatchedPlant.from_scene("coupled")
    return run_closed_loop(
        plant,
        JointPID(Ts=TS),
        EllipseReference(),
        duration=2.0,
        Ts=TS,
        meta={"score_start": 1.0},
        single=True,
    )


def _levels(duration=4.0):
    """Synthetic three levels: decoupled ones as single-joint records keyed by joint."""

    def single(j, off, level):
        r = _record(("q1",), offset_deg=(off,), duration=duration, handle=False)
        r.channels["q_ref"] = r["q_ref"] + np.deg2rad(5.0 * j)
        r.channels["q_meas"] = r["q_meas"] + np.deg2rad(5.0 * j)
        r.meta.update(plant=level, joint=("q1", "q12")[j], score_start=1.0)
        return r

    return {
        "ts": {"q1": single(0, 0.2, "ts"), "q12": single(1, 0.3, "ts")},
        "bench": [single(0, 0.5, "bench"), single(1, 0.6, "bench")],
        "coupled": _record(meta_extra={"plant": "coupled", "score_start": 1.0}, duration=duration),
    }


# --------------------------------------------------------------------------- every figure
def test_tracking_png_units_caption(tmp_path):
    rec = _record(meta_extra=SPEC_META)
    fig = plots.plot_tracking(rec, tmp_path / "t.png", title="synthetic")
    _png_ok(tmp_path / "t.png")
    _assert_units(fig)
    cap = fig.get_suptitle()
    for part in (
        "synthetic",
        "controller pid",
        "coupled twin",
        "payload 2 kg",
        "Ts = 0.05 s",
        "scored 1–3 s",
    ):
        assert part in cap, (part, cap)
    # the error panel's RMS is over the scoring window only: the offset is constant, so 1 deg
    assert "RMS (scored): q₁ 1 deg" in " ".join(ax.get_title() for ax in fig.axes)


def test_caption_tolerates_absent_meta(tmp_path):
    rec = _record(handle=False)
    fig = plots.plot_tracking(rec, tmp_path / "t.png")
    assert fig.get_suptitle() == "Ts = 0.05 s"
    assert plots.scoring_window(rec) is None
    assert plots.record_level(rec) is None


def test_q1_one_colour_in_every_panel_and_across_figures(tmp_path, real_run):
    f1 = plots.plot_tracking(real_run, tmp_path / "a.png")
    f2 = plots.plot_tracking(_record(), tmp_path / "b.png")
    for fig in (f1, f2):
        assert _line_colors(fig, r"^q₁ (measured|error|PWM)") == {plots.JOINT_COLORS["q1"]}
        assert _line_colors(fig, r"^q₁₂ (measured|error|PWM)") == {plots.JOINT_COLORS["q12"]}
        # position, error and PWM panel of q1 each draw it
        q1_axes = [
            ax for ax in fig.axes if any(ln.get_label().startswith("q₁ ") for ln in ax.get_lines())
        ]
        assert len(q1_axes) == 3
    assert plots.JOINT_COLORS["q1"] != plots.JOINT_COLORS["q12"]


def test_real_run_tracking_draws_the_record(tmp_path, real_run):
    fig = plots.plot_tracking(real_run, tmp_path / "real.png")
    _png_ok(tmp_path / "real.png")
    _assert_units(fig)
    (meas,) = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_label() == "q₁ measured"]
    np.testing.assert_allclose(meas.get_ydata(), np.rad2deg(real_run["q_meas"][:, 0]))
    assert "scored 1–2 s" in fig.get_suptitle()
    assert "controller JointPID" in fig.get_suptitle() and "coupled twin" in fig.get_suptitle()


def test_level_colours_same_in_levels_and_coupled_vs_decoupled(tmp_path):
    levels = _levels()
    f1 = plots.plot_levels(levels, tmp_path / "levels.png")
    f2 = plots.plot_coupled_vs_decoupled(levels, tmp_path / "cvd.png")
    for f, name in ((f1, "levels.png"), (f2, "cvd.png")):
        _png_ok(tmp_path / name)
        _assert_units(f)
        for lvl, label in plots.LEVEL_LABELS.items():
            assert _line_colors(f, f"^{label}") == {plots.LEVEL_COLORS[lvl]}, (name, lvl)
    assert len(set(plots.LEVEL_COLORS.values())) == 3
    # RMS over the window of the known offsets (deg), per joint, in the error panel titles
    titles = " ".join(ax.get_title() for ax in f1.axes)
    assert "TS 0.2, bench 0.5, coupled 1 deg" in titles
    assert "TS 0.3, bench 0.6, coupled 2 deg" in titles


def test_decoupled_handle_path_is_fk_of_joint_angles(tmp_path):
    """Decoupled levels that track perfectly draw the ellipse of Eq. 40 (closed form)."""
    ref = EllipseReference()
    t = np.arange(0, 2 * np.pi, TS)
    q = ref.joint(t)

    def single(j, level):
        col = q[:, j : j + 1]
        meta = {"Ts": TS, "joint_names": ["q1"], "plant": level, "joint": ("q1", "q12")[j]}
        return RunRecord(t=t, channels={"q_ref": col, "q_meas": col.copy()}, meta=meta)

    levels = {"ts": [single(0, "ts"), single(1, "ts")]}
    fig = plots.plot_coupled_vs_decoupled(levels, tmp_path / "fk.png")
    (path,) = [
        ln
        for ax in fig.axes
        for ln in ax.get_lines()
        if str(ln.get_label()).startswith("TS model (FK")
    ]
    x_mm = 1e3 * (ref.xc + ref.a * np.cos(t))
    y_mm = 1e3 * (ref.yc + ref.b * np.sin(t))
    np.testing.assert_allclose(path.get_xdata(), x_mm, atol=1e-6)
    np.testing.assert_allclose(path.get_ydata(), y_mm, atol=1e-6)


def test_join_joint_records():
    lv = _levels()["ts"]
    joined = plots.join_joint_records(lv)
    assert joined.joint_names == ("q1", "q12")
    np.testing.assert_array_equal(joined["q_meas"][:, 1], lv["q12"]["q_meas"][:, 0])
    other = _record(("q1",), duration=2.0, handle=False)
    with pytest.raises(ValueError, match="time base"):
        plots.join_joint_records({"q1": lv["q1"], "q12": other})


def test_unknown_level_refused(tmp_path):
    with pytest.raises(ValueError, match="valid levels"):
        plots.plot_levels({"sim": _record()}, tmp_path / "x.png")


# -------------------------------------------------------------------------------- sweeps
def _rows():
    rows = []
    for ctrl, gain in (("pid", 1.0), ("pdc", 3.0)):
        for m in (0.0, 1.0, 2.0, 5.0):
            invalid = ctrl == "pid" and m == 5.0
            rows.append(
                {
                    "status": "invalid" if invalid else "ok",
                    "case": {"controller": ctrl, "plant": "coupled", "payload.mass": m},
                    "spec": {"plant": "coupled", "Ts": TS, "score_start": 6.0, "score_stop": None},
                    "metrics": {"handle_error_mm": {"rms_mm": gain + m}},
                    "safety": {
                        "valid": True,
                        "violations": [{"name": "handle_speed"}] if m == 5.0 else [],
                    },
                }
            )
    return rows


def test_sweep_one_line_per_controller_units_and_values(tmp_path):
    rows = _rows()
    fig = plots.plot_sweep(
        rows,
        x="payload.mass",
        y="metrics.handle_error_mm.rms_mm",
        group="controller",
        path=tmp_path / "s.png",
    )
    _png_ok(tmp_path / "s.png")
    _assert_units(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "payload mass (kg)"
    assert ax.get_ylabel() == "handle RMS error (mm)"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    pid = lines["controller pid"]
    assert to_hex(pid.get_color()) == plots.controller_color("pid")
    # the invalid 5 kg row is no value on the line (marked as a cross instead)
    np.testing.assert_array_equal(pid.get_xdata(), [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(pid.get_ydata(), [1.0, 2.0, 3.0])
    assert "controller pid: 1 invalid (no metric)" in lines
    ring = lines["safety limit exceeded: handle_speed"]  # pdc's 5 kg point, the one flagged
    np.testing.assert_array_equal(ring.get_xdata(), [5.0])
    np.testing.assert_array_equal(ring.get_ydata(), [8.0])
    np.testing.assert_array_equal(lines["controller pdc"].get_ydata(), [3.0, 4.0, 5.0, 8.0])
    assert "Ts = 0.05 s" in fig.get_suptitle() and "scored from 6 s" in fig.get_suptitle()


def test_controller_colour_stable_across_figures(tmp_path):
    rows = _rows()
    f1 = plots.plot_sweep(
        rows, x="payload.mass", y="metrics.handle_error_mm.rms_mm", path=tmp_path / "a.png"
    )
    only_pdc = [r for r in rows if r["case"]["controller"] == "pdc"]
    f2 = plots.plot_sweep(
        only_pdc, x="payload.mass", y="metrics.handle_error_mm.rms_mm", path=tmp_path / "b.png"
    )
    assert _line_colors(f1, "^controller pdc$") == _line_colors(f2, "^controller pdc$")
    assert plots.controller_color("my-new-law") == plots.controller_color("my-new-law")
    assert plots.controller_color("pid") != plots.controller_color("pdc")


def test_sweep_refuses_a_second_varying_parameter(tmp_path):
    rows = _rows()
    extra = [dict(r, case=dict(r["case"], **{"friction.coulomb": 0.3})) for r in rows]
    with pytest.raises(ValueError, match=r"also vary \['friction.coulomb'\]"):
        plots.plot_sweep(
            rows + extra,
            x="payload.mass",
            y="metrics.handle_error_mm.rms_mm",
            path=tmp_path / "x.png",
        )


def test_heatmap_cells_are_the_metric(tmp_path):
    rows = []
    for kp in (400.0, 1000.0):
        for m in (0.0, 2.0, 5.0):
            rows.append(
                {
                    "status": "failed" if (kp, m) == (400.0, 5.0) else "ok",
                    "case": {"controller_params.kp": kp, "payload.mass": m},
                    "metrics": {"joint_rmse_deg": {"q1": kp / 100 + m}},
                }
            )
    fig = plots.plot_heatmap(
        rows,
        x="payload.mass",
        y="controller_params.kp",
        z="metrics.joint_rmse_deg.q1",
        path=tmp_path / "h.png",
    )
    _png_ok(tmp_path / "h.png")
    _assert_units(fig)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "kp (PWM counts/rad)"
    assert fig.axes[1].get_ylabel() == "joint RMSE q₁ (deg)"  # the colour bar
    img = ax.get_images()[0].get_array()
    np.testing.assert_array_equal(img.filled(np.nan)[1], [10.0, 12.0, 15.0])
    assert img.mask[0, 2] and not img.mask[0, 1]
    assert "failed" in [t.get_text() for t in ax.texts]
    with pytest.raises(ValueError, match="several rows"):
        plots.plot_heatmap(
            rows + rows[:1],
            x="payload.mass",
            y="controller_params.kp",
            z="metrics.joint_rmse_deg.q1",
            path=tmp_path / "h2.png",
        )


@pytest.mark.parametrize(
    ("key", "label"),
    [
        ("payload.mass", "payload mass (kg)"),
        ("metrics.handle_error_mm.max_mm", "handle max error (mm)"),
        ("metrics.peak_current_a", "peak current (A)"),
        ("metrics.joint_max_error_deg.q12", "joint max error q₁₂ (deg)"),
        ("Ts", "Ts (s)"),
        ("friction.viscous", "viscous friction (N·m·s/rad)"),
        ("something_new", "something new (–)"),
    ],
)
def test_axis_labels_carry_units(key, label):
    assert plots.axis_label(key) == label


# --------------------------------------------------------------------------- TS / ANFIS
@pytest.fixture(scope="module")
def article_data() -> IOData:
    from experiments.identification_runs import excite
    from identification.excitation import staircase

    return excite("article", staircase(400, TS, seed=3), TS, "test")


def test_surfaces_z_fitted_to_the_data(tmp_path, article_data):
    model = TSModel.article()
    fig = plots.plot_surfaces(model, article_data, tmp_path / "s.png")
    _png_ok(tmp_path / "s.png")
    _assert_units(fig)
    y = article_data.y_deg[2:]  # theta(k+1) of the regressors theta(k), theta(k-1), u(k)
    lo, hi = y.min(), y.max()
    span = hi - lo
    axes3d = [ax for ax in fig.axes if hasattr(ax, "get_zlim")]
    assert len(axes3d) == 2
    for ax in axes3d:
        zlo, zhi = ax.get_zlim()
        # contains the data, no more than 20 % of the data's span beyond it either side
        assert lo - 0.2 * span <= zlo <= lo and hi <= zhi <= hi + 0.2 * span, (zlo, zhi, lo, hi)
        assert ax.get_zlabel() == "θ(k+1) (deg)"
        assert ax.get_xlabel() == "θ(k) (deg)"
        assert ax.get_ylabel() in ("θ(k−1) (deg)", "u(k) (PWM counts)")
    assert not any("theta" in ax.get_xlabel() + ax.get_ylabel() for ax in axes3d)


def test_memberships_in_article_units_over_the_data(tmp_path, article_data):
    model = TSModel.article()
    fig = plots.plot_memberships(model, tmp_path / "m.png", data=article_data)
    _png_ok(tmp_path / "m.png")
    _assert_units(fig)
    assert [ax.get_xlabel() for ax in fig.axes] == [
        "θ(k) (deg)",
        "θ(k−1) (deg)",
        "u(k) (PWM counts)",
    ]
    # the theta(k) axis spans the data; the first MF curve is the Gaussian of Table 4 (Neg)
    ax = fig.axes[0]
    y = article_data.y_deg
    assert ax.get_xlim() == pytest.approx((y[1:-1].min(), y[1:-1].max()))
    line = ax.get_lines()[0]
    c, s = -289.0366, 245.1064  # Table 4, theta(k), Neg
    gauss = np.exp(-((line.get_xdata() - c) ** 2) / (2 * s * s))
    np.testing.assert_allclose(line.get_ydata(), gauss, rtol=1e-4)


def test_identification_figures_use_the_article_units(tmp_path, article_data):
    """The figures ``rehabtwin identify table3`` writes are in the article's units: angles in
    degrees and the input in PWM counts (Fig. 12, Table 4, Fig. 14), checked on the figure
    objects — their labels AND the data they plot against the data in those units."""
    from experiments.identification_runs import _plot_table3

    learning, members, surfaces = _plot_table3(tmp_path, article_data, TSModel.article())
    for name in ("fig12_learning_data.png", "membership_functions.png", "fig14_surfaces.png"):
        _png_ok(tmp_path / name)
    for fig in (learning, members, surfaces):
        _assert_units(fig)
        labels = [ax.get_xlabel() + ax.get_ylabel() for ax in _axes(fig)]
        assert not any("(rad)" in t for t in labels), labels
    # Fig. 12: the staircase in PWM counts over time (s), the angle in degrees
    top, bottom = _axes(learning)
    assert top.get_ylabel() == "u (PWM counts)" and bottom.get_ylabel() == "θ (deg)"
    assert bottom.get_xlabel() == "time (s)"
    np.testing.assert_allclose(bottom.get_lines()[0].get_ydata(), article_data.y_deg)
    assert np.ptp(bottom.get_lines()[0].get_ydata()) > 2 * np.pi  # a span no radian plot has
    u_plotted = np.concatenate([np.asarray(c.get_ydata()) for c in top.get_lines()])
    assert np.isin(article_data.u, u_plotted).all()  # counts, as driven (not a duty fraction)
    # Table 4: theta(k), theta(k-1) in deg, u(k) in PWM counts, each axis over its data
    assert [ax.get_xlabel() for ax in _axes(members)] == [
        "θ(k) (deg)",
        "θ(k−1) (deg)",
        "u(k) (PWM counts)",
    ]
    y, u = article_data.y_deg, article_data.u
    assert _axes(members)[0].get_xlim() == pytest.approx((y[1:-1].min(), y[1:-1].max()))
    assert _axes(members)[2].get_xlim() == pytest.approx((u[1:-1].min(), u[1:-1].max()), abs=1.0)
    # Fig. 14: theta(k+1) (deg) over theta(k) (deg) and theta(k-1) (deg) / u(k) (PWM counts)
    axes3d = [ax for ax in _axes(surfaces) if hasattr(ax, "get_zlim")]
    assert {ax.get_zlabel() for ax in axes3d} == {"θ(k+1) (deg)"}
    assert {ax.get_ylabel() for ax in axes3d} == {"θ(k−1) (deg)", "u(k) (PWM counts)"}
    for fig in (learning, members, surfaces):
        plt.close(fig)


def test_learning_data_calibration_and_convergence(tmp_path, article_data):
    f1 = plots.plot_learning_data(article_data, tmp_path / "l.png")
    f2 = plots.plot_calibration_fit(
        article_data, article_data.y_deg + 0.5, tmp_path / "c.png", fit_percent=97.0, Ts=TS
    )
    rows = [
        {"test": i, "iterations": 50 * i, "agents": 10, "history": 1.0 / np.arange(1, 50 * i)}
        for i in (1, 2)
    ]
    f3 = plots.plot_convergence(rows, tmp_path / "g.png", title="E1 on the TS model")
    for f, name in ((f1, "l.png"), (f2, "c.png"), (f3, "g.png")):
        _png_ok(tmp_path / name)
        _assert_units(f)
    assert f3.get_suptitle() == "E1 on the TS model"


def test_aborted_run_says_so_and_import_is_light(tmp_path):
    import subprocess
    import sys

    rec = _record(meta_extra={"failed": "MuJoCo warning: nan in qacc"}, duration=1.0)
    fig = plots.plot_tracking(rec, tmp_path / "f.png")
    assert "ABORTED at t = 1 s" in fig.get_suptitle()
    code = "import sys, experiments.plots; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_sweep_grouped_by_plant_uses_level_colours(tmp_path):
    rows = [
        {"case": {"plant": lvl, "Ts": ts}, "metrics": {"joint_rmse_deg": {"q1": ts * k}}}
        for k, lvl in enumerate(plots.LEVELS, start=1)
        for ts in (0.01, 0.02, 0.05)
    ]
    fig = plots.plot_sweep(
        rows, x="Ts", y="metrics.joint_rmse_deg.q1", group="plant", path=tmp_path / "p.png"
    )
    for lvl in plots.LEVELS:
        assert _line_colors(fig, f"^plant {lvl}$") == {plots.LEVEL_COLORS[lvl]}
    assert fig.axes[0].get_xlabel() == "Ts (s)"


def test_level_joints_by_meta_own_name_or_position():
    def one(name, meta=None):
        return _record((name,), handle=False, meta_extra=meta or {})

    by_meta = plots.level_joints(
        [one("q1", {"joint": "q12"}), one("q1", {"joint": "q1"})], ["q1", "q12"]
    )
    assert list(by_meta) == ["q12", "q1"]
    by_name = plots.level_joints([one("q12"), one("q1")], ["q1", "q12"])
    assert list(by_name) == ["q12", "q1"]
    by_position = plots.level_joints([one("q1"), one("q1")], ["q1", "q12"])  # both say q1
    assert list(by_position) == ["q1", "q12"]


def test_each_plots_module_imports_alone_light_and_without_a_cycle():
    """Every module of the package imports first in a fresh interpreter (a ``plots`` <-> ``reports``
    cycle would fail there), without Matplotlib; :mod:`experiments.reports` does not import the
    figures; the package still offers every name the other modules import from it."""
    import pkgutil
    import subprocess
    import sys

    import experiments.plots as pkg

    modules = ["experiments.plots"] + [
        f"experiments.plots.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)
    ]
    assert {"experiments.plots.style", "experiments.plots.tracking"} <= set(modules)
    for mod in modules:
        code = f"import sys, {mod}; print(sorted(m for m in ('matplotlib',) if m in sys.modules))"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, f"{mod} does not import on its own:\n{out.stderr}"
        assert out.stdout.strip() == "[]", (mod, out.stdout)
    code = "import sys, experiments.reports; print('experiments.plots' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    used = {
        "new_figure",
        "save_figure",
        "plot_style",
        "level_joints",
        "tracking_figure",
        "JOINT_COLORS",
    }
    assert all(hasattr(pkg, name) for name in used | set(pkg.__all__))
