"""The viewer's modes driven through their protocol, and the patient's arm in the viewer.

Each mode is set up on a real Viser server on 127.0.0.1 (a free port) and drawn frame by frame
through :class:`twin.visual.viewer.base.ViewerMode`.  The arm's expected pose is the planar
forward kinematics of the arm from its segment lengths read from ``models/arm/arm.xml`` (not
the code that draws it); the force arrow's expected vector is the record's force channel times
the stated 0.01 m/N.
"""

from __future__ import annotations

import ast
import copy
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controllers.pid import JointPID
from experiments.running import run_spec
from twin.batch import BatchedPlant
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import ClosedLoop, run_closed_loop
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.visual.viewer import (
    COLOURS,
    Frame,
    LiveMode,
    ManualMode,
    ReplayMode,
    TwinViewer,
    ViewerMode,
    ViewerScene,
    make_server,
)

ROOT = Path(__file__).resolve().parents[1]
TS = 0.05
#: The arrow length per newton the viewer documents (m/N; twin.visual.render.FORCE_SCALE_M_PER_N).
STATED_SCALE = 0.01


def _arm_lengths() -> tuple[float, float]:
    """Upper-arm length (shoulder -> elbow) and forearm length (elbow -> grip), m, from the MJCF."""
    root = ET.parse(ROOT / "models" / "arm" / "arm.xml").getroot()
    forearm = root.find(".//body[@name='forearm']")
    hand = forearm.find("site[@name='hand']")
    l1 = float(forearm.get("pos").split()[0])
    l2 = float(hand.get("pos").split()[0])
    return l1, l2


def _frame(now: float = 1.0, dt: float = 0.0) -> Frame:
    return Frame(now=now, dt=dt, lines_due=True, plots_due=True)


