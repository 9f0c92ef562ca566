"""A Viser web viewer of the twin: browse a sweep's cases, replay them, simulate live, pose.

The robot is built from the MJCF (:class:`twin.visual.scene.ViserRobot`: one scene node per
body), so a pose update moves one node per moving body.  Each frame's updates (robot, ghost,
lines, time slider) are batched inside ``server.atomic()`` and flushed at the display rate
(30 frames/s by default).

Three modes share the scene:

* **Replay** — the cases of a sweep or compare folder, a run folder or records
  (:mod:`twin.visual.results`): the case table with the cases' parameters and a chosen metric;
  any case replayed with play/pause, speed and a time slider on which its safety violations are
  marked; a second case, or the selected case's decoupled run, as a clearly visible ghost
  (opaque violet) with its own trail; the metrics of the case's scoring window (stated, and
  computed with :func:`twin.metrics.summary` over the same window as the command line); plots
  of joint error and PWM.
* **Live** — the coupled twin along an ellipse (Eq. 40; centre, semi-axes and rate editable)
  with a payload, under a controller chosen from the factories handed in
  (:data:`ControllerFactory`; ``twin`` never imports ``controllers``), stepped by
  :class:`twin.loop.ClosedLoop` in its own thread (:class:`twin.visual.live.LiveRun`) at a speed
  factor of wall time (x0.25 ... x32, or as fast as possible), independent of the display rate.
* **Manual** — joint sliders (deg) pose the robot; the handle position is shown.

The server listens on 127.0.0.1 by default on a free port unless one is given (Viser moves to
the next port when one is taken: :attr:`TwinViewer.port` says which).  GUI events that clients
send are recorded in :attr:`TwinViewer.events`.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray

from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.plant import MujocoPlant
from twin.record import RecordError, RunRecord
from twin.units import deg_to_rad, rad_to_deg
from twin.visual.live import LIVE_SPEEDS, LiveRun, parse_speed
from twin.visual.render import RecordTrack
from twin.visual.results import (
    Case,
    ResultSet,
    Violation,
    flatten_metrics,
    metric_value,
    window_metrics,
)
from twin.visual.scene import SceneSink, ViserRobot, fit_camera, segments

__all__ = [
    "COLOURS",
    "ControllerFactory",
    "DecoupledFactory",
    "GuiEventRecord",
    "SceneSink",
    "TwinViewer",
    "ViserRobot",
]

#: Builds the live run of one named controller: ``factory(settings)`` returns a built
#: :class:`twin.loop.ClosedLoop` (plant, controller, reference and stages, assembled by whoever
#: hands the factory in: ``rehabtwin view`` hands in ``experiments.assemble``'s); ``settings``
#: are the live-mode settings in SI units: ``Ts`` (s), ``duration`` (s), the ellipse ``a``, ``b``,
#: ``xc``, ``yc`` (m) and ``omega`` (rad/s), the ``payload`` (kg) and the ``controller`` name.
#: The viewer draws ``loop.plant`` and shows ``loop.reference``; ``twin`` assembles nothing.
ControllerFactory = Callable[[Mapping[str, Any]], Any]

#: The decoupled prediction of a coupled run: ``f(record, plant)`` with ``plant`` one of the
#: names handed in (``"bench"``, ``"ts"``), returning a record posable on the coupled robot.
DecoupledFactory = Callable[[RunRecord, str], RunRecord]

SPEEDS: tuple[str, ...] = ("x0.25", "x0.5", "x1", "x2", "x5", "x10", "x20", "x50")
MODES: tuple[str, ...] = ("Replay", "Live", "Manual")
#: How many client GUI events :attr:`TwinViewer.events` keeps.
EVENT_HISTORY: int = 10_000
#: Rows of the case table shown in the GUI (the rest are summarised in one line).
TABLE_ROWS: int = 40

#: The colour key (RGB 0-255) of the overlays: the videos' key (``twin.visual.render``'s
#: ``REFERENCE_RGBA``, ``TRAIL_RGBA``, ``GHOST_RGBA``, ``VIOLATION_RGBA``), so a colour means
#: the same thing in a video and in the viewer.
COLOURS: dict[str, tuple[int, int, int]] = {
    "reference": (38, 217, 64),
    "trail": (255, 128, 13),
    "ghost": (199, 77, 255),
    "violation": (255, 31, 31),
}
#: Opacity of the ghost robot: clearly visible, the robot still seen through it.
GHOST_OPACITY: float = 0.6
#: The ghost's meshes are grown this much (m), so where it coincides with the robot it shows as
#: a violet skin rather than flickering with it (as the videos' ghost).
GHOST_INFLATE: float = 0.002
#: Ghost menu entries of the decoupled runs, by decoupled plant name.
DECOUPLED_LABELS: dict[str, str] = {"bench": "decoupled: bench twin", "ts": "decoupled: TS model"}
#: Field of view of the initial camera (vertical, deg) and the canvas aspect it assumes.
CAMERA_FOV_DEG: float = 30.0
CAMERA_ASPECT: float = 1.0
#: Elevation of the initial camera (deg, MuJoCo's sign: negative looks down): steeper than the
#: model's free camera, so the handle does not hide the path behind it.
CAMERA_ELEVATION_DEG: float = -52.0
#: Width (px) of the GUI panel over the canvas's right side, and the narrowest canvas it floats
#: over (narrower, Viser shows the panel below the canvas).
PANEL_PX: int = 400
PANEL_MIN_CANVAS_PX: int = 900


def _plot_series(joint_names: tuple[str, ...], unit: str) -> tuple[dict[str, Any], ...]:
    """uPlot series: the time axis, then one line per joint (the colours repeat beyond three)."""
    colours = itertools.cycle(("#d62728", "#1f77b4", "#2ca02c"))
    per_joint = (
        {"label": f"{n} {unit}", "stroke": c, "width": 1.5}
        for n, c in zip(joint_names, colours, strict=False)
    )
    return ({"label": "t (s)"}, *per_joint)


@dataclass(frozen=True)
class GuiEventRecord:
    """One GUI event a client sent: the control's label, its value and the server time (s)."""

    label: str
    value: Any
    time: float


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


