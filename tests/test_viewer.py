"""The Viser viewer: sweep folders as cases, windowed metrics, safety marks, ghosts, live mode on
the loop stepper, the fitted camera, and a real headless browser.

The sweep folder is made by the project's own sweep (:func:`experiments.cmd_sweep.run_sweep`,
the inline backend, records kept): real runs in the results-store layout.  The browser tests
start Debian's ``chromium`` through Python ``playwright`` (``.ci/run`` installs chromium); they
skip, saying why, where either is missing.
"""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controllers.pid import JointPID
from experiments.cmd_view import CHROMIUM, headless_chromium
from twin.batch import BatchedPlant
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import ClosedLoop, run_closed_loop
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.visual.live import LiveRun, parse_speed
from twin.visual.results import open_results, score_window, violations
from twin.visual.scene import ViserRobot, fit_camera, inflated
from twin.visual.viewer import COLOURS, GHOST_OPACITY, TwinViewer

TS = 0.05
SWEEP_TS = ARTICLE_TS_ASSUMED_S
TWO_LAPS = 4 * math.pi  # the ellipse runs at 1 rad/s: the second lap starts at 2 pi s


@pytest.fixture(scope="module")
def run():
    plant = BatchedPlant.from_scene("coupled", textures=True)
    return run_closed_loop(
        plant, JointPID(Ts=TS), EllipseReference(), duration=1.5, Ts=TS, single=True
    )


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A sweep folder: pdc, pid and pdc-article at payloads 0 and 5 kg, two laps, records kept.

    pdc and pid track within a tenth of a degree, so their poses coincide; the article's PDC
    under its former reading (pdc-article, reading M++_K++_E+_u1_A0_clip_t6) drifts off by tens
    of degrees and drives the coupler out of its range: the case with a visibly different pose
    and a safety violation.  (Under its best reading, pdc-article's default, it lags by
    ~12 deg and violates nothing.)"""
    from experiments.cmd_sweep import run_sweep
    from experiments.sweep_def import SweepDefinition

    out = tmp_path_factory.mktemp("sweep")
    definition = SweepDefinition(
        grid={"payload.mass": [0.0, 5.0]},
        controllers=["pdc", "pid", "pdc-article"],
        controller_params={"pdc-article": {"reading": "M++_K++_E+_u1_A0_clip_t6"}},
        Ts=SWEEP_TS,  # the shipped tunings of pdc and pid hold at this Ts only
        duration=TWO_LAPS,
    )
    run_sweep(out, definition, backend="inline", records=True, progress=False)
    return out


def _rows(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]


def _row(folder: Path, controller: str, payload: float) -> dict:
    return next(
        r
        for r in _rows(folder)
        if r["case"]["controller"] == controller and r["case"]["payload.mass"] == payload
    )


def _label(controller: str, payload: float) -> str:
    return f"{controller} · coupled · payload.mass={payload:g}"


# ------------------------------------------------------------------------------ opening folders
def test_sweep_folder_opens_as_cases_with_their_parameters(sweep):
    rs = open_results(sweep)
    assert rs.kind == "sweep" and len(rs.cases) == 6
    assert set(rs.varying_params) == {"controller", "payload.mass"}  # plant and joint are fixed
    assert {c.label for c in rs.cases} == {
        _label(c, p) for c in ("pdc", "pid", "pdc-article") for p in (0.0, 5.0)
    }
    assert "joint_rmse_deg.q1" in rs.metric_names and "handle_error_mm.rms_mm" in rs.metric_names
    case = rs.by_label(_label("pdc", 0.0))
    assert case.window.name == "second lap"
    assert case.window.start == pytest.approx(2 * math.pi)
    assert "second lap" in case.window.label and "6.28" in case.window.label
    # records load lazily, and are the rows' own
    row = _row(sweep, "pdc", 0.0)
    assert case.record().meta["spec_hash"] == row["hash"]


def test_run_folders_and_records_keep_working(tmp_path, sweep):
    from experiments.cli import main

    rec_path = sweep / _row(sweep, "pid", 0.0)["record"]
    one = open_results(rec_path)
    assert one.kind == "record" and one.cases[0].window.name == "second lap"  # from its meta
    assert main(["ellipse", "--controller", "pid", "--duration", "3", "--out", str(tmp_path)]) == 0
    folder = open_results(tmp_path)
    assert folder.kind == "run"
    c = folder.cases[0]
    stored = json.loads((tmp_path / "metrics.json").read_text())
    assert c.window.start == pytest.approx(stored["window_s"][0])
    assert c.metrics == stored["metrics"]
    with pytest.raises(FileNotFoundError, match=r"results\.jsonl"):
        open_results(tmp_path / "records")  # names what it looked for (the folder is missing)


def test_a_compare_folder_joins_its_decoupled_runs(tmp_path):
    """``rehabtwin compare``'s per-joint bench / TS runs pose the robot as the decoupled ghost."""
    from experiments.cli import main

    assert main(["compare", "--controller", "pdc", "--out", str(tmp_path)]) == 0
    rows = _rows(tmp_path)
    viewer = TwinViewer(open_results(tmp_path), port=0)  # no factory: nothing is recomputed
    try:
        labels = viewer.run_names
        assert labels == (
            "pdc · coupled",
            "pdc · ts · decoupled q1+q12",
            "pdc · bench · decoupled q1+q12",
        )  # the single-joint cases are in the table, not in the replay menu
        viewer.select_run("pdc · coupled", ghost="decoupled: bench twin")
        joined = viewer.results.by_label("pdc · bench · decoupled q1+q12")
        assert viewer.replay._ghost_key == joined.key
        rec = joined.record()
        for j, joint in enumerate(("q1", "q12")):
            row = next(
                r for r in rows if r["case"]["plant"] == "bench" and r["case"]["joint"] == joint
            )
            part = RunRecord.load(tmp_path / row["record"])
            np.testing.assert_array_equal(rec["q"][:, j], part["q"][:, 0])
            np.testing.assert_array_equal(rec["q_ref"][:, j], part["q_ref"][:, 0])
            viewer.select_run(joined.label)
            assert viewer.metrics_shown["joint_rmse_deg"][joint] == pytest.approx(
                row["metrics"]["joint_rmse_deg"][joint], rel=1e-12
            )
        assert "= the stored metrics" in viewer.replay._gui_metrics.content
    finally:
        viewer.close()