def _yaw(wxyz) -> tuple[float, np.ndarray]:
    """Rotation about z (rad) of a quaternion, and its z axis (to check the rotation is planar)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(wxyz, dtype=float))
    R = R.reshape(3, 3)
    return math.atan2(R[1, 0], R[0, 0]), R[:, 2]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture()
def scene():
    server = make_server("127.0.0.1", 0)
    try:
        s = ViewerScene(server, "coupled", cast_shadow=False)
        s.build_status_gui()
        yield s
    finally:
        server.stop()


@pytest.fixture(scope="module")
def plain_run():
    plant = BatchedPlant.from_scene("coupled", textures=True)
    return run_closed_loop(
        plant, JointPID(Ts=TS), EllipseReference(), duration=1.0, Ts=TS, single=True
    )


@pytest.fixture(scope="module")
def patient_run():
    """A short spastic-patient run through the one assembly (the live mode's spec)."""
    from experiments.cmd_view import live_spec

    ref = EllipseReference()
    settings = {"a": ref.a, "b": ref.b, "xc": ref.xc, "yc": ref.yc, "omega": ref.omega,
                "payload": 0.0, "patient": "spastic", "Ts": ARTICLE_TS_ASSUMED_S,
                "duration": 1.0}  # fmt: skip
    result = run_spec(live_spec("pid", settings))
    assert result.record is not None and "arm_q" in result.record
    return result.record


# ------------------------------------------------------------------------------ the protocol
def test_the_three_modes_are_viewer_modes_handed_what_they_show():
    assert all(isinstance(m, ViewerMode) for m in (ReplayMode(), LiveMode(Ts=TS), ManualMode()))
    # the package assembles nothing: no controller, no experiments, no plant factory of a run
    for path in (ROOT / "twin" / "visual" / "viewer").glob("*.py"):
        tree = ast.parse(path.read_text())
        mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert not any(m.split(".")[0] in ("controllers", "experiments") for m in mods), path
    live_src = (ROOT / "twin" / "visual" / "viewer" / "live.py").read_text()
    assert "MujocoPlant" not in live_src and "from_scene" not in live_src


def test_replay_mode_through_the_protocol(scene, plain_run):
    mode = ReplayMode({"pid": plain_run})
    mode.setup(scene)
    scene.build_shared_gui()
    mode.start()
    mode.replay_t = 0.5
    with scene.server.atomic():
        assert mode.on_frame(_frame())
    plant = BatchedPlant.from_scene("coupled", textures=True)
    plant.set_joint_angles(plain_run["q"][10])  # t = 0.5 s is sample 10
    for b in scene.robot.moving_bodies:
        np.testing.assert_allclose(scene.robot._frames[b].position, plant.data.xpos[b])
    assert "**Replay** `pid`" in scene.gui_status.content
    assert not scene.patient.visible and "force on hand" not in scene.gui_status.content
    mode.toggle_play()  # playing advances by dt times the speed
    mode.set_speed("x2")
    with scene.server.atomic():
        mode.on_frame(_frame(now=2.0, dt=0.1))
    assert mode.replay_t == pytest.approx(0.7)
    mode.deactivate()
    assert not mode.playing
    mode.teardown()


def test_live_mode_steps_the_loop_it_is_handed(scene):
    ref = EllipseReference()
    # built here, by the test: the mode builds nothing
    plant = BatchedPlant.from_scene("coupled", textures=True)
    loop = ClosedLoop(plant, JointPID(Ts=TS), ref, Ts=TS, duration=1.0, single=True)
    mode = LiveMode(Ts=TS)
    mode.setup(scene)
    scene.build_shared_gui()
    assert not mode.on_frame(_frame())  # nothing to show before a loop: the shell shows replay
    run = mode.run_loop(loop, {"controller": "pid", "payload": 0.0})
    assert mode.plant is plant and run.loop is loop
    assert run.advance_ticks(6) == 6
    with scene.server.atomic():
        assert mode.on_frame(_frame())
    for b in scene.robot.moving_bodies:
        np.testing.assert_allclose(scene.robot._frames[b].position, plant.data.xpos[b])
    assert "**Live** (stopped) `pid` — t = 0.30 s" in scene.gui_status.content
    assert not scene.patient.visible
    mode.teardown()


def test_manual_mode_poses_the_sliders(scene):
    mode = ManualMode()
    mode.setup(scene)
    scene.build_shared_gui()
    mode.set_joints_deg([30.0, -45.0])
    with scene.server.atomic():
        assert mode.on_frame(_frame())
    plant = BatchedPlant.from_scene("coupled", textures=True)
    plant.set_joint_angles(np.deg2rad([30.0, -45.0]))
    for b in scene.robot.moving_bodies:
        np.testing.assert_allclose(scene.robot._frames[b].position, plant.data.xpos[b])
    x, y = plant.data.site_xpos[plant.index.handle, :2] * 1e3
    assert f"x = {x:.1f} mm, y = {y:.1f} mm" in mode._gui_handle.content
    with pytest.raises(ValueError, match="need 2 joint angles"):
        mode.set_joints_deg([1.0])


# ------------------------------------------------------------------------------ the patient
def _arm_check(
    viewer: TwinViewer, qs: float, qe: float, cfg: dict, atol: float = 1e-9
) -> np.ndarray:
    """The arm nodes against the planar forward kinematics; returns the expected grip (m).

    ``atol`` bounds positions (m) and angles (rad)."""
    l1, l2 = _arm_lengths()
    arm = viewer.scene.patient.arm
    assert arm is not None and viewer.scene.patient.visible
    m = arm.model
    upper, forearm = (arm._frames[m.body(f"arm_{n}").id] for n in ("upper", "forearm"))
    shoulder = np.array([cfg["shoulder_x"], cfg["shoulder_y"]])
    a1, a2 = cfg["heading"] + qs, cfg["heading"] + qs + qe
    elbow = shoulder + l1 * np.array([math.cos(a1), math.sin(a1)])
    grip = elbow + l2 * np.array([math.cos(a2), math.sin(a2)])
    np.testing.assert_allclose(np.asarray(upper.position)[:2], shoulder, atol=1e-9)
    np.testing.assert_allclose(np.asarray(forearm.position)[:2], elbow, atol=atol)
    for node, angle in ((upper, a1), (forearm, a2)):
        yaw, z = _yaw(node.wxyz)
        assert abs(_wrap(yaw - angle)) < atol and abs(abs(z[2]) - 1) < 1e-9  # planar
    np.testing.assert_allclose(viewer.scene.patient.hand[:2], grip, atol=atol)
    return grip


def test_a_patient_run_replays_with_its_arm_and_force_arrow(patient_run, plain_run):
    rec = patient_run
    cfg = rec.meta["plant_config"]["patient"]
    # the arm is posed from the record's channel: shift the elbow 0.2 rad in a copy, so the pose
    # differs from the hand-at-handle inverse kinematics (which would hide a wrong channel)
    moved = copy.deepcopy(rec.channels)
    moved["arm_q"] = moved["arm_q"] + np.array([0.0, 0.2])
    shifted = RunRecord(rec.t, moved, copy.deepcopy(rec.meta))
    viewer = TwinViewer({"spastic": rec, "shifted": shifted, "plain": plain_run}, port=0)
    try:
        k = 30
        t = float(rec.t[k])
        viewer.replay_t = t
        viewer.scene.force_lines()  # the status line is redrawn now (else every 0.1 s)
        viewer.push_frame(time.perf_counter())
        qs, qe = rec["arm_q"][k]
        grip = _arm_check(viewer, qs, qe, cfg)
        # the grip holds the handle: the robot posed from q at the same sample (closed chain)
        plant = BatchedPlant.from_scene("coupled", textures=True)
        plant.set_joint_angles(rec["q"][k])
        np.testing.assert_allclose(grip, plant.data.site_xpos[plant.index.handle, :2], atol=1e-4)
        # the arrow: from the grip, 0.01 m per newton of the recorded force, in its direction
        F = rec["interaction_force"][k]
        assert np.linalg.norm(F) > 0.05  # a force to see
        shaft = viewer.scene.patient.arrow_points[0]
        np.testing.assert_allclose(shaft[0, :2], grip, atol=1e-6)
        np.testing.assert_allclose(shaft[1] - shaft[0], [*(STATED_SCALE * F), 0.0], atol=1e-6)
        assert shaft[0, 2] > viewer.scene.patient.hand[2]  # drawn above the arm: not hidden
        colour = np.asarray(viewer.scene.patient._arrow.colors).reshape(-1, 3)[0]
        assert tuple(int(c) for c in colour) == COLOURS["force"]  # the key's colour
        assert f"force on hand {np.linalg.norm(F):.1f} N" in viewer.scene.gui_status.content
        # the shifted copy's arm follows its channel
        viewer.select_run("shifted")
        viewer.push_frame(time.perf_counter())
        _arm_check(viewer, qs, qe + 0.2, cfg)
        # a run without a patient: no arm, no arrow, no force in the read-out
        viewer.select_run("plain")
        viewer.replay_t = 0.5
        viewer.scene.force_lines()
        viewer.push_frame(time.perf_counter())
        assert not viewer.scene.patient.visible
        assert not viewer.scene.patient.arm.visible
        assert "force on hand" not in viewer.scene.gui_status.content
    finally:
        viewer.close()


def test_live_mode_shows_the_arm_of_the_loop_it_is_handed():
    """A patient loop built by the one assembly (rehabtwin view's factory) shows its arm."""
    from experiments.cmd_view import controller_factories

    factories = controller_factories()
    viewer = TwinViewer(controllers={"pid": factories["pid"]}, port=0, Ts=ARTICLE_TS_ASSUMED_S)
    try:
        viewer.live_mode.set_patient("relaxed")
        viewer.start_live()
        viewer.stop_live()
        plant = viewer.live_mode.plant
        assert plant.config.patient.profile == "relaxed"
        assert viewer.live.advance_ticks(8) == 8
        viewer.scene.force_lines()
        viewer.push_frame(time.perf_counter())
        arm = viewer.scene.patient.arm
        assert arm.model is plant.model  # the loop's own plant, not one the viewer built
        ix = plant.patient_index
        cfg = plant.config.patient
        qs, qe = plant.data.qpos[ix.qadr]
        # a live plant's body poses are MuJoCo's kinematics at the start of its last physics
        # substep (mj_step), its qpos after it: they agree within one substep of motion
        placed = {"shoulder_x": cfg.shoulder_x, "shoulder_y": cfg.shoulder_y,
                   "heading": cfg.heading}  # fmt: skip
        _arm_check(viewer, qs, qe, placed, atol=5e-4)
        # the camera fit takes the arm in: its torso, around the shoulder, is in the fitted points
        assert viewer._view_points()[:, 1].max() >= cfg.shoulder_y
        kept = viewer.keep_live().record()
        F = kept["interaction_force"][-1]  # the force the last tick recorded
        shaft = viewer.scene.patient.arrow_points[0]
        np.testing.assert_allclose(shaft[1] - shaft[0], [*(STATED_SCALE * F), 0.0], atol=1e-6)
        assert f"force on hand {np.linalg.norm(F):.1f} N" in viewer.scene.gui_status.content
        assert "patient relaxed" in viewer.run_names[-1]
    finally:
        viewer.close()


def test_a_bad_patient_profile_is_refused_with_the_valid_ones():
    from experiments.cli import main

    assert main(["view", "--port", "0", "--patient", "floppy"]) == 2
