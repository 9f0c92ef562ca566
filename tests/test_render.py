"""Offscreen video of a recorded run: frame count, robot visible, presets, key, read-out, paths,
ghost, reflections, determinism, errors."""

from __future__ import annotations

import itertools

import imageio.v3 as iio
import numpy as np
import pytest

from controllers.pid import JointPID
from experiments.running import run_spec
from twin.batch import BatchedPlant
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import run_closed_loop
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
    plant = BatchedPlant.from_scene("coupled", textures=True)
    return run_closed_loop(
        plant, JointPID(Ts=TS), EllipseReference(), duration=1.0, Ts=TS, single=True
    )


@pytest.fixture(scope="module")
def gl_ok() -> None:
    plant = BatchedPlant.from_scene("coupled", textures=True)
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
    opts = VideoOptions(width=W, height=H, fps=10, camera="top", label=False, key=False)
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
    plant = BatchedPlant.from_scene("coupled", textures=True)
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
    opts = VideoOptions(width=W, height=H, fps=10, speed=2.0, camera="top", label=False, key=False)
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
        key=False,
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
    plant = BatchedPlant.from_scene("bench", textures=True)
    with pytest.raises(ValueError, match="do not match"):
        RecordTrack(run, plant)
    assert not (tmp_path / "x.mp4").exists()


def _robot_geoms(plant: BatchedPlant) -> list[int]:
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
            "--quality", "high", "--no-key",
            "--fps", "5", "--camera", "top", "--still", str(still), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert iio.imread(out, index=None).shape[:3] == (5, 48, 64)  # 0.95 s at 5 fps
    assert iio.imread(still).shape == (48, 64, 3)
    assert main(["render", str(tmp_path / "missing.npz"), "--quiet"]) == 2
    assert rec_path.exists()


@pytest.fixture(scope="module")
def run_article_ts() -> RunRecord:
    """A coupled run at the article's assumed Ts (the TS model's and the shipped tunings')."""
    plant = BatchedPlant.from_scene("coupled", textures=True)
    Ts = ARTICLE_TS_ASSUMED_S
    return run_closed_loop(
        plant, JointPID(Ts=Ts), EllipseReference(), duration=1.0, Ts=Ts, single=True
    )


def test_decoupled_ghost_is_joint_by_joint(run_article_ts):
    """Each joint of the decoupled prediction depends on its own reference only."""
    from experiments.cmd_render import decoupled_run

    run = run_article_ts
    base = decoupled_run(run, "ts", controller="pid")
    assert base.joint_names == run.joint_names and base["q"].shape == run["q"].shape
    assert base.Ts == run.Ts == ARTICLE_TS_ASSUMED_S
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
    # the bench ghost too runs at the record's own period, each joint on its own bench
    bench = decoupled_run(run, "bench", controller="pid")
    assert bench.Ts == ARTICLE_TS_ASSUMED_S and bench["q"].shape == run["q"].shape
    assert np.all(np.isfinite(bench["q"]))


def test_decoupled_ghost_at_another_ts_is_refused_in_one_line(run):
    """A 0.05 s record: the TS model holds at its own period only; refused, not stepped."""
    from experiments.cmd_render import decoupled_run
    from experiments.registry import RegistryError
    from identification.ts_model import TSModelError

    assert run.Ts == 0.05
    want = rf"identified at Ts = {ARTICLE_TS_ASSUMED_S:g} s.*Ts = 0\.05 s"
    with pytest.raises(TSModelError, match=want) as info:
        decoupled_run(run, "ts", controller="pdc-article")
    assert "\n" not in str(info.value) and "decoupled ts run" in str(info.value)
    with pytest.raises(RegistryError, match=rf"tuned at Ts = {ARTICLE_TS_ASSUMED_S:g} s") as info:
        decoupled_run(run, "bench", controller="pid")
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------------------------------
# presets, key, read-out, paths, ghost, reflections


