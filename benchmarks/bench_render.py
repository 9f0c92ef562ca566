"""Video frames/s of ``render_run`` against the renderer's raw frames/s, in the same run.

Baseline (raw): MuJoCo's own pipeline on the same kind of offscreen context, same size and same
camera (the video's automatic framing), for a fixed pose — ``mjv_updateScene`` + ``mjr_render`` +
``mjr_readPixels``, nothing else.
Measured (video): :func:`twin.visual.render.render_run` writing an MP4 of a coupled ellipse run,
with
posing (loop closed per frame), the reference path and the trail drawn, the time label and the
ffmpeg encoding; steady rate between the first and last frame, and overall rate of the whole call
(GL context, path precomputation, ffmpeg start and final flush included).  Medians over repeats,
raw and video back to back in each (the machine's load drifts); ratio = video / raw (aim >= 0.9).

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/bench_render.py [--width 640 --height 480]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.pid import JointPID
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference
from twin.visual.render import OffscreenRenderer, RecordTrack, VideoOptions, frame_paths, render_run


def raw_fps(plant: MujocoPlant, record, width: int, height: int, frames: int) -> float:
    """Frames/s of update + render + read-back alone (fixed pose, the video's camera)."""
    track = RecordTrack(record, plant)
    lookat, distance = frame_paths(plant.model, track)
    track.pose(track.t0)
    with OffscreenRenderer(plant.model, width, height) as r:
        r.set_camera(None, lookat=lookat, distance=distance)
        r.update(plant.data)
        r.render()  # warm-up (shader compilation, texture upload)
        out = np.empty((height, width, 3), np.uint8)
        t0 = time.perf_counter()
        for _ in range(frames):
            r.update(plant.data)
            r.render(out=out)
        return frames / (time.perf_counter() - t0)


def video_fps(record, width: int, height: int, frames: int, out: Path) -> tuple[float, float]:
    """(steady frames/s, overall frames/s) of render_run to an MP4.

    Steady: between the first and the last frame handed to the encoder; overall: the whole call,
    including GL context creation, path precomputation, ffmpeg start-up and its final flush.
    """
    fps = 30.0
    opts = VideoOptions(width=width, height=height, fps=fps, end=(frames - 1) / fps)
    stamps: list[float] = []
    res = render_run(
        record,
        out,
        options=opts,
        progress=False,
        on_frame=lambda k, f: stamps.append(time.perf_counter()),
    )
    assert res.frames == frames, res.frames
    return (len(stamps) - 1) / (stamps[-1] - stamps[0]), res.frames / res.wall_s


def main() -> None:
    """Print medians and the ratio."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--frames", type=int, default=45)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    plant = MujocoPlant.from_scene("coupled")
    record = run_closed_loop(plant, JointPID(Ts=0.05), EllipseReference(), duration=4.0, Ts=0.05)
    raw, video, overall = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):  # back to back, so load changes hit both alike
            raw.append(raw_fps(plant, record, args.width, args.height, args.frames))
            v, o = video_fps(record, args.width, args.height, args.frames, Path(tmp) / f"{i}.mp4")
            video.append(v)
            overall.append(o)
    r, v, o = (statistics.median(x) for x in (raw, video, overall))
    paired = statistics.median(vi / ri for vi, ri in zip(video, raw, strict=True))
    print(f"bench_render: {args.width}x{args.height}, {args.frames} frames, {args.repeats} repeats")
    print(f"  raw renderer (update+render+readback)  : median {r:6.2f} frames/s  {_fmt(raw)}")
    print(
        f"  render_run MP4, steady (pose+overlays+encode): median {v:6.2f} frames/s  {_fmt(video)}"
    )
    print(
        f"  render_run MP4, overall incl. set-up/flush  : median {o:6.2f} frames/s  {_fmt(overall)}"
    )
    print(f"  ratio video / raw = {v / r:.3f} steady, {o / r:.3f} overall")
    print(f"  median of per-repeat ratios (raw and video back to back) = {paired:.3f} steady")


def _fmt(xs: list[float]) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in xs) + "]"


if __name__ == "__main__":
    main()