def test_score_window_sources_and_names():
    ellipse = {"kind": "ellipse", "omega": 1.0}
    spec = {"reference": ellipse, "duration": TWO_LAPS, "score_start": None}
    w = score_window({}, spec=spec, window_s=[2 * math.pi, TWO_LAPS])
    assert (w.name, w.source) == ("second lap", "stored window")
    assert score_window({}, spec=spec | {"score_start": 0.0}).name == "whole run"
    assert score_window({}, spec={"duration": 4.0}, window_s=[2.0, 4.0]).name == "second half"
    assert score_window({}).label == "whole run, t ≥ 0.00 s"


def test_safety_reports_are_read_tolerantly():
    good = {"name": "current_peak", "first_time_s": 1.25, "worst": 11.0, "limit": 10.4, "unit": "A"}
    vs = violations({"valid": True, "violations": [good, {"worst": 3}, "junk", {"name": "x"}]})
    assert [v.name for v in vs] == ["current_peak", "x"]  # nameless and non-dict entries dropped
    assert vs[1].first_time_s is None and "from t = 1.25 s" in vs[0].text
    assert violations(None) == () and violations({"violations": "none"}) == ()


# ------------------------------------------------------------------------------ the viewer
def test_metrics_panel_states_its_window_and_matches_the_cli(sweep):
    viewer = TwinViewer(open_results(sweep), port=0)
    try:
        viewer.select_run(_label("pdc", 0.0))
        row = _row(sweep, "pdc", 0.0)
        shown = viewer.metrics_shown
        assert shown["joint_rmse_deg"] == row["metrics"]["joint_rmse_deg"]
        assert shown["handle_error_mm"] == row["metrics"]["handle_error_mm"]
        # independent: RMSE of the second lap straight from the record's channels
        rec = viewer.replay._tracks[viewer.replay._current].record
        sel = rec.t >= 2 * math.pi
        err = np.degrees(rec["q_ref"][sel] - rec["q_meas"][sel])
        np.testing.assert_allclose(
            [shown["joint_rmse_deg"][j] for j in ("q1", "q12")],
            np.sqrt(np.mean(err**2, axis=0)),
            rtol=1e-12,
        )
        whole = np.sqrt(np.mean(np.degrees(rec["q_ref"] - rec["q_meas"]) ** 2, axis=0))
        windowed = np.array([shown["joint_rmse_deg"][j] for j in ("q1", "q12")])
        assert np.max(np.abs(whole - windowed)) > 1e-5  # the window matters here (1e-12 above)
        text = viewer.replay._gui_metrics.content
        assert "second lap, 6.28 s ≤ t < 12.57 s" in text
        assert f"{row['metrics']['joint_rmse_deg']['q1']:.3f} deg" in text
        assert "= the stored metrics" in text
    finally:
        viewer.close()


