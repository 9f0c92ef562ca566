"""Pose frames/s delivered to a connected headless browser, against the frames/s pushed.

A :class:`twin.visual.viewer.TwinViewer` replays a coupled ellipse run; headless Chromium (Debian
``chromium``, software WebGL) connects and the replay plays.  Playwright hands every WebSocket
frame the browser received to Python (stamped on arrival, dispatched every 20 ms), where it is
decoded (zstd + msgpack, Viser's wire format) to keep those carrying a pose update of the robot
(``SetPositionMessage`` of ``/robot/handle``).

Measured: pose frames received by the browser per second, over a window.  Baseline in the same
run: the frames the viewer pushed (``server.atomic()`` + ``flush()``) per second over the same
window.  Also printed: the browser's own repaint rate (``requestAnimationFrame``) — a property of
its software WebGL, not of the viewer.  Medians over repeats, per target frame rate.

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--window 4 --repeats 3 --fps 30 60]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import msgspec
import zstandard

from controllers.pid import JointPID
from experiments.cmd_view import CHROMIUM, headless_chromium
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference
from twin.visual.viewer import TwinViewer

COUNT_REPAINTS = """
window.__raf = [];
const tick = (t) => { window.__raf.push(t); requestAnimationFrame(tick); };
requestAnimationFrame(tick);
"""


def carries_pose(payload: bytes, node: str = "/robot/handle") -> bool:
    """Whether one Viser WebSocket payload holds a position update of scene node ``node``."""
    n = int.from_bytes(payload[:8], "little")
    c = int.from_bytes(payload[8:16], "little")
    inner = msgspec.msgpack.decode(
        zstandard.ZstdDecompressor().decompress(payload[16 : 16 + c], max_output_size=n)
    )
    return any(
        m.get("type") == "SetPositionMessage" and m.get("name") == node for m in inner["messages"]
    )


def measure(record, fps: float, window: float) -> dict[str, float]:
    """One trial: returns delivered, pushed and browser repaint rates (frames/s)."""
    viewer = TwinViewer({"run": record}, fps=fps).start()
    received: list[tuple[float, bytes]] = []

    def on_frame(data: bytes | str) -> None:
        if isinstance(data, bytes):
            received.append((time.perf_counter(), data))

    try:
        with headless_chromium(1000, 700) as ctx:
            page = ctx.new_page()
            page.add_init_script(COUNT_REPAINTS)
            page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            viewer.toggle_play()
            page.wait_for_timeout(2000)  # settle (initial scene, first plots)
            t_start = page.evaluate("performance.now()")
            pushed0, wall0 = viewer.frames_pushed, time.perf_counter()
            while time.perf_counter() - wall0 < window:
                page.wait_for_timeout(20)  # Playwright dispatches frame events while waiting
            t_end = page.evaluate("performance.now()")
            pushed1, wall1 = viewer.frames_pushed, time.perf_counter()
            raf = page.evaluate("window.__raf")
    finally:
        viewer.close()
    pose = [t for t, payload in received if wall0 <= t < wall1 and carries_pose(payload)]
    return {
        "delivered": len(pose) / (wall1 - wall0),
        "pushed": (pushed1 - pushed0) / (wall1 - wall0),
        "repaint": sum(t_start <= r < t_end for r in raf) / ((t_end - t_start) / 1000.0),
    }


def main() -> None:
    """Print medians and ratios per target frame rate."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--window", type=float, default=4.0, help="measuring window, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fps", type=float, nargs="+", default=[30.0, 60.0])
    args = ap.parse_args()
    if not Path(CHROMIUM).exists():
        print("bench_viewer: skipped, Debian chromium is not installed (apt-get install chromium)")
        return
    plant = MujocoPlant.from_scene("coupled")
    record = run_closed_loop(plant, JointPID(Ts=0.05), EllipseReference(), duration=8.0, Ts=0.05)
    print(f"bench_viewer: window {args.window} s, {args.repeats} repeats, headless chromium")
    for fps in args.fps:
        trials = [measure(record, fps, args.window) for _ in range(args.repeats)]
        d, p, r = (
            statistics.median(t[k] for t in trials) for k in ("delivered", "pushed", "repaint")
        )
        per_trial = ", ".join(f"{t['delivered']:.1f}" for t in trials)
        print(
            f"  target {fps:5.1f}/s: pushed median {p:6.2f}/s, delivered to browser median "
            f"{d:6.2f}/s, ratio delivered/pushed = {d / p:.3f}; browser repaint {r:5.1f}/s  "
            f"(delivered per trial: {per_trial})"
        )


if __name__ == "__main__":
    main()