def _frames(run, options, ghost=None, tmp=None) -> list[np.ndarray]:
    import tempfile
    from pathlib import Path

    out: list[np.ndarray] = []
    with tempfile.TemporaryDirectory() as d:
        render_run(
            run,
            Path(tmp or d) / "v.gif",
            ghost=ghost,
            options=options,
            progress=False,
            on_frame=lambda k, f: out.append(f.copy()),
        )
    return out


def _near(img: np.ndarray, rgb, tol: int = 40) -> np.ndarray:
    """Pixels within ``tol`` (each channel, 0-255) of ``rgb`` in [0, 1]."""
    target = np.round(255 * np.asarray(rgb[:3], float))
    return np.all(np.abs(img.astype(int) - target) <= tol, axis=-1)


def _delayed(run: RunRecord, delay_s: float) -> RunRecord:
    q = run["q"]
    shift = round(delay_s / TS)
    q = np.vstack([np.repeat(q[:1], shift, axis=0), q[:-shift]])
    return RunRecord(t=run.t, channels={"q": q, "q_ref": run["q_ref"]}, meta=dict(run.meta))


def test_quality_presets_reach_mujoco_and_differ(run, gl_ok):
    from twin.visual.render import QUALITY_PRESETS

    assert QUALITY_PRESETS["fast"].shadowsize == 1024 and QUALITY_PRESETS["fast"].msaa == 0
    assert not QUALITY_PRESETS["fast"].reflection
    assert QUALITY_PRESETS["high"].shadowsize == 4096 and QUALITY_PRESETS["high"].msaa == 4
    plant = BatchedPlant.from_scene("coupled", textures=True)
    before = (plant.model.vis.quality.shadowsize, plant.model.vis.quality.offsamples)
    # MuJoCo's own context reports the shadow map and sample count it was made with
    with OffscreenRenderer(plant.model, 32, 32, shadowsize=1024, msaa=0) as r:
        assert (r._ctx.shadowSize, r._ctx.offSamples) == (1024, 0)
    with OffscreenRenderer(plant.model, 32, 32, shadowsize=4096, msaa=4) as r:
        assert (r._ctx.shadowSize, r._ctx.offSamples) == (4096, 4)
    assert (plant.model.vis.quality.shadowsize, plant.model.vis.quality.offsamples) == before
    frames = {}
    for q in ("fast", "high"):
        opts = VideoOptions(width=W, height=H, fps=10, end=0.0, quality=q, key=False, label=False)
        (frames[q],) = _frames(run, opts)
        assert frames[q].std() > 10  # a picture, not a blank frame
    diff = np.abs(frames["fast"].astype(int) - frames["high"].astype(int)).max(axis=2)
    assert (diff > 20).mean() > 0.01  # anti-aliased edges, reflection, finer shadow
    with pytest.raises(ValueError, match=r"valid: \('fast', 'high'\)"):
        VideoOptions(quality="ultra").validate()