def test_violations_are_marked_on_the_timeline_and_the_path(sweep):
    viewer = TwinViewer(open_results(sweep), port=0)
    try:
        viewer.select_run(_label("pdc-article", 5.0))
        row = _row(sweep, "pdc-article", 5.0)
        firsts = sorted(v["first_time_s"] for v in row["safety"]["violations"])
        assert firsts, "the article's PDC drives the coupler out of its range"
        marks = [t for t, text in viewer.timeline_marks if text == "⚠"]
        np.testing.assert_allclose(sorted(marks), firsts)
        slider_marks = [m.value for m in viewer.replay._gui_time._marks]
        for t in firsts:
            assert min(abs(np.array(slider_marks) - t)) < 1e-9
        assert len(viewer.replay._markers) == len(firsts)
        for name in (v["name"] for v in row["safety"]["violations"]):
            assert name in viewer.replay._gui_safety.content
        # the table shows each case's violation count and the chosen metric
        table = viewer.case_table()
        assert f"⚠ {len(firsts)}" in table and "handle_error_mm.rms_mm" in table
        # a case without a report says so
        case = viewer.results.by_label(_label("pid", 0.0))
        case.safety = None
        viewer.select_run(case.label)
        assert "no safety report" in viewer.replay._gui_safety.content
        assert [t for t, text in viewer.timeline_marks if text == "⚠"] == []
    finally:
        viewer.close()


def test_a_second_case_is_the_ghost_and_the_pose_is_its_own(sweep):
    viewer = TwinViewer(open_results(sweep), port=0)
    try:
        viewer.replay_t = 3.0
        viewer.select_run(_label("pdc", 0.0), ghost=_label("pid", 5.0))
        viewer._push_frame(time.perf_counter())
        assert viewer.ghost.visible
        pose = BatchedPlant.from_scene("coupled", textures=True)
        ghost_rec = viewer.results.by_label(_label("pid", 5.0)).record()
        k = int(np.argmin(abs(ghost_rec.t - 3.0)))
        pose.set_joint_angles(ghost_rec["q"][k])
        for b in viewer.ghost.moving_bodies:
            np.testing.assert_allclose(viewer.ghost._frames[b].position, pose.data.xpos[b])
        main_rec = viewer.results.by_label(_label("pdc", 0.0)).record()
        pose.set_joint_angles(main_rec["q"][k])
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, pose.data.xpos[b])
        # clearly visible: the key colour, mostly opaque
        part = viewer.ghost._handles[0]
        assert tuple(part.color) == COLOURS["ghost"] and part.opacity == GHOST_OPACITY >= 0.6
        viewer.select_run(_label("pdc", 0.0), ghost="none")
        viewer._push_frame(time.perf_counter())
        assert not viewer.ghost.visible
        with pytest.raises(KeyError, match="'none'"):  # names what is valid
            viewer.select_run(_label("pdc", 0.0), ghost="c")
    finally:
        viewer.close()


