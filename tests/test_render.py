"""Offscreen video of a recorded run: frame count, robot visible, overlays, ghost, errors."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from controllers.pid import JointPID
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.visual.render import (
    OffscreenRenderer,
    RecordTrack,
    RenderError,
    VideoOptions,
    frame_times,
    render_run,
)

TS = 0.05
W, H = 160, 120


@pytest.fixture(scope="module")
def run() -> RunRecord:
    plant = MujocoPlant.from_scene("coupled")
    return run_closed_loop(plant, JointPID(Ts=TS), EllipseReference(), duration=1.0, Ts=TS)


@pytest.fixture(scope="module")
def gl_ok() -> None:
    plant = MujocoPlant.from_scene("coupled")
    try:
        OffscreenRenderer(plant.model, 32, 32).close()
    except RenderError as exc:
        pytest.skip(f"no offscreen OpenGL here: {exc}")


def test_frame_times_closed_form():
    # floor((t1 - t0) fps / speed) + 1 frames, the first at t0
    t = frame_times(0.0, 0.95, fps=10, speed=1)
    assert len(t) == 10 and t[0] == 0.0 and t[-1] == pytest.approx(0.9)
    assert len(frame_times(0.0, 0.95, fps=10, speed=2)) == 5
    assert len(frame_times(2.0, 2.0, fps=30, speed=1)) == 1
    with pytest.raises(ValueError, match="before start"):
        frame_times(1.0, 0.0, fps=10, speed=1)


def test_mp4_frame_count_and_robot_visible(tmp_path, run, gl_ok):
    out = tmp_path / "run.mp4"
    opts = VideoOptions(width=W, height=H, fps=10, camera="top", label=False)
    stills: dict[int, np.ndarray] = {}
    res = render_run(
        run, out, options=opts, progress=False, on_frame=lambda k, f: stills.setdefault(k, f.copy())
    )
    n_expected = int(np.floor((run.t[-1] - run.t[0]) * 10)) + 1  # 0.95 s at 10 fps -> 10
    assert res.frames == n_expected == 10
    frames = _ffmpeg_frames(out)
    assert frames.shape == (n_expected, H, W, 3)

    # Where MuJoCo's own segmentation puts the robot's geoms, the decoded video differs from
    # the background (checked on the first and last frames, for the pose at that time).
    plant = MujocoPlant.from_scene("coupled")
    track = RecordTrack(run, plant)
    with OffscreenRenderer(plant.model, W, H) as r:
        r.set_camera("top")
        for k in (0, n_expected - 1):
            track.pose(res.span[0] + k * 0.1)
            r.update(plant.data)
            seg = r.segmentation()
            robot = np.isin(seg, _robot_geoms(plant))
            assert 0.02 < robot.mean() < 0.6  # the robot covers part of the image
            frame = frames[k].astype(float)
            inside = frame[robot].mean(axis=0)
            outside = frame[~robot].mean(axis=0)
            assert np.abs(inside - outside).max() > 25, (k, inside, outside)
    # the robot moved between the first and the last frame
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0
    # the still handed to on_frame is the frame that was encoded (lossy codec: close, not equal)
    assert np.abs(stills[0].astype(int) - frames[0].astype(int)).mean() < 6


def test_gif_timelapse_with_ghost_and_paths(tmp_path, run, gl_ok):
    # the ghost: the same run delayed by 0.4 s (another pose at every frame)
    q = run["q"]
    shift = int(0.4 / TS)
    ghost = RunRecord(
        t=run.t,
        channels={"q": np.vstack([np.repeat(q[:1], shift, axis=0), q[:-shift]])},
        meta=dict(run.meta),
    )
    out = tmp_path / "run.gif"
    opts = VideoOptions(width=W, height=H, fps=10, speed=2.0, camera="top", label=False)
    with_ghost: dict[int, np.ndarray] = {}
    res = render_run(
        run,
        out,
        ghost=ghost,
        options=opts,
        progress=False,
        on_frame=lambda k, f: with_ghost.setdefault(k, f.copy()),
    )
    assert res.frames == 5  # 0.95 s at 10 fps, 2x time-lapse
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (5, H, W)
    plain: dict[int, np.ndarray] = {}
    no_overlay = VideoOptions(
        width=W,
        height=H,
        fps=10,
        speed=2.0,
        camera="top",
        label=False,
        trail=False,
        reference=False,
    )
    render_run(
        run,
        tmp_path / "plain.gif",
        options=no_overlay,
        progress=False,
        on_frame=lambda k, f: plain.setdefault(k, f.copy()),
    )
    # ghost, reference path and trail change a visible share of the last frame
    diff = np.abs(with_ghost[4].astype(int) - plain[4].astype(int)).max(axis=2) > 20
    assert diff.mean() > 0.005


def test_bad_input_is_named(tmp_path, run):
    with pytest.raises(ValueError, match=r"valid: '\.mp4', '\.gif'"):
        render_run(
            run, tmp_path / "x.avi", options=VideoOptions(width=32, height=32), progress=False
        )
    with pytest.raises(ValueError, match="fps must be a positive"):
        VideoOptions(fps=0).validate()
    with pytest.raises(ValueError, match="width must be an integer"):
        VideoOptions(width=8).validate()
    no_scene = RunRecord(t=run.t, channels={"q": run["q"]}, meta={"joint_names": ["q1", "q12"]})
    with pytest.raises(ValueError, match="names no MuJoCo scene"):
        render_run(no_scene, tmp_path / "x.mp4", progress=False)
    plant = MujocoPlant.from_scene("bench")
    with pytest.raises(ValueError, match="do not match"):
        RecordTrack(run, plant)
    assert not (tmp_path / "x.mp4").exists()


def _robot_geoms(plant: MujocoPlant) -> list[int]:
    m = plant.model
    return [g for g in range(m.ngeom) if m.body_weldid[m.geom_bodyid[g]] != 0]


def _ffmpeg_frames(path) -> np.ndarray:
    """Decode every frame with ffmpeg itself (imageio-ffmpeg's reader generator)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return np.stack([np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen])


def test_cli_render_gif_and_still(tmp_path, run, gl_ok):
    from experiments.cli import main

    rec_path = run.save(tmp_path / "record.npz")
    out, still = tmp_path / "clip.gif", tmp_path / "still.png"
    argv = ["render", str(tmp_path), "--out", str(out), "--width", "64", "--height", "48",
            "--fps", "5", "--camera", "top", "--still", str(still), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert iio.imread(out, index=None).shape[:3] == (5, 48, 64)  # 0.95 s at 5 fps
    assert iio.imread(still).shape == (48, 64, 3)
    assert main(["render", str(tmp_path / "missing.npz"), "--quiet"]) == 2
    assert rec_path.exists()


def test_decoupled_ghost_is_joint_by_joint(run):
    """Each joint of the decoupled prediction depends on its own reference only."""
    from experiments.cmd_render import decoupled_run

    base = decoupled_run(run, "ts", controller="pid")
    assert base.joint_names == run.joint_names and base["q"].shape == run["q"].shape
    other = RunRecord(
        t=run.t,
        channels={"q_ref": run["q_ref"] * np.array([1.0, 0.5]), "q": run["q"]},
        meta=dict(run.meta),
    )
    changed = decoupled_run(other, "ts", controller="pid")
    np.testing.assert_array_equal(changed["q"][:, 0], base["q"][:, 0])  # q1 untouched
    assert np.abs(changed["q"][:, 1] - base["q"][:, 1]).max() > 1e-3  # q12 follows its own
    with pytest.raises(ValueError, match="does not name its controller"):
        decoupled_run(other, "ts")
    with pytest.raises(ValueError, match="valid: \\('bench', 'ts'\\)"):
        decoupled_run(run, "nope", controller="pid")
