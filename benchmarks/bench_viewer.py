"""Frames the browser actually PAINTS with a new robot pose, against the pose frames pushed.

A :class:`twin.visual.viewer.TwinViewer` replays a coupled ellipse run; headless Chromium (Debian
``chromium``, software WebGL) connects and the replay plays.  Three rates over the same window:

* **pushed** — frames the viewer sent (``server.atomic()`` + ``flush()``), per second;
* **delivered** — WebSocket frames the browser received that carry a pose update of the robot
  (``SetPositionMessage`` of ``/robot/handle``, decoded from Viser's zstd + msgpack wire format);
* **painted (new pose)** — frames the browser painted in which the robot had moved.  An init
  script wraps the page's WebGL context: it counts draw calls and hashes every
  ``uniformMatrix4fv`` upload (the model-view matrices of the drawn objects) between two
  ``requestAnimationFrame`` callbacks.  A frame interval with draw calls is a painted frame; it
  shows a new pose when its matrix hash differs from the previous painted frame's.  The camera
  is still and only the robot moves, so a changed hash is a moved robot.  Also given: all
  painted frames per second (Viser renders on demand, plus a 1 /s heartbeat).

Controls in the same run: the replay **paused** (a new-pose paint rate near 0 shows the counter
does not count repaints of an unchanged pose) and **studio lighting** — Viser's environment map,
shadow-casting lights and a shadow-casting robot
(``TwinViewer(studio_lighting=True, cast_shadow=True)``, ``rehabtwin view --studio-lighting``).

Medians over repeats, per target frame rate.

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--window 4 --repeats 3 --fps 30 60]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import msgspec
import zstandard

from controllers.pid import JointPID
from experiments.cmd_view import CHROMIUM, headless_chromium
from twin.batch import BatchedPlant
from twin.loop import run_closed_loop
from twin.record import RunRecord
from twin.references import EllipseReference
from twin.visual.viewer import TwinViewer

#: Counts painted frames and those whose uploaded matrices changed (see the module docstring).
COUNT_PAINTS = """
(() => {
  const st = (window.__paint = { frames: [], draws: 0, sig: 0 });
  const wrap = (proto) => {
    const um = proto.uniformMatrix4fv;
    proto.uniformMatrix4fv = function (loc, transpose, data, ...rest) {
      let h = st.sig;
      for (let i = 0; i < data.length; i++) h = (Math.imul(h, 31) + Math.round(data[i] * 1e6)) | 0;
      st.sig = h;
      return um.call(this, loc, transpose, data, ...rest);
    };
    for (const name of ["drawElements", "drawArrays", "drawElementsInstanced",
                        "drawArraysInstanced", "drawRangeElements"]) {
      const f = proto[name];
      if (!f) continue;
      proto[name] = function (...a) { st.draws++; return f.apply(this, a); };
    }
  };
  if (window.WebGL2RenderingContext) wrap(WebGL2RenderingContext.prototype);
  if (window.WebGLRenderingContext) wrap(WebGLRenderingContext.prototype);
  let prev = null;
  const tick = (t) => {
    if (st.draws > 0) {
      st.frames.push([t, st.sig !== prev ? 1 : 0]);
      prev = st.sig;
    }
    st.draws = 0;
    st.sig = 0;
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
})();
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


def measure(
    record: RunRecord, fps: float, window: float, *, play: bool = True, studio: bool = False
) -> dict[str, float]:
    """One trial: pushed, delivered, painted and new-pose-painted frames per second."""
    viewer = TwinViewer(
        {"run": record}, fps=fps, studio_lighting=studio, cast_shadow=studio
    ).start()
    received: list[tuple[float, bytes]] = []

    def on_frame(data: bytes | str) -> None:
        if isinstance(data, bytes):
            received.append((time.perf_counter(), data))

    try:
        with headless_chromium(1000, 700) as ctx:
            page = ctx.new_page()
            page.add_init_script(COUNT_PAINTS)
            page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            if play:
                viewer.toggle_play()
            page.wait_for_timeout(3000)  # settle: meshes, the camera fit, first plots
            t_start = page.evaluate("performance.now()")
            pushed0, wall0 = viewer.frames_pushed, time.perf_counter()
            while time.perf_counter() - wall0 < window:
                page.wait_for_timeout(20)  # Playwright dispatches frame events while waiting
            t_end = page.evaluate("performance.now()")
            pushed1, wall1 = viewer.frames_pushed, time.perf_counter()
            frames: list[list[float]] = page.evaluate("window.__paint.frames")
    finally:
        viewer.close()
    span = (t_end - t_start) / 1000.0
    inside = [f for f in frames if t_start <= f[0] < t_end]
    pose = [t for t, payload in received if wall0 <= t < wall1 and carries_pose(payload)]
    return {
        "pushed": (pushed1 - pushed0) / (wall1 - wall0),
        "delivered": len(pose) / (wall1 - wall0),
        "painted": len(inside) / span,
        "new_pose": sum(f[1] for f in inside) / span,
    }


def _median(trials: list[dict[str, float]], key: str) -> float:
    return statistics.median(t[key] for t in trials)


def _line(name: str, trials: list[dict[str, float]]) -> str:
    p, d, a, n = (_median(trials, k) for k in ("pushed", "delivered", "painted", "new_pose"))
    per = ", ".join(f"{t['new_pose']:.1f}" for t in trials)
    ratio = n / p if p > 0 else float("nan")
    return (
        f"  {name:28s} pushed {p:6.2f}/s  delivered {d:6.2f}/s  painted {a:6.2f}/s  "
        f"painted with a new pose {n:6.2f}/s  (new-pose paints / pushes = {ratio:.3f}; "
        f"per trial: {per})"
    )


def main() -> None:
    """Print medians per target frame rate and variant."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--window", type=float, default=4.0, help="measuring window, s (4)")
    ap.add_argument("--repeats", type=int, default=3, help="trials per variant (3)")
    ap.add_argument("--fps", type=float, nargs="+", default=[30.0, 60.0], help="targets, /s")
    ap.add_argument("--no-controls", action="store_true", help="skip the control variants")
    args = ap.parse_args()
    if not Path(CHROMIUM).exists():
        print("bench_viewer: skipped, Debian chromium is not installed (apt-get install chromium)")
        return
    plant = BatchedPlant.from_scene("coupled", textures=True)
    record = run_closed_loop(plant, JointPID(Ts=0.05), EllipseReference(), duration=8.0, Ts=0.05)
    print(
        f"bench_viewer: window {args.window} s, {args.repeats} repeats, headless chromium "
        "(software WebGL), 1000x700"
    )
    results: dict[str, Any] = {}
    for fps in args.fps:
        print(f"target {fps:g} frames/s:")
        variants = [("viewer (replay playing)", {})]
        if not args.no_controls:
            variants += [
                ("control: replay paused", {"play": False}),
                ("control: studio lighting", {"studio": True}),
            ]
        for name, kw in variants:
            trials = [measure(record, fps, args.window, **kw) for _ in range(args.repeats)]
            results[(fps, name)] = trials
            print(_line(name, trials), flush=True)


if __name__ == "__main__":
    main()