def test_the_decoupled_run_is_offered_as_ghost(sweep):
    from experiments.cmd_view import decoupled_factory

    viewer = TwinViewer(open_results(sweep), decoupled=decoupled_factory, port=0)
    try:
        viewer.replay_t = 2.0
        viewer.select_run(_label("pdc", 0.0), ghost="decoupled: bench twin")
        viewer._push_frame(time.perf_counter())
        assert viewer.ghost.visible and viewer.replay._ghost_key.endswith("decoupled:bench")
        ghost = viewer.replay._ghost_tracks[viewer.replay._ghost_key].record
        assert ghost.meta["decoupled_plant"] == "bench" and ghost.meta["controller"] == "pdc"
        np.testing.assert_array_equal(
            ghost["q_ref"], viewer.replay._tracks[viewer.replay._current].record["q_ref"]
        )
        viewer.select_run(_label("pid", 0.0))  # the decoupled ghost follows the case
        assert (
            viewer.replay._ghost_tracks[viewer.replay._ghost_key].record.meta["controller"] == "pid"
        )
    finally:
        viewer.close()


def test_camera_fits_the_given_points():
    rng = np.random.default_rng(7)
    pts = rng.uniform([-0.1, -0.1, -0.16], [0.18, 0.43, 0.18], (500, 3))
    fov, aspect, fill = math.radians(30), 1.6, 0.9
    for window in ((0.0, 1.0), (0.0, 0.7)):
        pos, look = fit_camera(
            pts, azimuth=math.radians(-120), elevation=math.radians(-52), fov=fov,
            aspect=aspect, fill=fill, window=window,
        )  # fmt: skip
        f = (look - pos) / np.linalg.norm(look - pos)
        r = np.cross(f, [0, 0, 1])
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        rel = pts - pos
        z = rel @ f
        # pixel coordinates in [0, 1] x [0, 1] of an image whose half-height is tan(fov / 2)
        x = 0.5 + (rel @ r) / z / (2 * math.tan(fov / 2) * aspect)
        y = 0.5 + (rel @ u) / z / (2 * math.tan(fov / 2))
        lo, hi = window
        assert x.min() >= lo - 1e-9 and x.max() <= hi + 1e-9 and 0 <= y.min() and y.max() <= 1
        # tight: the points span the fill fraction of the window one way, and are centred
        span_x = (x.max() - x.min()) / (hi - lo)
        assert max(span_x, y.max() - y.min()) == pytest.approx(fill, abs=1e-3)
        assert 0.5 * (x.max() + x.min()) == pytest.approx(0.5 * (lo + hi), abs=2e-3)
        assert 0.5 * (y.max() + y.min()) == pytest.approx(0.5, abs=2e-3)


def test_inflated_mesh_grows_a_sphere_by_the_distance_and_stays_closed():
    from twin.visual.geometry import geom_to_mesh

    sphere = geom_to_mesh(mujoco.mjtGeom.mjGEOM_SPHERE, [0.05, 0, 0], resolution=24)
    v = inflated(sphere.vertices, sphere.faces, 0.002)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.052, rtol=2e-3)  # outward, by d
    box = geom_to_mesh(mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.2, 0.3])
    w = inflated(box.vertices, box.faces, 0.002)
    # vertices sharing a position (split at the box's edges) move together: no cracks
    key = np.round(box.vertices / 1e-7).astype(np.int64)
    _, where = np.unique(key, axis=0, return_inverse=True)
    for g in range(where.max() + 1):
        same = w[where.reshape(-1) == g]
        np.testing.assert_allclose(same, same[:1].repeat(len(same), axis=0), atol=1e-12)
    assert np.all(np.abs(w).max(axis=0) > np.abs(box.vertices).max(axis=0))


# ------------------------------------------------------------------------------ live mode
def test_live_run_is_the_loop_stepper():
    """Stepping in the live runner gives exactly run_closed_loop's record (same loop)."""
    ref = EllipseReference()
    rec = run_closed_loop(
        BatchedPlant.from_scene("coupled", textures=True),
        JointPID(Ts=TS),
        ref,
        duration=1.0,
        Ts=TS,
        single=True,
    )
    plant = BatchedPlant.from_scene("coupled", textures=True)
    loop = ClosedLoop(plant, JointPID(Ts=TS), ref, Ts=TS, duration=1.0, single=True)
    live = LiveRun(loop)
    assert live.advance_ticks(12) == 12 and live.advance_ticks(100) == 8  # 20 ticks in 1 s
    assert live.done and not live.running
    got = live.record()
    for ch in ("q", "q_meas", "pwm", "current"):
        np.testing.assert_array_equal(got[ch], rec[ch])
    np.testing.assert_array_equal(np.array([e[3] for e in live.log]), rec["pwm"])