class TwinViewer:
    """The web viewer (see the module docstring).

    Parameters
    ----------
    runs : ResultSet or mapping of str to RunRecord, optional
        What to replay: the cases of :func:`twin.visual.results.open_results`, or records by
        display name.
    scene : str
        The MuJoCo scene drawn and simulated (``"coupled"``).
    controllers : mapping of str to ControllerFactory, optional
        Controllers offered in live mode, each a factory of its built loop
        (:data:`ControllerFactory`; ``rehabtwin view`` hands in the registry's, assembled by
        ``experiments.assemble``); without any, live mode says so and does not start.
    decoupled : DecoupledFactory, optional
        Computes a case's decoupled run, offered as a ghost for each of ``decoupled_plants``.
    decoupled_plants : tuple of str
        Plant names handed to ``decoupled``.
    host : str
        Interface to listen on (default loopback only).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    fps : float
        Display frames per second pushed to the clients.
    Ts : float
        Control period of live simulation (s); default the article's assumed period
        (:data:`twin.constants.ARTICLE_TS_ASSUMED_S`), which its controllers were designed for.
    cast_shadow : bool
        Draw the robot with shadows (off: a shadow pass costs a software-WebGL browser frames).
    studio_lighting : bool
        Viser's image-based lighting (an HDR environment map) and shadow-casting default
        lights; off (the default), plain default lights without shadows, which a software-WebGL
        browser paints about five times as often (``benchmarks/bench_viewer.py``).
    verbose : bool
        Let Viser print its banner and connection log.
    """

    def __init__(
        self,
        runs: ResultSet | Mapping[str, RunRecord] | None = None,
        *,
        scene: str = "coupled",
        controllers: Mapping[str, ControllerFactory] | None = None,
        decoupled: DecoupledFactory | None = None,
        decoupled_plants: tuple[str, ...] = ("bench", "ts"),
        host: str = "127.0.0.1",
        port: int = 0,
        fps: float = 30.0,
        Ts: float = ARTICLE_TS_ASSUMED_S,
        cast_shadow: bool = False,
        studio_lighting: bool = False,
        verbose: bool = False,
    ) -> None:
        if not (math.isfinite(fps) and 1 <= fps <= 240):
            raise ConfigError(f"fps must be in [1, 240] frames/s, got {fps!r}")
        if not 0 <= int(port) <= 65535:
            raise ConfigError(f"port must be in [0, 65535] (0: a free port), got {port!r}")
        self.scene_name = scene
        self.fps = float(fps)
        self.Ts = float(Ts)
        # ``twin`` imports no controller: live mode offers the factories handed in
        self.controllers: dict[str, ControllerFactory] = dict(controllers or {})
        self._decoupled = decoupled
        self._decoupled_plants = tuple(decoupled_plants) if decoupled is not None else ()
        # without a factory, the decoupled runs a compare folder holds are still offered
        if decoupled is None and isinstance(runs, ResultSet):
            self._decoupled_plants = tuple(
                p
                for p in DECOUPLED_LABELS
                if any(c.parts and c.params.get("plant") == p for c in runs.cases)
            )
        for p in self._decoupled_plants:
            if p not in DECOUPLED_LABELS:
                raise ConfigError(
                    f"unknown decoupled plant {p!r}; valid: {tuple(DECOUPLED_LABELS)}"
                )
        # the most recent client events (bounded, so a long session does not grow without end)
        self.events: deque[GuiEventRecord] = deque(maxlen=EVENT_HISTORY)
        self.frames_pushed = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

        self._poser = MujocoPlant.from_scene(scene)
        self._ghost_poser = MujocoPlant.from_scene(scene)
        self.joint_names = self._poser.joint_names
        if isinstance(runs, ResultSet):
            self.results = runs
        else:
            self.results = ResultSet("memory", [])
            for name, rec in (runs or {}).items():
                self.results.add(Case.from_record(name, rec))
        self._tracks: dict[str, RecordTrack] = {}
        self._ghost_tracks: dict[str, RecordTrack] = {}
        self._decoupled_records: dict[tuple[str, str], RunRecord] = {}

        self.server = viser.ViserServer(host=host, port=int(port), verbose=verbose)
        self.server.scene.set_up_direction("+z")
        if not studio_lighting:
            self.server.scene.configure_environment_map(None)
            self.server.scene.configure_default_lights(True, cast_shadow=False)
            # sky above, floor below (z up): lifts the sides the default lights leave black
            self.server.scene.add_light_hemisphere(
                "/lights/hemisphere",
                sky_color=(235, 240, 255),
                ground_color=(120, 115, 110),
                intensity=1.2,
                wxyz=(0.7071068, 0.7071068, 0.0, 0.0),
            )
        self.client_camera_fits: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self.server.on_client_connect(self._on_connect)
        self.robot = ViserRobot(
            self.server, self._poser.model, root="/robot", cast_shadow=cast_shadow
        )
        self.robot.setup()
        self.ghost = ViserRobot(
            self.server,
            self._poser.model,
            root="/ghost",
            rgba=(*(c / 255 for c in COLOURS["ghost"]), GHOST_OPACITY),
            moving_only=True,
            inflate=GHOST_INFLATE,
        )
        self.ghost.setup()
        self._reference_line, self._trail_line, self._ghost_line = (
            self.server.scene.add_line_segments(
                f"/paths/{name}",
                segments(np.zeros((0, 3))),
                COLOURS[key],
                thickness=thickness,
                thickness_units="screen",
            )
            for name, key, thickness in (
                ("reference", "reference", 3.0),
                ("trail", "trail", 3.0),
                ("ghost_trail", "ghost", 3.5),
            )
        )
        self._markers: list[Any] = []  # safety-violation markers in the 3-D view
        self._handle_site = mujoco.mj_name2id(self._poser.model, mujoco.mjtObj.mjOBJ_SITE, "handle")

        # state
        self.mode = "Replay"
        self.playing = False
        self.replay_t = 0.0
        self.speed = 1.0
        self.loop_replay = True
        self.live: LiveRun | None = None
        self._live_plant: MujocoPlant | None = None
        self._live_reference: Any = None
        self._live_settings: dict[str, Any] = {}  # the settings self.live was started with
        self._live_path = np.zeros((0, 3))  # its reference handle path over one lap (m)
        self._live_trail: deque[NDArray[np.float64]] = deque(maxlen=600)
        self._live_last_t = -1.0
        self._last_frame: float | None = None
        self._last_lines = -1.0
        self._last_plots = -1.0
        self._last_slider = -1.0
        self._current: str | None = None  # key of the replayed case
        self._ghost_key: str | None = None  # key of the ghost's track (a case or a decoupled run)
        self.metrics_shown: dict[str, Any] = {}  # the metrics panel's numbers (summary dict)
        self._build_gui()
        first = next((c for c in self.results.cases if c.posable), None)
        self._select_case(first.label if first else None)
        self.fit_camera()
        self._push_frame(time.perf_counter())

    # ------------------------------------------------------------------ camera
    def _view_points(self) -> NDArray[np.float64]:
        """What the first frame must show: the robot's mesh vertices and the case's paths (m)."""
        pts = [self.robot.vertices(self._poser.data)]
        track = self._tracks.get(self._current or "")
        if track is not None:
            pts.append(track.trail)
            if track.reference is not None:
                pts.append(track.reference)
        return np.concatenate([p for p in pts if len(p)])

    def camera_pose(
        self, image_width: int | None = None, image_height: int | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Camera position and look-at point (m) that fit the robot and paths in the free view.

        The view direction is the model's free camera's azimuth (``visual/global``) at
        :data:`CAMERA_ELEVATION_DEG`; the distance is the nearest at which the robot's mesh
        vertices (at the shown pose), the reference path and the trail all fit
        (:func:`twin.visual.scene.fit_camera`) in the part of the canvas the GUI panel leaves
        free (:data:`PANEL_PX` on the right of a canvas at least :data:`PANEL_MIN_CANVAS_PX`
        wide), centred there.  Without a canvas size an aspect of :data:`CAMERA_ASPECT` is
        assumed.
        """
        g = self._poser.model.vis.global_
        az, el = (float(v) for v in deg_to_rad([g.azimuth, CAMERA_ELEVATION_DEG]))
        fov = math.radians(CAMERA_FOV_DEG)
        aspect, window = CAMERA_ASPECT, (0.0, 1.0)
        if image_width and image_height:
            aspect = image_width / image_height
            if image_width >= PANEL_MIN_CANVAS_PX:
                window = (0.0, 1.0 - PANEL_PX / image_width)
        position, look_at = fit_camera(
            self._view_points(), azimuth=az, elevation=el, fov=fov, aspect=aspect, window=window
        )
        return position, look_at

    def fit_camera(self) -> None:
        """Aim the initial camera of new clients (:meth:`camera_pose`, assumed aspect).

        Each client's camera is fitted again to its own canvas when it first reports it.
        """
        position, look_at = self.camera_pose()
        cam = self.server.initial_camera
        cam.fov = math.radians(CAMERA_FOV_DEG)
        cam.position = position
        cam.look_at = look_at
        cam.up = (0.0, 0.0, 1.0)
        self.camera_fit = (position, look_at)

    def _on_connect(self, client: Any) -> None:
        """Fit the client's camera to its canvas once it reports its size.

        A client applies the server's initial camera on its own schedule, possibly after a
        fit sent on its first report; so the fit is sent again a few times over the first
        seconds (a setter sends nothing when the client already reports that pose).
        """
        started = threading.Event()

        def fit_later() -> None:
            for delay in (0.0, 0.4, 1.0, 2.0, 4.0):
                if self._stop.wait(delay) or client.client_id not in self.server.get_clients():
                    return
                cam = client.camera
                with self._lock:
                    position, look_at = self.camera_pose(cam.image_width, cam.image_height)
                with client.atomic():
                    cam.fov = math.radians(CAMERA_FOV_DEG)
                    cam.position = position  # moves look_at along: set look_at after it
                    cam.look_at = look_at
                self.client_camera_fits[client.client_id] = (position, look_at)

        def on_camera(cam: Any) -> None:
            if not started.is_set():
                started.set()
                threading.Thread(target=fit_later, name="camera-fit", daemon=True).start()

        client.camera.on_update(on_camera)

    # ------------------------------------------------------------------ cases
    @property
    def run_names(self) -> tuple[str, ...]:
        """Labels of the replayable cases (those whose record poses the robot)."""
        return tuple(c.label for c in self.results.cases if c.posable)

    def add_run(self, name: str, record: RunRecord) -> Case:
        """Add a record to replay (its joints must be the scene's); returns its case."""
        with self._lock:
            case = self.results.add(Case.from_record(name, record))
        self._refresh_case_menus()
        return case

    def _case(self, label: str) -> Case:
        return self.results.by_label(label)

    def _track(self, case: Case, ghost: bool = False) -> RecordTrack:
        cache = self._ghost_tracks if ghost else self._tracks
        if case.key not in cache:
            cache[case.key] = RecordTrack(
                case.record(), self._ghost_poser if ghost else self._poser
            )
        return cache[case.key]

    def _ghost_options(self) -> tuple[str, ...]:
        return (
            "none",
            *(DECOUPLED_LABELS[p] for p in self._decoupled_plants),
            *self.run_names,
        )

    def _refresh_case_menus(self) -> None:
        if not hasattr(self, "_gui_run"):
            return
        names = self.run_names or ("(no runs)",)
        self._gui_run.options = names
        self._gui_ghost.options = self._ghost_options()
        metrics = self.results.metric_names or ("(none)",)
        self._gui_metric.options = metrics
        self._update_table()

    def select_run(self, name: str, ghost: str | None = None) -> None:
        """Show case ``name`` (and ``ghost`` as the ghost; ``None`` keeps the current one).

        ``ghost`` is another case's label, a decoupled entry (``"decoupled: bench twin"``) or
        ``"none"``.
        """
        if name not in self.run_names:
            raise KeyError(f"unknown run {name!r}; runs: {list(self.run_names)}")
        if ghost is not None and ghost not in self._ghost_options():
            raise KeyError(f"unknown ghost {ghost!r}; valid: {list(self._ghost_options())}")
        self._gui_run.value = name  # triggers the GUI callbacks
        if ghost is not None:
            self._gui_ghost.value = ghost
            self._on_ghost()

    # ------------------------------------------------------------------ server
    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        """The viewer's address."""
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.port}/"

    def start(self) -> TwinViewer:
        """Start pushing frames (in a daemon thread); returns ``self``."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="twin-viewer", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the live run, the frame thread and the server."""
        if self.live is not None:
            self.live.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.server.stop()

    def __enter__(self) -> TwinViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_for_event(self, label: str, timeout: float = 10.0) -> GuiEventRecord:
        """Block until a client event on control ``label`` arrives (test helper)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for ev in self.events:
                    if ev.label == label:
                        return ev
            time.sleep(0.02)
        raise TimeoutError(f"no client event on {label!r} within {timeout} s; got {self.events}")

    # ------------------------------------------------------------------ GUI
    def _record(self, label: str) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if event.client is None:  # value set by the server itself
                return
            with self._lock:
                self.events.append(GuiEventRecord(label, event.target.value, time.time()))

        return cb

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large")
        self._gui_mode = gui.add_dropdown("Mode", MODES, initial_value="Replay")
        self._gui_status = gui.add_markdown("")

        with gui.add_folder("Replay"):
            names = self.run_names or ("(no runs)",)
            self._gui_run = gui.add_dropdown("Case", names, initial_value=names[0])
            self._gui_ghost = gui.add_dropdown("Ghost", self._ghost_options(), initial_value="none")
            self._gui_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self._gui_speed = gui.add_dropdown("Speed", SPEEDS, initial_value="x1")
            self._gui_time = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=0.05, initial_value=0
            )
            self._gui_loop = gui.add_checkbox("Loop", True)
            self._gui_key = gui.add_html(self._key_html())

        with gui.add_folder("Run metrics"):
            self._gui_metrics = gui.add_markdown("")

        with gui.add_folder("Safety"):
            self._gui_safety = gui.add_markdown("")

        with gui.add_folder("Cases"):
            metrics = self.results.metric_names or ("(none)",)
            default = _default_metric(self.results, metrics)
            self._gui_metric = gui.add_dropdown("Metric", metrics, initial_value=default)
            self._gui_table = gui.add_markdown("")

        with gui.add_folder("Plots", expand_by_default=False):
            scales = {"x": {"time": False, "auto": True}}
            blank = tuple([np.zeros(2)] * (1 + len(self.joint_names)))
            self._gui_plot_e = gui.add_uplot(
                blank,
                _plot_series(self.joint_names, "error (deg)"),
                title="Joint error (deg)",
                scales=scales,
                aspect=2.0,
            )
            self._gui_plot_u = gui.add_uplot(
                blank,
                _plot_series(self.joint_names, "PWM"),
                title="PWM (counts)",
                scales=scales,
                aspect=2.0,
            )

        with gui.add_folder("Show", expand_by_default=False):
            self._gui_show_ghost = gui.add_checkbox("Show ghost", True)
            self._gui_show_ref = gui.add_checkbox("Show reference", True)
            self._gui_show_trail = gui.add_checkbox("Show trail", True)

        with gui.add_folder("Live simulation", expand_by_default=False):
            from twin.references import EllipseReference

            ref = EllipseReference()
            names = tuple(self.controllers) or ("(none handed in)",)
            self._gui_ctrl = gui.add_dropdown("Controller", names, initial_value=names[0])
            self._gui_xc = gui.add_number("Centre x (m)", ref.xc, step=0.005)
            self._gui_yc = gui.add_number("Centre y (m)", ref.yc, step=0.005)
            self._gui_a = gui.add_number("Semi-axis a (m)", ref.a, min=0.0, step=0.005)
            self._gui_b = gui.add_number("Semi-axis b (m)", ref.b, min=0.0, step=0.005)
            self._gui_omega = gui.add_number("Rate (rad/s)", ref.omega, step=0.1)
            self._gui_payload = gui.add_number("Payload (kg)", 0.0, min=0.0, max=10.0, step=0.1)
            self._gui_live_duration = gui.add_number(
                "Run length (s)", 600.0, min=1.0, max=36000.0, step=10.0
            )
            self._gui_live_speed = gui.add_dropdown("Live speed", LIVE_SPEEDS, initial_value="x1")
            self._gui_start = gui.add_button("Start", icon=viser.Icon.PLAYER_PLAY)
            self._gui_stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_PAUSE)
            self._gui_reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
            self._gui_keep = gui.add_button("Keep as a replay case", icon=viser.Icon.DEVICE_FLOPPY)
            self._gui_live = gui.add_markdown("")

        with gui.add_folder("Manual", expand_by_default=False):
            self._gui_joints = [
                gui.add_slider(f"{n} (deg)", min=-180.0, max=180.0, step=0.5, initial_value=0.0)
                for n in self.joint_names
            ]
            self._gui_handle = gui.add_markdown("")

        rec = self._record
        self._gui_mode.on_update(rec("Mode"))
        self._gui_mode.on_update(self._on_mode)
        self._gui_run.on_update(rec("Case"))
        self._gui_run.on_update(lambda e: self._select_case(self._gui_run.value))
        self._gui_ghost.on_update(rec("Ghost"))
        self._gui_ghost.on_update(lambda e: self._on_ghost() if e.client is not None else None)
        self._gui_metric.on_update(rec("Metric"))
        self._gui_metric.on_update(lambda e: self._update_table())
        self._gui_play.on_click(rec("Play"))
        self._gui_play.on_click(self._on_play)
        self._gui_speed.on_update(rec("Speed"))
        self._gui_speed.on_update(lambda e: self._set_speed(self._gui_speed.value))
        self._gui_time.on_update(rec("Time (s)"))
        self._gui_time.on_update(self._on_time)
        self._gui_loop.on_update(rec("Loop"))
        self._gui_loop.on_update(lambda e: setattr(self, "loop_replay", bool(self._gui_loop.value)))
        for box, label in (
            (self._gui_show_ghost, "Show ghost"),
            (self._gui_show_ref, "Show reference"),
            (self._gui_show_trail, "Show trail"),
        ):
            box.on_update(rec(label))
            box.on_update(lambda e: self._force_lines())
        for h, label in (
            (self._gui_ctrl, "Controller"),
            (self._gui_xc, "Centre x (m)"),
            (self._gui_yc, "Centre y (m)"),
            (self._gui_a, "Semi-axis a (m)"),
            (self._gui_b, "Semi-axis b (m)"),
            (self._gui_omega, "Rate (rad/s)"),
            (self._gui_payload, "Payload (kg)"),
            (self._gui_live_duration, "Run length (s)"),
        ):
            h.on_update(rec(label))
        self._gui_live_speed.on_update(rec("Live speed"))
        self._gui_live_speed.on_update(lambda e: self.set_live_speed(self._gui_live_speed.value))
        self._gui_start.on_click(rec("Start"))
        self._gui_start.on_click(lambda e: self.start_live())
        self._gui_stop.on_click(rec("Stop"))
        self._gui_stop.on_click(lambda e: self.stop_live())
        self._gui_reset.on_click(rec("Reset"))
        self._gui_reset.on_click(lambda e: self.reset_live())
        self._gui_keep.on_click(rec("Keep as a replay case"))
        self._gui_keep.on_click(lambda e: self.keep_live())
        for h in self._gui_joints:
            h.on_update(rec(h.label))
            h.on_update(self._on_joint_slider)

    def _key_html(self) -> str:
        """The colour key of the 3-D view."""
        items = (
            ("reference", "reference path"),
            ("trail", "handle trail"),
            ("ghost", "ghost robot and trail"),
            ("violation", "safety violation"),
        )
        spans = "".join(
            f'<span style="display:inline-block;margin-right:10px;white-space:nowrap">'
            f'<span style="display:inline-block;width:14px;height:4px;vertical-align:middle;'
            f'background:{_hex(COLOURS[k])};margin-right:4px"></span>{text}</span>'
            for k, text in items
        )
        return f'<div style="font-size:0.8em;padding:2px 0">{spans}</div>'

    # ------------------------------------------------------------------ GUI actions
    def _set_status(self, text: str) -> None:
        if self._gui_status.content != text:
            self._gui_status.content = text

    def _on_mode(self, event: Any) -> None:
        if event.client is not None:
            self.set_mode(self._gui_mode.value)

    def set_mode(self, mode: str) -> None:
        """Switch to ``"Replay"``, ``"Live"`` or ``"Manual"``."""
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; valid modes: {MODES}")
        with self._lock:
            self.mode = mode
            if mode != "Replay":
                self._set_playing(False)
            if mode != "Live" and self.live is not None:
                self.live.pause()
            self._force_lines()
        if self._gui_mode.value != mode:
            self._gui_mode.value = mode

    def _on_play(self, event: Any) -> None:
        with self._lock:
            if self.mode != "Replay":
                self.set_mode("Replay")
            self.toggle_play()

    def toggle_play(self) -> None:
        """Play or pause the replay."""
        with self._lock:
            if self._current is None:
                self._set_status("*No saved run to replay: give `rehabtwin view RUN`.*")
                return
            track = self._tracks[self._current]
            if not self.playing and self.replay_t >= track.t1:
                self.replay_t = track.t0  # restart at the end
            self._set_playing(not self.playing)

    def _set_playing(self, playing: bool) -> None:
        self.playing = playing
        self._gui_play.label = "Pause" if playing else "Play"
        self._gui_play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _set_speed(self, value: str) -> None:
        self.speed = float(value.lstrip("x"))

    def _on_time(self, event: Any) -> None:
        if event.client is None:
            return
        with self._lock:
            if self.mode != "Replay":
                self.set_mode("Replay")
            self.replay_t = float(self._gui_time.value)
            self._force_lines()

    def _on_joint_slider(self, event: Any) -> None:
        if event.client is None:
            return
        with self._lock:
            if self.mode != "Manual":
                self.set_mode("Manual")

    def _force_lines(self) -> None:
        self._last_lines = -1.0
        self._last_plots = -1.0

    def _select_case(self, label: str | None) -> None:
        """Replay case ``label``, keeping the replay time (clamped to the case's run)."""
        with self._lock:
            case = None
            if label is not None and label in self.run_names:
                case = self._case(label)
            if case is None:
                self._current = None
                self._gui_metrics.content = "*no case with a record*"
                self._update_table()
                return
            try:
                track = self._track(case)
            except (RecordError, ValueError) as exc:
                self._current = None
                self._gui_metrics.content = f"**Cannot replay {label}:** {exc}"
                return
            self._current = case.key
            self.replay_t = float(np.clip(self.replay_t, track.t0, track.t1))
            rec = track.record
            step = float(np.median(np.diff(rec.t))) if len(rec) > 1 else 0.05
            self._gui_time.min = track.t0
            self._gui_time.max = max(track.t1, track.t0 + step)
            self._gui_time.step = step
            self._gui_time.value = self.replay_t
            self._show_metrics(case, rec)
            self._show_safety(case, track)
            if self._ghost_choice().startswith("decoupled"):
                self._on_ghost()  # the decoupled ghost follows the case
            self._update_table()
            self._force_lines()

    # ------------------------------------------------------------------ ghost
    def _ghost_choice(self) -> str:
        return str(self._gui_ghost.value)

    def _on_ghost(self) -> None:
        """Prepare the ghost the "Ghost" menu names (computing a decoupled run if needed)."""
        with self._lock:
            choice = self._ghost_choice()
            self._ghost_key = None
            if choice == "none" or self._current is None:
                pass
            elif choice in DECOUPLED_LABELS.values():
                plant = next(p for p, v in DECOUPLED_LABELS.items() if v == choice)
                case = next(c for c in self.results.cases if c.key == self._current)
                key = f"{case.key}\x00decoupled:{plant}"
                stored = self._stored_decoupled(case, plant)
                if stored is not None:  # the folder has it (a compare folder's joint runs)
                    key = stored.key
                    if key not in self._ghost_tracks:
                        self._track(stored, ghost=True)
                elif key not in self._ghost_tracks:
                    if self._decoupled is None:
                        self._gui_metrics.content += (
                            f"\n\n**No decoupled ghost:** the folder holds no {plant} runs of "
                            "this case's parameters"
                        )
                        return
                    self._set_status(f"*computing the decoupled run ({plant}) ...*")
                    try:
                        rec = self._decoupled(case.record(), plant)
                        self._ghost_tracks[key] = RecordTrack(rec, self._ghost_poser)
                    except Exception as exc:  # shown to the user in the panel
                        self._gui_metrics.content += f"\n\n**No decoupled ghost:** {exc}"
                        return
                self._ghost_key = key
            else:
                case = self._case(choice)
                try:
                    self._track(case, ghost=True)
                except (RecordError, ValueError) as exc:
                    self._set_status(f"**Cannot show ghost {choice}:** {exc}")
                    return
                self._ghost_key = case.key
            self._update_table()
            self._force_lines()

    def _stored_decoupled(self, case: Case, plant: str) -> Case | None:
        """The folder's joined decoupled case of ``case`` on ``plant``, if it holds one."""
        same = {k: v for k, v in case.params.items() if k not in ("plant", "joint")}
        for c in self.results.cases:
            if c.parts and c.params.get("plant") == plant:
                if {k: v for k, v in c.params.items() if k not in ("plant", "joint")} == same:
                    return c
        return None

    # ------------------------------------------------------------------ panels
    def _show_metrics(self, case: Case, record: RunRecord) -> None:
        """Fill the metrics panel: the case's window, then :func:`twin.metrics.summary` over it."""
        win = case.window
        head = f"**{case.label}** — window: **{win.label}**"
        if "q_ref" not in record or "q_meas" not in record:
            self.metrics_shown = {}
            self._gui_metrics.content = head + "\n\n*metrics need channels q_ref and q_meas*"
            return
        try:
            m = window_metrics(record, win)
        except (ValueError, KeyError) as exc:
            self.metrics_shown = {}
            self._gui_metrics.content = f"{head}\n\n*no metrics over this window: {exc}*"
            return
        self.metrics_shown = m
        self._gui_metrics.content = head + "\n\n" + _metrics_table(m) + _stored_check(case, m)

    def _show_safety(self, case: Case, track: RecordTrack) -> None:
        """The case's violations in the panel, on the timeline and as markers on the path."""
        for h in self._markers:
            h.remove()
        self._markers.clear()
        vs = case.violations
        marks: list[tuple[float, str]] = [(track.t0, f"{track.t0:g}"), (track.t1, f"{track.t1:g}")]
        if case.window.start > track.t0:
            marks.append((case.window.start, "▸"))  # the scoring window starts
        for v in vs:
            if v.first_time_s is not None and track.t0 <= v.first_time_s <= track.t1:
                marks.append((v.first_time_s, "⚠"))
        from twin.visual.overlay import record_events

        for e in record_events(track.record):  # fault onsets and the supervisor's trip
            if track.t0 <= e.time_s <= track.t1:
                marks.append((e.time_s, "⚡" if e.kind == "fault" else "⛔"))
        self._set_marks(marks)
        self.timeline_marks = tuple(marks)
        if case.safety is None:
            self._gui_safety.content = "*no safety report stored with this run*"
        elif not vs:
            valid = case.safety.get("valid")
            self._gui_safety.content = "no limit violated" + (
                "" if valid is not False else " (marked invalid)"
            )
        else:
            self._gui_safety.content = _violations_markdown(vs, case.safety)
        if track.site >= 0:
            for i, v in enumerate(vs):
                if v.first_time_s is None:
                    continue
                self._poser.set_joint_angles(track.q_at(v.first_time_s))
                self._markers.append(
                    self.server.scene.add_icosphere(
                        f"/safety/violation{i}",
                        radius=0.008,
                        color=COLOURS["violation"],
                        position=tuple(self._poser.data.site_xpos[track.site]),
                    )
                )

    def _set_marks(self, marks: list[tuple[float, str]]) -> None:
        from viser._gui_api import _build_slider_marks

        self._gui_time._marks = _build_slider_marks(tuple(sorted(marks)))  # type: ignore[attr-defined]

    def _update_table(self) -> None:
        """The case table: varying parameters, the chosen metric, status, violations."""
        if not hasattr(self, "_gui_table"):
            return
        self._gui_table.content = self.case_table()

    def case_table(self) -> str:
        """The case table as Markdown (what the "Cases" panel shows)."""
        cases = self.results.cases
        if not cases:
            return "*no cases*"
        metric = str(self._gui_metric.value)
        params = self.results.varying_params
        ghost = self._ghost_key
        cols = ["", *params, metric, "status", "safety"]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for c in cases[:TABLE_ROWS]:
            mark = "▶" if c.key == self._current else ("◆" if c.key == ghost else "")
            v = metric_value(c, metric)
            vals = [_cell(c.params.get(p, "")) for p in params]
            n = len(c.violations)
            safety = "–" if c.safety is None else (f"⚠ {n}" if n else "ok")
            lines.append(
                "| "
                + " | ".join([mark, *vals, f"{v:.4g}" if np.isfinite(v) else "–", c.status, safety])
                + " |"
            )
        if len(cases) > TABLE_ROWS:
            lines.append(f"\n*... and {len(cases) - TABLE_ROWS} more cases (all in the Case menu)*")
        return "\n".join(lines)

    # ------------------------------------------------------------------ live simulation
    def live_settings(self) -> dict[str, Any]:
        """The live-mode settings from the GUI (SI units)."""
        return {
            "controller": str(self._gui_ctrl.value),
            "xc": float(self._gui_xc.value),
            "yc": float(self._gui_yc.value),
            "a": float(self._gui_a.value),
            "b": float(self._gui_b.value),
            "omega": float(self._gui_omega.value),
            "payload": float(self._gui_payload.value),
            "duration": float(self._gui_live_duration.value),
        }

    def _new_live(self, s: dict[str, Any]) -> LiveRun:
        """A live run with settings ``s`` (:meth:`live_settings`); sets its reference path.

        The loop is built by the factory handed in for ``s["controller"]``
        (:data:`ControllerFactory`); the viewer only steps and draws it.
        """
        loop = self.controllers[s["controller"]]({**s, "Ts": self.Ts})
        loop.meta["live"] = {"controller": s["controller"], **s}
        plant, reference = loop.plant, loop.reference
        run = LiveRun(loop, speed=parse_speed(str(self._gui_live_speed.value)))
        # the reference path over one lap, through the same kinematics as the robot
        period = 2 * np.pi / abs(s["omega"]) if s["omega"] else 1.0
        ts = np.linspace(0.0, period, 241)
        q = reference.joint(ts)
        pts = np.empty((len(ts), 3))
        for i, qi in enumerate(q):
            self._ghost_poser.set_joint_angles(qi)
            pts[i] = self._ghost_poser.data.site_xpos[self._handle_site]
        self._live_path = pts
        self._live_plant = plant
        self._live_reference = reference
        return run

    def start_live(self) -> None:
        """Start (or resume) live simulation with the GUI's settings."""
        from twin.loop import TimingError

        with self._lock:
            self.set_mode("Live")
            if not self.controllers:
                self._gui_live.content = (
                    "**Cannot start:** no controllers were handed in (`rehabtwin view` hands in "
                    "the registry's; `TwinViewer(controllers=...)`)"
                )
                return
            s = self.live_settings()
            if self.live is None or self._live_settings != s or self.live.error or self.live.done:
                if self.live is not None:
                    self.live.close()
                try:
                    self.live = self._new_live(s)
                except (ValueError, KeyError, TimingError) as exc:
                    self.live = None
                    self._gui_live.content = f"**Cannot start:** {exc}"
                    return
                self._live_settings = s
                self._live_trail.clear()
                self._live_last_t = -1.0
            self._gui_live.content = ""
            self.live.start()
            self._force_lines()

    def stop_live(self) -> None:
        """Pause live simulation."""
        with self._lock:
            if self.live is not None:
                self.live.pause()

    @property
    def live_running(self) -> bool:
        """Whether the live run is advancing."""
        return self.live is not None and self.live.running

    def set_live_speed(self, value: str) -> None:
        """Set the live speed factor (a label of :data:`twin.visual.live.LIVE_SPEEDS`)."""
        factor = parse_speed(value)
        if self._gui_live_speed.value != value:
            self._gui_live_speed.value = value
        if self.live is not None:
            self.live.speed = factor

    def reset_live(self) -> None:
        """Discard the live run (the next start begins at t = 0)."""
        with self._lock:
            if self.live is not None:
                self.live.close()
            self.live = None
            self._live_trail.clear()
            self._gui_live.content = ""
            self._force_lines()

    def keep_live(self) -> Case | None:
        """Add the live run so far as a replay case (``"live N"``); returns it."""
        with self._lock:
            if self.live is None or self.live.loop.k < 2:
                self._gui_live.content = "*nothing to keep: run the live simulation first*"
                return None
            rec = self.live.record()
            n = 1 + sum(c.label.startswith("live ") for c in self.results.cases)
            s = self._live_settings
            case = self.add_run(f"live {n} ({s['controller']}, {s['payload']:g} kg)", rec)
            self._gui_live.content = f"kept as replay case *{case.label}*"
            return case

    # ------------------------------------------------------------------ frame loop
    def _run(self) -> None:
        period = 1.0 / self.fps
        next_t = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            self._push_frame(now)
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.perf_counter()  # fell behind: do not try to catch up

    def _push_frame(self, now: float) -> None:
        """Advance the replay by one frame (or read the live pose) and push it to every client."""
        with self._lock:
            dt = 0.0 if self._last_frame is None else now - self._last_frame
            self._last_frame = now
            lines_due = now - self._last_lines >= 0.1
            plots_due = now - self._last_plots >= 0.25
            with self.server.atomic():
                if self.mode == "Live" and self.live is not None:
                    self._frame_live(now, lines_due, plots_due)
                elif self.mode == "Manual":
                    self._frame_manual(lines_due)
                else:
                    self._frame_replay(dt, now, lines_due, plots_due)
            if lines_due:
                self._last_lines = now
            if plots_due:
                self._last_plots = now
            self.frames_pushed += 1
        self.server.flush()

    def _frame_replay(self, dt: float, now: float, lines_due: bool, plots_due: bool) -> None:
        if self._current is None:
            self.robot.sync(self._poser.data)
            self.ghost.visible = False
            return
        track = self._tracks[self._current]
        if self.playing:
            self.replay_t += dt * self.speed
            if self.replay_t > track.t1:
                if self.loop_replay:
                    self.replay_t = track.t0 + (self.replay_t - track.t0) % max(
                        track.t1 - track.t0, 1e-9
                    )
                else:
                    self.replay_t = track.t1
                    self._set_playing(False)
        t = self.replay_t
        key = self._ghost_key
        gtrack = self._ghost_tracks.get(key) if key else None
        show_ghost = gtrack is not None and bool(self._gui_show_ghost.value)
        if show_ghost:
            gtrack.pose(t)
            self.ghost.sync(self._ghost_poser.data)
        self.ghost.visible = show_ghost
        track.pose(t)
        self.robot.sync(self._poser.data)
        if now - self._last_slider >= 0.1:
            self._gui_time.value = round(t / self._gui_time.step) * self._gui_time.step
            self._last_slider = now
        if lines_due:
            ref = track.reference if track.reference is not None else np.zeros((0, 3))
            self._set_lines(
                ref,
                track.trail_until(t),
                gtrack.trail_until(t) if show_ghost else np.zeros((0, 3)),
            )
            label = self._case_label(self._current)
            ghost = f"; ghost {self._ghost_choice()}" if show_ghost else ""
            self._set_status(f"**Replay** `{label}`{ghost} — t = {t:.2f} s, x{self.speed:g}")
        if plots_due:
            rec = track.record
            sel = (rec.t <= t) & (rec.t >= t - 10.0)
            if sel.sum() >= 2 and "q_ref" in rec:
                q = rec["q_meas"] if "q_meas" in rec else rec[track.channel]
                err = rad_to_deg(rec["q_ref"][sel] - q[sel])
                pwm = rec["pwm"][sel] if "pwm" in rec else np.zeros_like(err)
                self._set_plots(rec.t[sel], err, pwm)

    def _case_label(self, key: str) -> str:
        return next((c.label for c in self.results.cases if c.key == key), key)

    def _frame_live(self, now: float, lines_due: bool, plots_due: bool) -> None:
        live = self.live
        assert live is not None and self._live_plant is not None
        with live.lock:  # a consistent state: the worker steps between our reads otherwise
            t = live.t
            d = self._live_plant.data
            self.robot.sync(d)
            handle = d.site_xpos[self._handle_site].copy() if self._handle_site >= 0 else None
        if live.error is not None and "stopped" not in self._gui_live.content:
            self._gui_live.content = f"**Simulation stopped:** {live.error}"
        show_ghost = bool(self._gui_show_ghost.value)
        if show_ghost:  # the ghost is the reference pose
            q = np.asarray(self._live_reference.joint(np.array([t]))[0], dtype=float)
            self._ghost_poser.set_joint_angles(q)
            self.ghost.sync(self._ghost_poser.data)
        self.ghost.visible = show_ghost
        if handle is not None and (t != self._live_last_t or not self._live_trail):
            # a point per frame that moved the robot: a stopped run keeps its trail
            self._live_trail.append(handle)
            self._live_last_t = t
        if lines_due:
            trail = np.array(self._live_trail) if self._live_trail else np.zeros((0, 3))
            self._set_lines(self._live_path, trail, np.zeros((0, 3)))
            state = "running" if live.running else ("finished" if live.done else "stopped")
            speed = "max" if math.isinf(live.speed) else f"x{live.speed:g}"
            rate = live.measured_rate()
            measured = f", measured x{rate:.2f}" if live.running and np.isfinite(rate) else ""
            controller = self._live_settings["controller"]
            self._set_status(
                f"**Live** ({state}) `{controller}` — t = {t:.2f} s, {speed}{measured}"
            )
        if plots_due and len(live.log) >= 2:
            with live.lock:
                log = list(live.log)
            t_log = np.array([e[0] for e in log])
            err = rad_to_deg(np.array([e[1] - e[2] for e in log]))
            pwm = np.array([e[3] if e[3] is not None else np.zeros(err.shape[1]) for e in log])
            self._set_plots(t_log, err, pwm)
            rms = np.sqrt(np.mean(err**2, axis=0))
            if live.error is None:
                self._gui_live.content = "RMS error, last 10 s: " + ", ".join(
                    f"{n} {v:.3f} deg" for n, v in zip(self.joint_names, rms, strict=True)
                )

    def _frame_manual(self, lines_due: bool) -> None:
        q = deg_to_rad([float(h.value) for h in self._gui_joints])
        self._poser.set_joint_angles(q)
        self.robot.sync(self._poser.data)
        self.ghost.visible = False
        if lines_due:
            self._set_lines(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
            if self._handle_site >= 0:
                x, y = self._poser.handle_xy() * 1e3
                self._gui_handle.content = f"Handle at x = {x:.1f} mm, y = {y:.1f} mm"
            self._set_status("**Manual** — joint sliders pose the robot")

    def _set_lines(
        self,
        reference: NDArray[np.float64],
        trail: NDArray[np.float64],
        ghost_trail: NDArray[np.float64],
    ) -> None:
        self._reference_line.points = segments(reference)
        self._reference_line.visible = bool(self._gui_show_ref.value) and len(reference) > 1
        self._trail_line.points = segments(trail)
        self._trail_line.visible = bool(self._gui_show_trail.value) and len(trail) > 1
        self._ghost_line.points = segments(ghost_trail)
        self._ghost_line.visible = bool(self._gui_show_trail.value) and len(ghost_trail) > 1

    def _set_plots(
        self, t: NDArray[np.float64], err: NDArray[np.float64], pwm: NDArray[np.float64]
    ) -> None:
        self._gui_plot_e.data = (t, *np.asarray(err, dtype=float).T)
        self._gui_plot_u.data = (t, *np.asarray(pwm, dtype=float).T)


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v).replace("|", "/")


def _default_metric(results: ResultSet, metrics: tuple[str, ...]) -> str:
    """The handle RMS error where every scored case has it, else the q1 joint RMSE."""
    scored = [flatten_metrics(c.metrics) for c in results.cases if c.metrics]
    for name in ("handle_error_mm.rms_mm", "joint_rmse_deg.q1"):
        if name in metrics and all(name in m for m in scored):
            return name
    return metrics[0]


def _metrics_table(m: Mapping[str, Any]) -> str:
    """A :func:`twin.metrics.summary` dict as a small Markdown table."""
    rows = [f"| RMSE {n} | {v:.3f} deg |" for n, v in m["joint_rmse_deg"].items()]
    rows += [f"| max error {n} | {v:.3f} deg |" for n, v in m["joint_max_error_deg"].items()]
    if "handle_error_mm" in m:
        h = m["handle_error_mm"]
        rows.append(f"| handle RMS / max | {h['rms_mm']:.3f} / {h['max_mm']:.3f} mm |")
    if "max_abs_pwm" in m:
        rows.append(f"| max abs PWM | {m['max_abs_pwm']:.0f} counts |")
    if "saturated_fraction" in m:
        rows.append(f"| PWM saturated | {100 * m['saturated_fraction']:.1f} % of ticks |")
    if "peak_current_a" in m:
        rows.append(f"| peak current | {m['peak_current_a']:.2f} A |")
    return "| metric | value |\n|---|---|\n" + "\n".join(rows)


def _stored_check(case: Case, shown: Mapping[str, Any]) -> str:
    """A line saying whether the shown numbers equal the metrics stored with the run."""
    stored = flatten_metrics(case.metrics)
    here = flatten_metrics(shown)
    common = [k for k in here if k in stored and not k.endswith("start_s")]
    if not common:
        return ""
    bad = [k for k in common if not math.isclose(here[k], stored[k], rel_tol=1e-9, abs_tol=1e-12)]
    if bad:
        return "\n\n**differs from the stored metrics:** " + ", ".join(
            f"{k} {here[k]:.4g} vs {stored[k]:.4g}" for k in bad[:4]
        )
    return f"\n\n*= the stored metrics of the run ({len(common)} values)*"


def _violations_markdown(vs: tuple[Violation, ...], report: Mapping[str, Any]) -> str:
    head = "**INVALID run** — " if report.get("valid") is False else ""
    return (
        head
        + f"⚠ {len(vs)} limit(s) violated (⚠ on the time slider, red dots on the path):\n\n"
        + "\n".join(f"- {v.text}" for v in vs)
    )
