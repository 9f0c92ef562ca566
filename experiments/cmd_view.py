"""rehabtwin view [RUN ...]: the Viser web viewer of the twin.

RUN is a sweep or compare folder (results.jsonl: every case in a table with its parameters and
a chosen metric, any case replayed, a second case or the case's decoupled run as a ghost), a run
folder (record.npz, config.json, metrics.json) or a record .npz; several are merged into one
case list.  The metrics panel states its scoring window (the run's own, e.g. the second lap)
and equals the command line's numbers; safety violations are marked on the time slider.  Live
mode simulates the coupled twin through the same loop stepper as batch runs, at x0.25 ... x32
wall time or as fast as possible (--live-speed max), under a controller of the registry, along
an editable ellipse with a payload and a patient (--patient NAME: the arm and the force on the
hand, as a replayed run recorded with --patient shows them); Manual mode poses the robot with
joint sliders.

The server listens on 127.0.0.1 (--host 0.0.0.0 to expose it) on --port (0: a free port; a
taken port moves to the next free one) and prints its address.  --screenshot PNG opens the
viewer in headless Chromium, presses Play, saves a screenshot after --shot-after seconds and
exits (for the README).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

#: Decoupled plants a coupled run can be re-run on (``--decoupled``; as ``rehabtwin render``).
DECOUPLED_PLANTS: tuple[str, ...] = ("bench", "ts")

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


def live_spec(name: str, settings: Mapping[str, Any]) -> Any:
    """The run spec of a live run: controller ``name`` on the coupled twin (nominal, with the
    live payload and patient profile, ``"none"`` without an arm) along the live ellipse, at the
    live Ts and duration (SI units)."""
    from experiments.spec import RunSpec

    s = settings
    twin: dict[str, Any] = {"payload": {"mass": float(s["payload"])}}
    patient = str(s.get("patient", "none"))
    if patient != "none":
        twin["patient"] = {"profile": patient}
    return RunSpec(
        plant="coupled",
        twin=twin,
        reference={"kind": "ellipse", **{k: float(s[k]) for k in ("a", "b", "xc", "yc", "omega")}},
        controller=name,
        Ts=float(s["Ts"]),
        duration=float(s["duration"]),
    )


def controller_factories() -> dict[str, Any]:
    """The experiments' named controllers as viewer factories ``f(settings) -> ClosedLoop``
    (:data:`twin.visual.viewer.ControllerFactory`): each builds the live run's spec
    (:func:`live_spec`) and its loop through the one assembly."""
    from experiments.assemble import assemble
    from experiments.registry import CONTROLLERS

    def factory(name: str) -> Any:
        def build(settings: Mapping[str, Any]) -> Any:
            return assemble(live_spec(name, settings))

        return build

    return {name: factory(name) for name in CONTROLLERS}


def record_controller(record: Any) -> str:
    """The registry name of the controller a record used (its spec's, else its job's).

    Raises
    ------
    ValueError
        If the record names none.
    """
    for key in ("spec", "job"):
        d = record.meta.get(key)
        if isinstance(d, dict) and isinstance(d.get("controller"), str):
            return str(d["controller"])
    raise ValueError(
        "the record does not name its registry controller (meta['spec'] or meta['job']); "
        "its decoupled run cannot be computed"
    )


def decoupled_factory(record: Any, plant: str) -> Any:
    """The decoupled run of a coupled record (``rehabtwin render --ghost-decoupled``'s)."""
    from experiments.cmd_render import decoupled_run

    return decoupled_run(record, plant, controller=record_controller(record))


def open_runs(paths: list[Path]) -> Any:
    """Every case of ``paths`` (sweep / compare / run folders, records) in one result set."""
    from twin.visual.results import ResultSet, open_results

    if len(paths) == 1:
        return open_results(paths[0])
    merged = ResultSet("memory", [], source=None)
    for p in paths:
        merged.extend(open_results(p))
    return merged


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``view`` subcommand."""
    p = sub.add_parser(
        "view",
        help="Viser web viewer: browse a sweep's cases, replay, ghost, live simulation, posing",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "runs",
        nargs="*",
        type=Path,
        help="sweep or compare folders, run folders or record .npz files",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--ghost",
        default=None,
        help="initial ghost: a case label, or a record .npz / run folder (added as a case)",
    )
    g.add_argument(
        "--decoupled",
        choices=DECOUPLED_PLANTS,
        default=None,
        help="initial ghost: the shown case's decoupled run (bench twin or TS model)",
    )
    p.add_argument(
        "--case", default=None, help="initial case, by its label (default: the first case)"
    )
    p.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1 only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port; 0 picks a free one (8080)")
    p.add_argument("--fps", type=float, default=30.0, help="display frames per second (30)")
    p.add_argument(
        "--Ts",
        type=float,
        default=None,
        help="live control period, s (default: the article's assumed period)",
    )
    p.add_argument(
        "--controller",
        default=None,
        help="initial live controller (default: pdc, the tuned tracking PDC)",
    )
    p.add_argument(
        "--patient",
        default=None,
        help="initial live patient profile (twin.patient.PROFILES: relaxed, spastic, ...; none)",
    )
    p.add_argument("--speed", default="x1", help="initial replay speed (x0.25 ... x50; x1)")
    p.add_argument(
        "--live-speed",
        default="x1",
        help="initial live speed: x0.25 x0.5 x1 x2 x4 x8 x16 x32 (of wall time) or max (as fast "
        "as possible); x1",
    )
    p.add_argument("--live", action="store_true", help="start the live simulation at once")
    p.add_argument(
        "--studio-lighting",
        action="store_true",
        help="environment-map lighting and shadows (nicer; a software-WebGL browser paints ~5x "
        "less often)",
    )
    p.add_argument("--play", action="store_true", help="start replaying at once")
    p.add_argument(
        "--duration", type=float, default=None, help="exit after this many seconds (default: run)"
    )
    p.add_argument("--screenshot", type=Path, default=None, help="headless capture to this PNG")
    p.add_argument(
        "--shot-after", type=float, default=3.0, help="s of replay before the capture (3)"
    )
    p.add_argument("--shot-size", default="1280x800", help="capture viewport, WxH px (1280x800)")
    p.set_defaults(func=_main, outputs=_outputs)


def _outputs(args: argparse.Namespace) -> Any:
    """What ``view`` writes: the ``--screenshot`` PNG, replaced only when it is rehabtwin's own
    (None without ``--screenshot``: the viewer writes nothing)."""
    from experiments.store import Outputs

    if args.screenshot is None:
        return None
    return Outputs.file(args.screenshot, command="view", flag="--screenshot")


def shot_size(text: str) -> tuple[int, int]:
    """``"1280x800"`` -> (1280, 800): the capture viewport in pixels (each 16 ... 8192).

    Raises
    ------
    ConfigError
        One line naming the valid form.
    """
    from twin.errors import ConfigError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--shot-size must be WxH pixels, e.g. 1280x800; got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ConfigError(f"--shot-size must be 16..8192 pixels each way, got {text!r}")
    return w, h


def check_chromium() -> None:
    """Refuse ``--screenshot`` in one line when headless Chromium or Playwright is missing."""
    import importlib.util
    import os

    from twin.errors import ConfigError

    if importlib.util.find_spec("playwright") is None:
        raise ConfigError(
            "--screenshot needs Python playwright and Debian chromium: pip install playwright "
            "&& apt-get install chromium"
        )
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        raise ConfigError(
            f"--screenshot needs headless Chromium at {CHROMIUM}: apt-get install chromium"
        )


def _main(args: argparse.Namespace) -> int:
    from twin.constants import ARTICLE_TS_ASSUMED_S
    from twin.errors import ConfigError
    from twin.visual.viewer import TwinViewer

    _check_view_args(args)
    results, ghost = _open_cases(args)
    factories = controller_factories()
    if args.controller is not None and args.controller not in factories:
        raise ConfigError(f"unknown controller {args.controller!r}; valid: {sorted(factories)}")
    port = 0 if args.screenshot else args.port
    viewer = TwinViewer(
        results,
        scene=_scene_of(args, results),
        controllers=factories,
        decoupled=decoupled_factory,
        decoupled_plants=DECOUPLED_PLANTS,
        host=args.host,
        port=port,
        fps=args.fps,
        Ts=args.Ts if args.Ts is not None else ARTICLE_TS_ASSUMED_S,
        studio_lighting=args.studio_lighting,
        cast_shadow=args.studio_lighting,
    )
    try:
        names = _start_viewer(viewer, args, ghost, factories)
        print(
            f"view: {viewer.url}  ({case_count(len(results.cases), len(names))}; Ctrl-C to stop)",
            flush=True,
        )
        if args.screenshot:
            from experiments.store import writing

            with writing(args.outputs(args)):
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


def _check_view_args(args: argparse.Namespace) -> None:
    """Refuse, before the server starts, a speed, patient, screenshot, Ts or fps the viewer
    cannot take (each message names the valid ones)."""
    from twin.errors import ConfigError
    from twin.visual.live import parse_speed
    from twin.visual.viewer import SPEEDS

    if args.speed not in SPEEDS:
        raise ConfigError(f"unknown speed {args.speed!r}; valid: {SPEEDS}")
    parse_speed(args.live_speed)  # names the valid ones
    if args.patient is not None:
        from twin.patient import profile_overrides

        profile_overrides(args.patient)  # names the valid ones
    if args.screenshot is not None:  # before the server starts
        shot_size(args.shot_size)
        if args.screenshot.suffix.lower() != ".png":
            raise ConfigError(f"--screenshot must name a .png file, got {str(args.screenshot)!r}")
        check_chromium()
    if args.Ts is not None and not (math.isfinite(args.Ts) and args.Ts > 0):
        raise ConfigError(f"--Ts must be a control period > 0 s, got {args.Ts}")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise ConfigError(f"--fps must be > 0, got {args.fps}")


def _open_cases(args: argparse.Namespace) -> tuple[Any, str | None]:
    """The runs to show (``RUN ...``, or none) and the ghost's label (``--ghost``: a case, a
    run folder added to the cases, or "none"; ``--decoupled``: the run re-run decoupled)."""
    from twin.errors import ConfigError
    from twin.visual.results import ResultSet, open_results
    from twin.visual.viewer import DECOUPLED_LABELS

    results = open_runs(list(args.runs)) if args.runs else ResultSet("memory", [])
    ghost: str | None = None
    if args.ghost is not None:
        labels = [c.label for c in results.cases]
        if args.ghost in labels or args.ghost == "none":
            ghost = args.ghost
        else:
            extra = open_results(Path(args.ghost))
            added = [results.add(c) for c in extra.cases]
            ghost = added[0].label
    if args.decoupled:
        if not results.cases:
            raise ConfigError("--decoupled needs a RUN to re-run decoupled")
        ghost = DECOUPLED_LABELS[args.decoupled]
    return results, ghost


def _scene_of(args: argparse.Namespace, results: Any) -> str:
    """The scene of the first case shown (loaded now: a damaged or NaN record is one line,
    exit 2), else of the first case with a record, else the coupled robot."""
    from twin.record import RecordError

    scene = "coupled"
    shown = [c for c in results.cases if c.posable]
    if args.case is not None:
        shown = [c for c in shown if c.label == args.case] or shown
    if shown:
        scene = str(shown[0].record().meta.get("scene") or "coupled")
    elif results.cases and results.cases[0].has_record:
        with contextlib.suppress(RecordError):
            scene = str(results.cases[0].record().meta.get("scene") or "coupled")
    return scene


def _start_viewer(
    viewer: Any, args: argparse.Namespace, ghost: str | None, factories: Mapping[str, Any]
) -> tuple[str, ...]:
    """Select the first case (and its ghost), the live mode's controller and patient, the
    speeds; start the server, then live mode or playback.  Returns the replayable runs' names.
    """
    from twin.errors import ConfigError

    names = viewer.run_names
    if names:
        first = args.case if args.case is not None else names[0]
        if first not in names:
            raise ConfigError(f"unknown case {first!r}; cases: {list(names)}")
        viewer.select_run(first, ghost=ghost)
        viewer.fit_camera()
    initial = args.controller or ("pdc" if "pdc" in factories else None)
    if initial:
        viewer.live_mode.set_controller(initial)
    if args.patient is not None:
        viewer.live_mode.set_patient(args.patient)
    viewer.set_speed(args.speed)
    viewer.set_live_speed(args.live_speed)
    viewer.start()
    if args.live:
        viewer.start_live()
        viewer.fit_camera()  # the live path and the patient's arm in view
    elif args.play and names:
        viewer.toggle_play()
    return tuple(names)


def case_count(n_cases: int, n_replayable: int) -> str:
    """What the viewer holds, in words: the cases of its table and how many can be replayed
    (a sweep stored without ``--records`` has rows but nothing to replay)."""
    if n_replayable == n_cases:
        return f"{n_cases} case(s)"
    why = "" if n_replayable else "; re-run the sweep with --records to replay its cases"
    return f"{n_cases} case(s) in the table, {n_replayable} replayable{why}"


def _capture(viewer: Any, out: Path, after: float, size: str, *, play: bool) -> None:
    """Open the viewer in headless Chromium, press Play, wait ``after`` s, save a PNG."""
    w, h = shot_size(size)
    with headless_chromium(w, h) as ctx:
        page = ctx.new_page()
        page.goto(viewer.url)
        page.wait_for_selector("canvas", timeout=60_000)
        time.sleep(2.0)  # meshes arrive
        for button in page.locator(".mantine-Notification-closeButton").all():
            button.click()  # the "software WebGL" notice
        if play and not viewer.playing and viewer.mode == "Replay":
            page.get_by_role("button", name="Play").click()
        time.sleep(after)
        png = page.screenshot()
    from twin.record import atomic_write_bytes

    atomic_write_bytes(out, png)