def test_live_speed_labels():
    assert parse_speed("x4") == 4.0 and math.isinf(parse_speed("max"))
    with pytest.raises(ValueError, match="valid"):
        parse_speed("x3")


def _loop_factory(make_controller, calls=None):
    """A live-mode factory: the loop of ``make_controller(Ts, plant, reference)`` on the coupled
    twin with the live payload along the live ellipse (built here: ``twin`` assembles nothing)."""
    from twin.config import PayloadConfig, TwinConfig

    def build(s):
        reference = EllipseReference(a=s["a"], b=s["b"], xc=s["xc"], yc=s["yc"], omega=s["omega"])
        plant = BatchedPlant.from_scene(
            "coupled", TwinConfig(payload=PayloadConfig(mass=s["payload"])), textures=True
        )
        ctrl = make_controller(s["Ts"], plant, reference)
        if calls is not None:
            calls.append((s["Ts"], tuple(plant.joint_names), type(reference).__name__))
        return ClosedLoop(plant, ctrl, reference, Ts=s["Ts"], duration=s["duration"], single=True)

    return build


def test_live_mode_at_x4_runs_at_least_three_times_faster_than_wall_time():
    pid = {"pid": _loop_factory(lambda Ts, plant, reference: JointPID(Ts=Ts, n_joints=2))}
    viewer = TwinViewer(controllers=pid, port=0).start()  # frames pushed at 30 /s
    try:
        viewer.set_live_speed("x4")
        viewer.start_live()
        time.sleep(0.3)  # the worker is running
        s0, w0 = viewer.live.t, time.perf_counter()
        time.sleep(2.0)
        s1, w1 = viewer.live.t, time.perf_counter()
        ratio = (s1 - s0) / (w1 - w0)
        assert ratio >= 3.0, f"live x4 advanced run time only {ratio:.2f}x wall time"
        assert ratio <= 4.2  # and no faster than asked
        assert viewer.frames_pushed > 30  # the display kept its own rate meanwhile
        assert "measured x" in viewer.scene.gui_status.content
        viewer.set_live_speed("max")
        time.sleep(0.3)
        s0, w0 = viewer.live.t, time.perf_counter()
        time.sleep(1.0)
        assert (viewer.live.t - s0) / (time.perf_counter() - w0) > ratio  # as fast as possible
    finally:
        viewer.close()


class _PD:
    """A plain PD law on the angle error (PWM counts), defined here to test the factory plumbing."""

    def __init__(self, kp: float, kd: float, Ts: float) -> None:
        self.kp, self.kd, self.Ts = kp, kd, Ts
        self.reset()

    def reset(self) -> None:
        self._prev = None

    def compute(self, t, measurement, reference):
        e = np.asarray(reference) - np.asarray(measurement)
        de = np.zeros_like(e) if self._prev is None else (e - self._prev) / self.Ts
        self._prev = e
        return np.clip(self.kp * e + self.kd * de, -255, 255)


def test_live_mode_uses_the_handed_in_factory_and_keeps_its_run():
    calls = []
    factory = _loop_factory(lambda Ts, plant, reference: _PD(kp=1500.0, kd=20.0, Ts=Ts), calls)
    viewer = TwinViewer(controllers={"pd": factory}, port=0, Ts=TS)
    try:
        viewer.live_mode._gui_payload.value = 0.3
        viewer.start_live()
        viewer.stop_live()
        assert calls == [(TS, ("q1", "q12"), "EllipseReference")]
        assert viewer.live_mode.plant.config.payload.mass == 0.3
        assert viewer.live.advance_ticks(10) == 10
        viewer._push_frame(time.perf_counter())
        for b in viewer.robot.moving_bodies:  # the pushed pose is the live plant's pose
            np.testing.assert_allclose(
                viewer.robot._frames[b].position, viewer.live_mode.plant.data.xpos[b]
            )
        trail = len(viewer.live_mode._live_trail)
        for _ in range(5):  # a stopped run keeps its trail and does not advance
            viewer._push_frame(time.perf_counter())
        assert viewer.live.loop.k >= 10 and len(viewer.live_mode._live_trail) == trail
        case = viewer.keep_live()
        assert case is not None and case.label in viewer.run_names
        assert len(case.record()) == viewer.live.loop.k
        viewer.live_mode._gui_a.value = (
            0.5  # an ellipse out of reach is refused with the IK's reason
        )
        viewer.reset_live()
        viewer.start_live()
        assert viewer.live is None and "not reachable" in viewer.live_mode._gui_live.content
    finally:
        viewer.close()


