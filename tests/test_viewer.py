"""The Viser viewer: scene built from the MJCF, live stepping, and a real headless browser.

The browser test starts Debian's ``chromium`` through Python ``playwright`` (``.ci/run`` installs
chromium); it skips, saying why, where either is missing.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controllers.pid import JointPID
from experiments.cmd_view import CHROMIUM, headless_chromium
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference
from twin.visual.viewer import LiveSession, TwinViewer, ViserRobot

TS = 0.05


@pytest.fixture(scope="module")
def run():
    plant = MujocoPlant.from_scene("coupled")
    return run_closed_loop(plant, JointPID(Ts=TS), EllipseReference(), duration=1.5, Ts=TS)


def test_live_session_matches_the_loop():
    """Stepping tick by tick reproduces twin.loop.run_closed_loop exactly (same plant, same law)."""
    ref = EllipseReference()
    rec = run_closed_loop(
        MujocoPlant.from_scene("coupled"), JointPID(Ts=TS), ref, duration=1.0, Ts=TS
    )
    live = LiveSession(MujocoPlant.from_scene("coupled"), JointPID(Ts=TS), ref, TS)
    assert live.advance_to(0.5) == 10  # ticks at 0, 0.05, ..., 0.45
    assert live.advance_to(1.0 - TS) == 9  # the record's last tick is at 0.95
    q_live = live.plant.data.qpos[live.plant._qadr]  # state after 19 ticks = record sample 19
    np.testing.assert_array_equal(q_live, rec["q"][19])
    logged = np.array([u for _, _, u in live.log])
    np.testing.assert_array_equal(logged, rec["pwm"][:19])


def test_viser_robot_moves_exactly_the_bodies_with_joints():
    import viser

    plant = MujocoPlant.from_scene("coupled")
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
        robot.close()
    finally:
        server.stop()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="fps must be in"):
        TwinViewer(fps=0)
    with pytest.raises(ValueError, match="port must be in"):
        TwinViewer(port=70000)


def _has_geoms(m: mujoco.MjModel, b: int) -> bool:
    return bool(m.body_geomnum[b] > 0)


def _chromium_or_skip():
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian chromium is not installed (apt-get install chromium; .ci/run does)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("python playwright is not installed (pip install playwright)")


@pytest.mark.browser
def test_headless_chromium_play_and_toggle(run):
    _chromium_or_skip()
    import imageio.v3 as iio

    viewer = TwinViewer({"pid": run}, port=0).start()
    try:
        with headless_chromium(1000, 700) as ctx:
            page = ctx.new_page()
            received: list[float] = []
            page.on(
                "websocket",
                lambda ws: ws.on("framereceived", lambda _: received.append(time.monotonic())),
            )
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            _wait(lambda: len(viewer.server.get_clients()) > 0, 30, "client connection")
            page.get_by_role("button", name="Play").click(timeout=30_000)
            page.get_by_label("Show trail").click(timeout=30_000)
            play = viewer.wait_for_event("Play", timeout=30)
            trail = viewer.wait_for_event("Show trail", timeout=30)
            assert play.value is True
            assert trail.value is False  # it starts checked; the click unchecked it
            # the server acted on both: replay running, trail line hidden
            _wait(lambda: viewer.playing and not viewer._trail_line.visible, 5, "the toggle")
            n0, t0 = len(received), time.monotonic()
            page.wait_for_timeout(1500)  # Playwright dispatches the frame events meanwhile
            rate = (len(received) - n0) / (time.monotonic() - t0)
            assert rate > 15, f"only {rate:.1f} WebSocket frames/s reached the browser"
            png = page.screenshot()
    finally:
        viewer.close()
    img = iio.imread(io.BytesIO(png))[..., :3].astype(float)
    assert img.std() > 10, "the screenshot is blank"
    # the orange handle grip (material "grip", rgb 0.85 0.45 0.1) is drawn in the 3-D view
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 150) & (g > 50) & (g < 170) & (b < 90) & (r - b > 100)
    assert orange.sum() > 100, f"the robot's handle is not visible ({orange.sum()} px)"


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}")


def test_cli_view_serves_and_exits(tmp_path, run, capsys):
    from experiments.cli import main

    run.save(tmp_path / "a.npz")
    assert (
        main(["view", str(tmp_path / "a.npz"), "--port", "0", "--duration", "0.5", "--play"]) == 0
    )
    assert "view: http://127.0.0.1:" in capsys.readouterr().out
    assert main(["view", "--port", "0", "--speed", "x3"]) == 2  # names the valid speeds
    assert "valid" in capsys.readouterr().err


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


def test_live_mode_uses_the_handed_in_factory():
    calls = []

    def factory(Ts, plant, reference):
        calls.append((Ts, tuple(plant.joint_names), type(reference).__name__))
        return _PD(kp=1500.0, kd=20.0, Ts=Ts)

    viewer = TwinViewer(controllers={"pd": factory}, port=0)
    try:
        viewer._gui_payload.value = 0.3
        viewer.start_live()  # driven by hand below, without the frame thread
        assert calls == [(0.05, ("q1", "q12"), "EllipseReference")]
        assert viewer.live.plant.config.payload.mass == 0.3
        t0 = time.perf_counter()
        viewer._push_frame(t0)
        viewer._push_frame(t0 + 0.5)  # half a second of wall time -> 10 ticks of 0.05 s
        assert viewer.live.k == 10 and viewer.live.error is None
        # the pushed pose is the live plant's pose
        plant = viewer.live.plant
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, plant.data.xpos[b])
        viewer._gui_a.value = 0.5  # an ellipse out of reach is refused with the IK's reason
        viewer.reset_live()
        viewer.start_live()
        assert viewer.live is None and "not reachable" in viewer._gui_live.content
    finally:
        viewer.close()


def test_replay_and_manual_poses(run):
    viewer = TwinViewer({"pid": run}, port=0)
    try:
        plant = MujocoPlant.from_scene("coupled")
        viewer.replay_t = 0.5
        viewer._push_frame(time.perf_counter())
        plant.set_joint_angles(run["q"][10])  # t = 0.5 s is sample 10
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, plant.data.xpos[b])
        viewer.set_mode("Manual")
        for h, deg in zip(viewer._gui_joints, (30.0, -45.0), strict=True):
            h.value = deg
        viewer._push_frame(time.perf_counter())
        plant.set_joint_angles(np.deg2rad([30.0, -45.0]))
        for b in viewer.robot.moving_bodies:
            np.testing.assert_allclose(viewer.robot._frames[b].position, plant.data.xpos[b])
        x, y = plant.data.site_xpos[plant._handle, :2] * 1e3
        assert f"x = {x:.1f} mm, y = {y:.1f} mm" in viewer._gui_handle.content
    finally:
        viewer.close()


def test_ghost_run_follows_the_dropdown(run):
    viewer = TwinViewer({"a": run, "b": run}, port=0)
    try:
        viewer.select_run("a", ghost="b")
        viewer._push_frame(time.perf_counter())
        assert viewer.ghost.visible
        viewer.select_run("a", ghost="none")
        viewer._push_frame(time.perf_counter())
        assert not viewer.ghost.visible
        with pytest.raises(KeyError, match="'none'"):  # names what is valid
            viewer.select_run("a", ghost="c")
    finally:
        viewer.close()


def test_a_stopped_live_run_keeps_its_trail():
    viewer = TwinViewer(port=0)  # the default joint PID
    try:
        viewer.start_live()
        t0 = time.perf_counter()
        for i in range(5):  # frames 0.1 s apart: 2 ticks each after the first
            viewer._push_frame(t0 + 0.1 * i)
        assert viewer.live.k == 8 and len(viewer._live_trail) == 5
        viewer.stop_live()
        for i in range(5, 50):
            viewer._push_frame(t0 + 0.1 * i)
        assert viewer.live.k == 8 and len(viewer._live_trail) == 5
    finally:
        viewer.close()
