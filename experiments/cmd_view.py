"""``rehabtwin view [RUN ...]``: the Viser web viewer of the twin.

Replays saved runs (``.npz`` records or report folders holding ``record.npz``) with play/pause,
speed and a time slider, a second run as a translucent ghost, the reference path and the handle
trail; simulates the coupled twin live under a controller of ``--controller`` choice (PID, the
article's PDC, ...), along an editable ellipse with a payload; poses it by hand with joint sliders.

The server listens on 127.0.0.1 (``--host 0.0.0.0`` to expose it) on ``--port`` (0: a free port)
and prints its address.  ``--screenshot PNG`` opens the viewer in headless Chromium, presses
Play, saves a screenshot after ``--shot-after`` seconds and exits (for the README).
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from experiments.cmd_render import DECOUPLED_PLANTS, decoupled_run, resolve_run
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.record import RunRecord, atomic_write_bytes

#: Debian's ``chromium`` (``apt-get install chromium``), driven through Python ``playwright``.
CHROMIUM: str = shutil.which("chromium") or "/usr/bin/chromium"

#: Chromium flags for a headless capture on a machine without GPU (software WebGL).
CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
)


@contextlib.contextmanager
def headless_chromium(width: int, height: int) -> Iterator[Any]:
    """A Playwright browser context of headless :data:`CHROMIUM` (a throw-away profile).

    The viewport is ``width`` x ``height`` pixels; the browser is closed on leaving.
    """
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=list(CHROMIUM_ARGS),
            viewport={"width": width, "height": height},
        )
        try:
            yield ctx
        finally:
            ctx.close()


def controller_factories() -> dict[str, Any]:
    """The experiments' named controllers as viewer factories ``f(Ts, plant, reference)``."""
    from experiments.registry import CONTROLLERS, make_controller

    def factory(name: str) -> Any:
        def build(Ts: float, plant: Any, reference: Any) -> Any:
            return make_controller(
                name, Ts=Ts, joint_names=tuple(plant.joint_names), reference=reference
            )

        return build

    return {name: factory(name) for name in CONTROLLERS}


def run_name(path: Path) -> str:
    """Display name of a run: its folder's name for ``record.npz``, else the file stem."""
    return path.parent.name if path.name == "record.npz" else path.stem


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``view`` subcommand."""
    p = sub.add_parser(
        "view",
        help="Viser web viewer: replay runs, live simulation, manual posing",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="*", type=Path, help="record .npz files or report folders")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--ghost", type=Path, default=None, help="run shown as the ghost (added)")
    g.add_argument(
        "--decoupled",
        choices=DECOUPLED_PLANTS,
        default=None,
        help="add the first run's decoupled prediction (bench twin or TS model) as the ghost",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1 only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port; 0 picks a free one")
    p.add_argument("--fps", type=float, default=30.0, help="pose frames per second")
    p.add_argument(
        "--Ts",
        type=float,
        default=ARTICLE_TS_ASSUMED_S,
        help="live control period, s (%(default)s)",
    )
    p.add_argument(
        "--controller", default=None, help="initial live controller (default: pdc, the article's)"
    )
    p.add_argument("--speed", default="x1", help="initial replay speed (x0.25 ... x50)")
    p.add_argument("--play", action="store_true", help="start replaying at once")
    p.add_argument("--duration", type=float, default=None, help="exit after this many seconds")
    p.add_argument("--screenshot", type=Path, default=None, help="headless capture to this PNG")
    p.add_argument("--shot-after", type=float, default=3.0, help="s of replay before the capture")
    p.add_argument("--shot-size", default="1280x800", help="capture viewport, WxH pixels")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from twin.visual.viewer import SPEEDS, TwinViewer

    paths = [resolve_run(p) for p in args.runs]
    ghost_path = resolve_run(args.ghost) if args.ghost else None
    if args.speed not in SPEEDS:
        raise ValueError(f"unknown speed {args.speed!r}; valid: {SPEEDS}")
    runs: dict[str, RunRecord] = {}
    ghost_name: str | None = None
    for i, path in enumerate([*paths, *([ghost_path] if ghost_path else [])]):
        name = run_name(path)
        while name in runs:  # two runs from folders of the same name
            name += "'"
        runs[name] = RunRecord.load(path)
        if ghost_path is not None and i == len(paths):
            ghost_name = name
    if args.decoupled:
        if not paths:
            raise ValueError("--decoupled needs a RUN to re-run decoupled")
        first = next(iter(runs))
        ghost_name = f"{first} (decoupled {args.decoupled})"
        runs[ghost_name] = decoupled_run(runs[first], args.decoupled)
    factories = controller_factories()
    if args.controller is not None and args.controller not in factories:
        raise KeyError(f"unknown controller {args.controller!r}; valid: {sorted(factories)}")
    port = 0 if args.screenshot else args.port
    scene = next((str(r.meta["scene"]) for r in runs.values() if r.meta.get("scene")), "coupled")
    viewer = TwinViewer(
        runs,
        scene=scene,
        controllers=factories,
        host=args.host,
        port=port,
        fps=args.fps,
        Ts=args.Ts,
    )
    try:
        names = list(runs)
        if names:
            viewer.select_run(names[0], ghost=ghost_name)
        initial = args.controller or ("pdc" if "pdc" in factories else None)
        if initial:
            viewer._gui_ctrl.value = initial
        viewer._gui_speed.value = args.speed
        viewer.start()
        if args.play and names:
            viewer.toggle_play()
        print(f"view: {viewer.url}  ({len(runs)} run(s); Ctrl-C to stop)", flush=True)
        if args.screenshot:
            _capture(viewer, args.screenshot, args.shot_after, args.shot_size, play=bool(names))
            print(f"view: screenshot -> {args.screenshot}")
            return 0
        t0 = time.monotonic()
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
    return 0


def _capture(viewer: Any, out: Path, after: float, size: str, *, play: bool) -> None:
    """Open the viewer in headless Chromium, press Play, wait ``after`` s, save a PNG."""
    try:
        w, h = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--shot-size must be WxH pixels, e.g. 1280x800; got {size!r}") from None
    with headless_chromium(w, h) as ctx:
        page = ctx.new_page()
        page.goto(viewer.url)
        page.wait_for_selector("canvas", timeout=60_000)
        time.sleep(2.0)  # meshes arrive
        for button in page.locator(".mantine-Notification-closeButton").all():
            button.click()  # the "software WebGL" notice
        if play and not viewer.playing:
            page.get_by_role("button", name="Play").click()
        time.sleep(after)
        png = page.screenshot()
    atomic_write_bytes(out, png)