def test_key_and_readout_in_the_corners(run, gl_ok):
    from twin.visual.render import GHOST_RGBA, REFERENCE_RGBA, TRAIL_RGBA, VIOLATION_RGBA

    rec = RunRecord(t=run.t, channels=dict(run.channels), meta=dict(run.meta))
    rec.meta["safety"] = {"violations": [{"name": "q12 speed", "first_time_s": 0.5}]}
    w, h = 320, 240
    opts = VideoOptions(width=w, height=h, fps=4, camera="top")
    frames = _frames(rec, opts, ghost=_delayed(run, 0.3))  # t = 0, 0.25, 0.5, 0.75
    bare = _frames(
        rec, VideoOptions(width=w, height=h, fps=4, camera="top", key=False, label=False)
    )
    key = (slice(0, h // 3), slice(w // 2, w))  # top-right corner
    readout = (slice(0, h // 3), slice(0, w // 2))  # top-left corner
    last = frames[-1]
    for rgba in (REFERENCE_RGBA, TRAIL_RGBA, GHOST_RGBA, VIOLATION_RGBA):
        assert _near(last[key], rgba, 30).sum() >= 10, rgba  # a swatch of every colour
    for f in frames:  # white text on a dark panel in the read-out corner, every frame
        assert _near(f[readout], (1, 1, 1), 40).sum() > 30
    # the panels darken their corners compared with the bare scene
    for corner in ((slice(5, 12), slice(5, 40)), (slice(5, 12), slice(w - 40, w - 5))):
        assert np.median(last[corner]) < 0.6 * np.median(bare[-1][corner])
    # the violation is reported in red from its first time on, not before
    red = [_near(f[readout], VIOLATION_RGBA, 45).sum() for f in frames]
    assert red[0] == 0 and red[1] == 0 and red[2] > 20 and red[3] > 20, red


def test_readout_errors_match_forward_kinematics(run):
    from twin.kinematics import forward
    from twin.visual.render import _Readout

    readout = _Readout(RecordTrack(run, BatchedPlant.from_scene("coupled", textures=True)))
    for k in (3, 11, 19):
        t = float(run.t[k])
        e = readout.joint_error(t)
        np.testing.assert_allclose(e, run["q_ref"][k] - run["q"][k], atol=1e-12)
        # handle error from the article's forward kinematics, not from the record's channels
        xy, xy_ref = forward(*run["q"][k]), forward(*run["q_ref"][k])
        assert readout.handle_error(t) == pytest.approx(np.linalg.norm(xy - xy_ref), abs=2e-4)


def test_violations_are_read_tolerantly():
    from twin.visual.render import record_violations

    t = np.arange(3) * TS
    rec = RunRecord(t=t, channels={"q": np.zeros((3, 2))}, meta={"joint_names": ["q1", "q12"]})
    assert record_violations(rec) == ([], False)
    rec.meta["safety"] = {"violations": []}
    assert record_violations(rec) == ([], True)
    rec.meta["safety"] = {
        "violations": [
            {"name": "b", "first_time_s": 2.0, "max": 3},
            {"name": "a", "first_time_s": 1.0},
            {"name": "no time"},
            {"first_time_s": 0.1},
            "junk",
        ]
    }
    got, has = record_violations(rec)
    assert has and [(v.name, v.first_time_s) for v in got] == [("a", 1.0), ("b", 2.0)]


def test_paths_drawn_where_mujoco_draws_them_and_never_hidden(run, gl_ok):
    """The 2-D paths lie on MuJoCo's own 3-D rendering of the same lifted points, in view."""
    from PIL import Image, ImageDraw

    from twin.visual.overlay import draw_polyline
    from twin.visual.render import robot_top, video_camera

    w, h = 240, 180
    plant = BatchedPlant.from_scene("coupled", textures=True)
    track = RecordTrack(run, plant)
    top = robot_top(plant)
    # the grip is the highest part: handle site z + 0.05 (offset) + 0.04 (half length) + 0.018
    handle_z = plant.data.site_xpos[mujoco_site(plant, "handle")][2]
    assert top == pytest.approx(handle_z + 0.108, abs=1e-9)
    lifted = track.reference.copy()
    lifted[:, 2] = top + 0.003
    opts = VideoOptions(width=w, height=h)
    cam = video_camera(opts, [track], top + 0.003)
    track.pose(0.5)
    with OffscreenRenderer(plant.model, w, h, shadowsize=1024, msaa=0) as r:
        r.set_camera(None, azimuth=cam.azimuth, elevation=cam.elevation,
                     distance=cam.distance, lookat=cam.lookat)  # fmt: skip
        r.set_flags(shadow=False, reflection=False)
        r.update(plant.data)
        r.add_polyline(lifted, (0.0, 0.3, 0.0, 1.0), 1.0)  # MuJoCo draws the same points
        mj = r.render()
        r.update(plant.data)
        xy = r.project(lifted)
        plain = r.render()
    assert np.all((xy > 0) & (xy < [w, h]))  # the whole path is in the frame
    mask = np.abs(mj.astype(int) - plain.astype(int)).max(axis=2) > 30  # MuJoCo's line pixels
    ys, xs = np.nonzero(mask)
    assert len(xs) > 15  # a 1 s arc of the ellipse
    # every MuJoCo line pixel is within 1.5 px of the projected polyline's points/segments
    dense = np.concatenate([np.linspace(a, b, 8) for a, b in itertools.pairwise(xy)])
    dist = np.min(
        np.hypot(xs[:, None] - dense[None, :, 0] - 0.5, ys[:, None] - dense[None, :, 1] - 0.5),
        axis=1,
    )
    assert np.quantile(dist, 0.95) < 1.5, np.quantile(dist, 0.95)
    # drawn in 2-D after the scene, nothing covers it: every sampled point has the path colour
    img = Image.fromarray(plain)
    draw_polyline(ImageDraw.Draw(img), xy, (0.0, 0.9, 0.0, 1.0), 2)
    arr = np.asarray(img)
    pix = np.clip(np.round(xy).astype(int), 0, [w - 1, h - 1])
    hit = [
        _near(arr[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2], (0, 0.9, 0), 5).any()
        for x, y in pix
    ]
    assert all(hit)


def mujoco_site(plant, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_SITE, name)


def _components(mask: np.ndarray, min_px: int = 4) -> int:
    from scipy import ndimage

    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    sizes = ndimage.sum(mask, lab, range(1, n + 1))
    return int(np.sum(np.asarray(sizes) >= min_px))


def test_top_camera_shows_the_path_once_even_with_reflection(run, gl_ok):
    w, h = 240, 180
    green = (0.15, 0.85, 0.25, 1.0)
    opts = VideoOptions(width=w, height=h, fps=1, end=0.0, camera="top", quality="high",
                        trail=False, key=False, label=False, reference_rgba=green)  # fmt: skip
    (frame,) = _frames(run, opts)
    assert _components(_near(frame, green, 40)) == 1
    # the check can see a doubled path: MuJoCo's own line geoms are reflected by the floor
    plant = BatchedPlant.from_scene("coupled", textures=True)
    track = RecordTrack(run, plant)
    track.pose(0.0)
    with OffscreenRenderer(plant.model, w, h, shadowsize=4096, msaa=4) as r:
        r.set_camera("top")
        r.set_flags(shadow=True, reflection=True)
        r.update(plant.data)
        plain = r.render()
        lifted = track.reference.copy()
        lifted[:, 2] += 0.11
        r.add_polyline(lifted, (0.05, 0.28, 0.08, 1.0), 2.0)
        doubled = r.render()
    assert _components(np.abs(doubled.astype(int) - plain.astype(int)).max(axis=2) > 10) >= 2


def test_ghost_clearly_visible_and_frames_deterministic(run, gl_ok):
    from twin.visual.render import GHOST_RGBA

    w, h = 200, 150
    opts = VideoOptions(width=w, height=h, fps=2, camera="top", key=False, label=False)
    # another path: q12 turned by 0.25 rad
    q = run["q"] + np.array([0.0, 0.25])
    ghost = RunRecord(t=run.t, channels={"q": q}, meta=dict(run.meta))
    a = _frames(run, opts, ghost=ghost)
    b = _frames(run, opts, ghost=ghost)
    assert len(a) == len(b) == 2
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa, fb)  # same input, same pixels
    plain = _frames(run, opts)
    last, base = a[-1].astype(int), plain[-1].astype(int)
    # the ghost robot: where it is drawn, pixels turn towards its violet (red and blue up
    # against green) compared with the frame without it, over a visible share of the frame
    d = last - base
    violet = (d[..., 0] - d[..., 1] > 30) & (d[..., 2] - d[..., 1] > 15)
    assert violet.mean() > 0.02, violet.mean()
    # its trail in its exact colour
    assert _near(a[-1], GHOST_RGBA, 12).sum() > 10


def test_side_by_side_ghost_halves(run, gl_ok):
    from twin.visual.render import GHOST_RGBA, TRAIL_RGBA

    w, h = 240, 100
    q = run["q"] + np.array([0.0, 0.25])
    ghost = RunRecord(t=run.t, channels={"q": q}, meta=dict(run.meta))
    opts = VideoOptions(width=w, height=h, fps=2, ghost_layout="side", key=False, label=False)
    frame = _frames(run, opts, ghost=ghost)[-1]  # t = 0.5 s
    left, right = frame[:, : w // 2], frame[:, w // 2 :]
    # the run's trail on the left only, the ghost's trail on the right only (exact colours)
    assert _near(left, TRAIL_RGBA, 12).sum() > 5 and _near(right, TRAIL_RGBA, 12).sum() == 0
    assert _near(right, GHOST_RGBA, 12).sum() > 5 and _near(left, GHOST_RGBA, 12).sum() == 0
    # both halves show a robot: the same camera, two poses, so the halves differ
    assert np.abs(left.astype(int) - right.astype(int)).max(axis=2).mean() > 2
    with pytest.raises(ValueError, match=r"valid: \('overlay', 'side'\)"):
        VideoOptions(ghost_layout="beside").validate()


def test_fitted_camera_keeps_robot_and_paths_clear_of_the_panels(run, gl_ok):
    from twin.visual.overlay import panel_rect
    from twin.visual.render import _fit_points, _key_entries, frame_camera, robot_top

    w, h = 320, 240
    plant = BatchedPlant.from_scene("coupled", textures=True)
    track = RecordTrack(run, plant)
    opts = VideoOptions(width=w, height=h)
    cam = frame_camera(opts, track)
    key_bottom = panel_rect(_key_entries(opts, track, False, False), (h, w), "top-right")[3]
    assert key_bottom > 0.1 * h  # there is a band to keep clear
    pts, _ = _fit_points([track], robot_top(plant) + 0.003)
    with OffscreenRenderer(plant.model, w, h) as r:
        r.set_camera(None, azimuth=cam.azimuth, elevation=cam.elevation,
                     distance=cam.distance, lookat=cam.lookat)  # fmt: skip
        r.update(plant.data)
        xy = r.project(pts)  # checked against MuJoCo's own drawing above
    assert np.all(np.isfinite(xy))
    assert xy[:, 0].min() >= 0.05 * w - 0.5 and xy[:, 0].max() <= 0.95 * w + 0.5
    assert xy[:, 1].max() <= 0.95 * h + 0.5
    assert xy[:, 1].min() >= key_bottom - 0.5  # below the key and the read-out
    # and it is the closest such camera: the content touches a bound (within 1 %)
    slack = min(xy[:, 0].min() - 0.05 * w, 0.95 * w - xy[:, 0].max(), 0.95 * h - xy[:, 1].max())
    assert slack < 0.01 * w or abs(xy[:, 1].min() - key_bottom) < 0.03 * h


def test_decoupled_ghost_of_a_run_spec_record_finds_its_controller():
    """A record of a RunSpec run names its controller in meta['spec']: the ghost needs no flag,
    and it is the same ghost as with the name given explicitly."""
    from experiments.cmd_render import decoupled_run, run_controller_name
    from experiments.spec import RunSpec

    record = run_spec(RunSpec(plant="coupled", controller="pdc-article", duration=0.4)).record
    assert run_controller_name(record) == "pdc-article"
    ghost = decoupled_run(record, "ts")
    explicit = decoupled_run(record, "ts", controller="pdc-article")
    np.testing.assert_array_equal(ghost["q_meas"], explicit["q_meas"])
    assert ghost.joint_names == ("q1", "q12")
