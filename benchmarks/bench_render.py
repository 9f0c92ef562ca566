"""Video frames/s per quality preset, against MuJoCo's raw renderer at the same settings.

For each preset of :data:`twin.visual.offscreen.QUALITY_PRESETS` (``fast``: shadow map 1024, no
MSAA, no reflection; ``high``: the model's own 4096 shadow map and 4x MSAA, with the floor
reflection — the heaviest settings the model asks for) and for ``fast`` without
shadows (``--no-shadow``):

* raw: MuJoCo's own pipeline on an offscreen context of the same size, with the preset's shadow
  map, MSAA and scene flags and the video's camera, for a fixed pose: ``mjv_updateScene`` +
  ``mjr_render`` + ``mjr_readPixels``, nothing else;
* video: :func:`twin.visual.render.render_run` writing an MP4 of a coupled ellipse run with that
  preset: posing (loop closed per frame), the paths, key and read-out drawn, ffmpeg encoding;
  steady rate between the first and last frame, and overall rate of the whole call (GL context,
  path precomputation, ffmpeg start and final flush included).

Medians over repeats, every variant once per repeat, back to back (the machine's load drifts);
also CPU milliseconds a frame (process time of every thread, plus the ffmpeg process for the
video), which other jobs on a shared machine disturb far less than wall-clock rates.
Printed ratios: video / raw at the same settings (the cost of what the video adds), and fast /
high for the raw renderer and for the video (what the preset saves), plus the wall time a 12 s,
30 frames/s video takes (set-up and flush, measured as the whole call less its steady frames,
plus 360 frame intervals at the steady rate).

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/bench_render.py [--width 640 --height 480]``
(about 30 s on an idle 2-core software-rendered machine, minutes when it is loaded).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.pid import JointPID
from twin.batch import BatchedPlant
from twin.loop import run_closed_loop
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.visual.offscreen import OffscreenRenderer
from twin.visual.render import RecordTrack, VideoOptions, frame_camera, render_run

PRESETS: tuple[str, ...] = ("fast", "high", "fast --no-shadow")


def _options(preset: str, **kw: object) -> VideoOptions:
    """Video options of a benchmarked variant: a preset, optionally without shadows."""
    name, _, flag = preset.partition(" ")
    return VideoOptions(quality=name, shadow=False if flag == "--no-shadow" else None, **kw)


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def raw_fps(
    plant: BatchedPlant, record: RunRecord, preset: str, width: int, height: int, frames: int
) -> tuple[float, float]:
    """(frames/s, CPU ms a frame) of update + render + read-back alone (fixed pose, the video's
    camera, preset); CPU time of this process, every thread (llvmpipe's included)."""
    opts = _options(preset, width=width, height=height)
    q = opts.render_quality()
    track = RecordTrack(record, plant)
    cam = frame_camera(opts, track)
    track.pose(track.t0)
    with OffscreenRenderer(
        plant.model, width, height, shadowsize=max(q.shadowsize, 1), msaa=q.msaa
    ) as r:
        r.set_camera(
            cam.name,
            azimuth=cam.azimuth,
            elevation=cam.elevation,
            distance=cam.distance,
            lookat=cam.lookat,
        )
        r.set_flags(shadow=q.shadowsize > 0, reflection=q.reflection)
        r.update(plant.data)
        r.render()  # warm-up (shader compilation, texture upload)
        out = np.empty((height, width, 3), np.uint8)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(frames):
            r.update(plant.data)
            r.render(out=out)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return frames / wall, 1e3 * cpu / frames


def video_fps(
    record: RunRecord, preset: str, width: int, height: int, frames: int, out: Path
) -> tuple[float, float, float]:
    """(steady frames/s, overall frames/s, steady CPU ms a frame) of render_run to an MP4.

    Steady: between the first and the last frame handed to the encoder; overall: the whole call,
    including GL context creation, path precomputation, ffmpeg start-up and its final flush.
    CPU: this process's time between the first and last frame plus the ffmpeg process's whole
    time shared over the frames (the encoder's share).
    """
    fps = 30.0
    opts = _options(preset, width=width, height=height, fps=fps, end=(frames - 1) / fps)
    stamps: list[tuple[float, float]] = []
    child0 = _children_cpu()
    res = render_run(
        record,
        out,
        options=opts,
        progress=False,
        on_frame=lambda k, f: stamps.append((time.perf_counter(), time.process_time())),
    )
    if res.frames != frames:
        raise RuntimeError(f"render_run wrote {res.frames} frames, expected {frames}")
    n = len(stamps) - 1
    cpu = (stamps[-1][1] - stamps[0][1]) / n + (_children_cpu() - child0) / frames
    return n / (stamps[-1][0] - stamps[0][0]), res.frames / res.wall_s, 1e3 * cpu


def main() -> None:
    """Print medians and ratios."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    plant = BatchedPlant.from_scene("coupled", textures=True)
    record = run_closed_loop(plant, JointPID(Ts=0.05), EllipseReference(), duration=4.0, Ts=0.05)
    raw: dict[str, list[float]] = {p: [] for p in PRESETS}
    raw_cpu: dict[str, list[float]] = {p: [] for p in PRESETS}
    video_cpu: dict[str, list[float]] = {p: [] for p in PRESETS}
    steady: dict[str, list[float]] = {p: [] for p in PRESETS}
    overall: dict[str, list[float]] = {p: [] for p in PRESETS}
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):  # back to back, so load changes hit every variant alike
            for p in PRESETS:
                f, c = raw_fps(plant, record, p, args.width, args.height, args.frames)
                raw[p].append(f)
                raw_cpu[p].append(c)
                s, o, vc = video_fps(
                    record, p, args.width, args.height, args.frames, Path(tmp) / f"v{i}.mp4"
                )
                steady[p].append(s)
                overall[p].append(o)
                video_cpu[p].append(vc)
    med = statistics.median
    print(
        f"bench_render: {args.width}x{args.height}, {args.frames} frames, {args.repeats} repeats "
        f"({time.perf_counter() - t_start:.0f} s)"
    )
    print(f"{'variant':<17} {'settings':<38} {'raw':>6} {'video':>6} {'overall':>7}  video/raw")
    for p in PRESETS:
        q = _options(p).render_quality()
        settings = (
            f"shadow {q.shadowsize or 'off'}, MSAA {q.msaa or 'off'}, "
            f"reflection {'on' if q.reflection else 'off'}"
        )
        paired = med(s / r for s, r in zip(steady[p], raw[p], strict=True))
        print(
            f"{p:<17} {settings:<38} {med(raw[p]):6.2f} {med(steady[p]):6.2f} "
            f"{med(overall[p]):7.2f}  {paired:.3f} steady, "
            f"{med(o / r for o, r in zip(overall[p], raw[p], strict=True)):.3f} overall"
        )
    print("  (frames/s, medians; video/raw: medians of per-repeat ratios at the same settings)")
    for fast in ("fast", "fast --no-shadow"):
        for name, xs in (("raw", raw), ("video steady", steady), ("video overall", overall)):
            ratio = med(f / h for f, h in zip(xs[fast], xs["high"], strict=True))
            print(f"  {fast} / high (heavy settings), {name:<13}: {ratio:.2f}x")
    print("  CPU ms a frame (load-independent; video: this process + the ffmpeg encoder):")
    for p in PRESETS:
        print(f"    {p:<17} raw {med(raw_cpu[p]):6.1f}   video {med(video_cpu[p]):6.1f}")
    for fast in ("fast", "fast --no-shadow"):
        rr = med(h / f for f, h in zip(raw_cpu[fast], raw_cpu["high"], strict=True))
        vv = med(h / f for f, h in zip(video_cpu[fast], video_cpu["high"], strict=True))
        print(f"  CPU, high / {fast}: raw {rr:.2f}x, video {vv:.2f}x")
    n = args.frames
    for p in PRESETS:
        # set-up and flush: the whole call's time less the steady frames' time
        setup = med(n / o - (n - 1) / s for o, s in zip(overall[p], steady[p], strict=True))
        est = setup + 360 / med(steady[p])
        print(f"  a 12 s, 30 frames/s video (361 frames), {p}: ~{est:.0f} s (set-up {setup:.1f} s)")
    for p in PRESETS:
        print(f"  per-repeat frames/s, {p}: raw {_fmt(raw[p])}, video {_fmt(steady[p])}")


def _fmt(xs: list[float]) -> str:
    return "[" + ", ".join(f"{x:.1f}" for x in xs) + "]"


if __name__ == "__main__":
    main()