# ------------------------------------------------------------------------------ scene, CLI
def test_viser_robot_moves_exactly_the_bodies_with_joints():
    import viser

    plant = BatchedPlant.from_scene("coupled", textures=True)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        robot = ViserRobot(server, plant.model)
        robot.setup()
        m = plant.model
        with_dofs = {b for b in range(m.nbody) if m.body_weldid[b] != 0 and _has_geoms(m, b)}
        assert set(robot.moving_bodies) == with_dofs
        plant.set_joint_angles(np.array([0.4, -0.3]))
        robot.sync(plant.data)
        for b in robot.moving_bodies:
            frame = robot._frames[b]
            np.testing.assert_allclose(frame.position, plant.data.xpos[b], atol=1e-12)
            np.testing.assert_allclose(frame.wxyz, plant.data.xquat[b], atol=1e-12)
        # world vertices: the handle site lies inside the handle body's vertex box
        v = robot.vertices(plant.data)
        site = plant.data.site_xpos[plant.index.handle]
        assert np.all(v.min(axis=0) <= site) and np.all(site <= v.max(axis=0))
        robot.close()
    finally:
        server.stop()


def _has_geoms(m: mujoco.MjModel, b: int) -> bool:
    return bool(m.body_geomnum[b] > 0)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="fps must be in"):
        TwinViewer(fps=0)
    with pytest.raises(ValueError, match="port must be in"):
        TwinViewer(port=70000)


def test_replay_and_manual_poses(run):
    viewer = TwinViewer({"pid": run}, port=0)
    try:
        plant = BatchedPlant.from_scene("coupled", textures=True)
        viewer.replay_t = 0.5
        viewer._push_frame(time.perf_counter())
        plant.set_joint_angles(run["q"][10])  # t = 0.5 s is sample 10
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, plant.data.xpos[b])
        viewer.set_mode("Manual")
        for h, deg in zip(viewer.manual._gui_joints, (30.0, -45.0), strict=True):
            h.value = deg
        viewer._push_frame(time.perf_counter())
        plant.set_joint_angles(np.deg2rad([30.0, -45.0]))
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, plant.data.xpos[b])
        x, y = plant.data.site_xpos[plant.index.handle, :2] * 1e3
        assert f"x = {x:.1f} mm, y = {y:.1f} mm" in viewer.manual._gui_handle.content
    finally:
        viewer.close()


def test_cli_view_serves_and_exits(tmp_path, run, sweep, capsys):
    from experiments.cli import main

    run.save(tmp_path / "a.npz")
    argv = ["view", str(tmp_path / "a.npz"), "--port", "0", "--duration", "0.3", "--play"]
    assert main(argv) == 0
    assert "view: http://127.0.0.1:" in capsys.readouterr().out
    argv = ["view", str(sweep), "--port", "0", "--duration", "0.3", "--case", _label("pid", 5.0)]
    assert main([*argv, "--ghost", _label("pdc", 5.0)]) == 0
    assert "6 case(s)" in capsys.readouterr().out
    assert main(["view", "--port", "0", "--speed", "x3"]) == 2  # names the valid speeds
    assert "valid" in capsys.readouterr().err
    assert main(["view", str(sweep), "--port", "0", "--case", "nope"]) == 2
    assert "unknown case" in capsys.readouterr().err


# ------------------------------------------------------------------------------ browser
def _chromium_or_skip():
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian chromium is not installed (apt-get install chromium; .ci/run does)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("python playwright is not installed (pip install playwright)")


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}")


def _image(png: bytes) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(png))[..., :3].astype(float)


@pytest.mark.browser
@pytest.mark.slow
def test_headless_chromium_selects_a_second_case(sweep, tmp_path):
    """In the browser: a filled first frame; picking another case changes pose and metrics."""
    _chromium_or_skip()
    first, second = _label("pdc", 0.0), _label("pdc-article", 5.0)
    viewer = TwinViewer(open_results(sweep), port=0)
    viewer.replay_t = 4.0  # paused mid-run: the two cases' poses differ here
    viewer.replay._select_case(first)
    viewer.start()
    try:
        with headless_chromium(1280, 800) as ctx:
            page = ctx.new_page()
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            _wait(lambda: len(viewer.client_camera_fits) > 0, 30, "the camera fit")
            page.wait_for_timeout(2500)  # meshes arrive, the fit is applied and painted
            for button in page.locator(".mantine-Notification-closeButton").all():
                button.click()  # the "software WebGL" notice
            rmse1 = f"{viewer.metrics_shown['joint_rmse_deg']['q1']:.3f} deg"
            assert page.get_by_text(rmse1).count() > 0
            png_before = page.screenshot()
            before = _image(png_before)
            # pick the second case in the "Case" menu, as a user would
            box = page.locator("label", has_text="Case").first.get_attribute("for")
            page.locator(f'[id="{box}"]').click(timeout=30_000)
            page.get_by_role("option", name=second).click(timeout=30_000)
            event = viewer.wait_for_event("Case", timeout=30)
            assert event.value == second
            _wait(
                lambda: viewer.replay._case_label(viewer.replay._current or "") == second,
                10,
                "the case",
            )
            rmse2 = f"{viewer.metrics_shown['joint_rmse_deg']['q1']:.3f} deg"
            assert rmse2 != rmse1
            page.get_by_text(rmse2).first.wait_for(timeout=30_000)  # the panel shows its metrics
            page.wait_for_timeout(1500)
            png_after = page.screenshot()
            after = _image(png_after)
            # the pushed pose is the second case's at the paused time
            rec = viewer.results.by_label(second).record()
            pose = BatchedPlant.from_scene("coupled", textures=True)
            pose.set_joint_angles(rec["q"][int(np.argmin(abs(rec.t - viewer.replay_t)))])
            assert viewer.replay_t == 4.0
            for b in viewer.robot.moving_bodies:
                np.testing.assert_allclose(viewer.robot._frames[b].position, pose.data.xpos[b])
            # and Play, clicked in the page, reaches the server and runs the replay
            page.get_by_role("button", name="Play").click(timeout=30_000)
            assert viewer.wait_for_event("Play", timeout=30).value is True
            _wait(lambda: viewer.playing and viewer.replay_t > 4.0, 10, "the replay to run")
    finally:
        viewer.close()
    (tmp_path / "before.png").write_bytes(png_before)  # kept for a look (pytest --basetemp)
    (tmp_path / "after.png").write_bytes(png_after)
    # server state: the second case's row metrics
    row = _row(sweep, "pdc-article", 5.0)
    assert viewer.metrics_shown["joint_rmse_deg"] == row["metrics"]["joint_rmse_deg"]
    # the picture changed in the 3-D view (left of the panel), not only in the panel
    view = slice(0, 1280 - 420)
    changed = np.abs(after[:, view] - before[:, view]).max(axis=2) > 40
    assert changed.mean() > 0.005, f"only {changed.mean():.4f} of the 3-D view changed"
    # the first frame is filled: the robot's light-grey links span most of the view's height
    r, g, b = before[..., 0], before[..., 1], before[..., 2]
    grip = (r > 150) & (g > 50) & (g < 170) & (b < 90) & (r - b > 100)  # the orange handle
    assert grip[:, view].sum() > 2000, f"the handle is small or hidden ({grip.sum()} px)"
    dark = (r < 90) & (g < 90) & (b < 100)  # the dark base plate and motors
    rows = np.flatnonzero((grip | dark)[:, view].any(axis=1))
    assert rows.max() - rows.min() > 0.5 * before.shape[0], "the robot does not fill the view"
