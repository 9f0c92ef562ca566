"""A Viser web viewer of the twin: replay of saved runs, live simulation, manual posing.

The robot is built from the MJCF: every visible geom is converted to a mesh by
:func:`twin.visual.geometry.geom_to_mesh` and attached under one scene node per body, so a pose
update
moves one node per moving body (mjlab-style :class:`SceneSink`: ``setup`` / ``sync`` / ``close``).
Each frame's updates (robot, ghost, lines, time slider) are batched inside ``server.atomic()`` and
flushed at the frame rate (30 frames/s by default).

Three modes share the scene:

* **Replay** — a saved :class:`twin.record.RunRecord` with play/pause, speed, a time slider, a
  second run as a translucent ghost (e.g. the decoupled prediction over the coupled run), the
  reference path and the handle trail as lines, its metrics, and plots of joint error and PWM.
* **Live** — the coupled twin simulated in real time along an ellipse (Eq. 40; centre, semi-axes
  and rate editable) with a payload, under a controller chosen from the factories handed in
  (:data:`ControllerFactory`; ``twin`` never imports ``controllers``): start / stop / reset; the
  ghost shows the reference pose; live plots of joint error and PWM.
* **Manual** — joint sliders (deg) pose the robot; the handle position is shown.

The server listens on 127.0.0.1 by default (``host="0.0.0.0"`` exposes it) on a free port unless
one is given.  GUI events that clients send are recorded in :attr:`TwinViewer.events`.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray

from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import steps_per_tick
from twin.metrics import summary
from twin.plant import MujocoPlant, SimulationError
from twin.protocols import Controller, Plant
from twin.record import RunRecord
from twin.units import deg_to_rad, rad_to_deg
from twin.visual.geometry import body_visuals
from twin.visual.render import RecordTrack

__all__ = [
    "ControllerFactory",
    "GuiEventRecord",
    "LiveSession",
    "SceneSink",
    "TwinViewer",
    "ViserRobot",
]

#: Builds a controller: ``factory(Ts, plant, reference)`` with the control period ``Ts`` (s), the
#: plant it will drive and the reference it will track (a PDC with preview needs it).
ControllerFactory = Callable[[float, Plant, Any], Controller]

SPEEDS: tuple[str, ...] = ("x0.25", "x0.5", "x1", "x2", "x5", "x10", "x20", "x50")
MODES: tuple[str, ...] = ("Replay", "Live", "Manual")
#: How many client GUI events :attr:`TwinViewer.events` keeps.
EVENT_HISTORY: int = 10_000


class SceneSink(Protocol):
    """Where a MuJoCo model's poses go (mjlab-style viewer protocol)."""

    def setup(self) -> None:
        """Create the scene objects."""
        ...

    def sync(self, data: mujoco.MjData) -> None:
        """Show the pose of ``data`` (body positions and orientations)."""
        ...

    def close(self) -> None:
        """Remove the scene objects."""
        ...


def _rgb255(rgba: NDArray[np.float64]) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(np.clip(c, 0, 1))) for c in rgba[:3])
    return (r, g, b)


class ViserRobot:
    """A MuJoCo model's visible geoms in a Viser scene, one frame node per body.

    Parameters
    ----------
    server : viser.ViserServer
        The server.
    model : mujoco.MjModel
        The model; its visible geoms (groups 0-2) are meshed once in :meth:`setup`.
    root : str
        Scene-tree prefix (e.g. ``"/robot"``, ``"/ghost"``).
    rgba : tuple of 4 floats, optional
        One colour and opacity for every geom (a ghost); default the geoms' own colours.
    moving_only : bool
        Skip the static bodies (world and welded to it), e.g. for a ghost.
    resolution : int
        Tessellation of curved geoms (see :func:`twin.visual.geometry.geom_to_mesh`).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        *,
        root: str = "/robot",
        rgba: tuple[float, float, float, float] | None = None,
        moving_only: bool = False,
        resolution: int = 24,
    ) -> None:
        self.server = server
        self.model = model
        self.root = root
        self.rgba = rgba
        self.moving_only = moving_only
        self.resolution = resolution
        self._frames: dict[int, Any] = {}
        self._handles: list[Any] = []
        self._moving: list[int] = []
        self._visible = True

    def setup(self) -> None:
        """Mesh the geoms and add them under ``root/<body>`` (planes become grids)."""
        m = self.model
        weld = m.body_weldid
        planes = (int(mujoco.mjtGeom.mjGEOM_PLANE),)  # drawn as grid lines by _add_planes
        for vis in body_visuals(m, resolution=self.resolution, skip_types=planes):
            moving = bool(weld[vis.body_id] != 0)
            if self.moving_only and not moving:
                continue
            frame = self.server.scene.add_frame(f"{self.root}/{vis.name}", show_axes=False)
            self._frames[vis.body_id] = frame
            if moving:
                self._moving.append(vis.body_id)
            for i, (mesh, rgba) in enumerate(vis.parts):
                colour = rgba if self.rgba is None else np.asarray(self.rgba)
                opacity = float(colour[3]) if colour[3] < 1 else None
                self._handles.append(
                    self.server.scene.add_mesh_simple(
                        f"{self.root}/{vis.name}/part{i}",
                        mesh.vertices.astype(np.float32),
                        mesh.faces.astype(np.uint32),
                        color=_rgb255(colour),
                        opacity=opacity,
                        flat_shading=False,
                        side="double",
                        cast_shadow=self.rgba is None,
                        receive_shadow=self.rgba is None,
                    )
                )
        data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, data)
        if not self.moving_only:
            self._add_planes(data)
        for b, frame in self._frames.items():  # static bodies placed once
            frame.position = data.xpos[b]
            frame.wxyz = data.xquat[b]

    def _add_planes(self, data: mujoco.MjData) -> None:
        """Draw plane geoms, placed as in ``data``, as grid lines every 5 cm (no filled surface).

        A filled floor is fill-rate bound: filling the view, Viser's shader grid or even one
        quad in its standard material drops a software-WebGL browser (headless Chromium with
        SwiftShader) to 1-10 frames/s; thin lines keep it near 60.
        """
        m = self.model
        extent = float(m.stat.extent)
        step = 0.05
        for g in range(m.ngeom):
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE or m.geom_group[g] > 2:
                continue
            size = m.geom_size[g]
            hx = float(size[0]) if size[0] > 0 else extent
            hy = float(size[1]) if size[1] > 0 else extent
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
            nx, ny = np.floor(hx / step), np.floor(hy / step)
            xs = np.arange(-nx, nx + 1) * step
            ys = np.arange(-ny, ny + 1) * step
            seg = [[[x, -hy, 0], [x, hy, 0]] for x in xs] + [[[-hx, y, 0], [hx, y, 0]] for y in ys]
            self._handles.append(
                self.server.scene.add_line_segments(
                    f"{self.root}/plane{g}_grid",
                    np.asarray(seg, dtype=np.float32),
                    (170, 178, 190),
                    thickness=1.0,
                    thickness_units="screen",
                    position=data.geom_xpos[g],
                    wxyz=quat,
                )
            )

    @property
    def moving_bodies(self) -> tuple[int, ...]:
        """Ids of the bodies :meth:`sync` moves."""
        return tuple(self._moving)

    def sync(self, data: mujoco.MjData) -> None:
        """Set the moving bodies' poses from ``data`` (call inside ``server.atomic()``)."""
        for b in self._moving:
            frame = self._frames[b]
            frame.position = data.xpos[b]
            frame.wxyz = data.xquat[b]

    @property
    def visible(self) -> bool:
        """Whether the robot is shown."""
        return self._visible

    @visible.setter
    def visible(self, value: bool) -> None:
        if bool(value) != self._visible:
            self._visible = bool(value)
            for frame in self._frames.values():
                frame.visible = self._visible

    def close(self) -> None:
        """Remove every scene object this robot added."""
        for h in [*self._handles, *self._frames.values()]:
            h.remove()
        self._handles.clear()
        self._frames.clear()
        self._moving.clear()


def _plot_series(joint_names: tuple[str, ...], unit: str) -> tuple[dict[str, Any], ...]:
    """uPlot series: the time axis, then one line per joint (the colours repeat beyond three)."""
    colours = itertools.cycle(("#d62728", "#1f77b4", "#2ca02c"))
    per_joint = (
        {"label": f"{n} {unit}", "stroke": c, "width": 1.5}
        for n, c in zip(joint_names, colours, strict=False)
    )
    return ({"label": "t (s)"}, *per_joint)


def _segments(points: NDArray[np.float64]) -> NDArray[np.float32]:
    """Polyline (n, 3) -> line segments (n - 1, 2, 3); a degenerate segment if n < 2."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        p = np.zeros((2, 3), dtype=np.float32) if len(p) == 0 else np.vstack([p, p])
    return np.stack([p[:-1], p[1:]], axis=1)


@dataclass(frozen=True)
class GuiEventRecord:
    """One GUI event a client sent: the control's label, its value and the server time (s)."""

    label: str
    value: Any
    time: float


@dataclass
class LiveSession:
    """A closed-loop run advanced incrementally (the viewer's live mode).

    Follows :func:`twin.loop.run_closed_loop` tick by tick: measure, compute, apply, then advance
    the physics ``Ts / timestep`` steps with the command held.

    Parameters
    ----------
    plant : MujocoPlant
        The twin (reset here to the reference's first pose).
    controller : Controller
        Any controller (protocol).
    reference : object
        ``joint(t) -> (n, n_joints)`` rad (e.g. :class:`twin.references.EllipseReference`).
    Ts : float
        Control period (s).
    history : float
        Seconds of error / PWM history kept for the plots.
    """

    plant: MujocoPlant
    controller: Controller
    reference: Any
    Ts: float
    history: float = 10.0
    k: int = 0
    error: str | None = None
    log: deque[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = field(init=False)
    nstep: int = field(init=False)

    def __post_init__(self) -> None:
        self.nstep = steps_per_tick(self.Ts, self.plant.timestep)
        self.log = deque(maxlen=max(2, round(self.history / self.Ts)))
        self.plant.reset(self.reference.joint(np.array([0.0]))[0])
        self.controller.reset()
        self.k = 0

    @property
    def t(self) -> float:
        """Run time (s) of the next tick, ``k Ts`` (as in the loop, not a running sum)."""
        return self.k * self.Ts

    def reference_q(self, t: float) -> NDArray[np.float64]:
        """Reference joint angles (rad) at ``t`` (s)."""
        return np.asarray(self.reference.joint(np.array([t]))[0], dtype=float)

    def advance_to(self, t_target: float, max_ticks: int = 200) -> int:
        """Run control ticks until the run time reaches ``t_target`` (s); returns ticks done."""
        done = 0
        while self.error is None and self.t + self.Ts <= t_target + 1e-12 and done < max_ticks:
            r = self.reference_q(self.t)
            y = self.plant.measure()
            u = np.asarray(self.controller.compute(self.t, y, r), dtype=float)
            self.plant.apply(u)
            self.log.append((self.t, r - y, u.copy()))
            try:
                self.plant.advance(self.nstep)
            except SimulationError as exc:
                self.error = str(exc)
                break
            self.k += 1
            done += 1
        return done


class TwinViewer:
    """The web viewer (see the module docstring).

    Parameters
    ----------
    runs : mapping of str to RunRecord, optional
        Saved runs to replay, by display name.
    scene : str
        The MuJoCo scene drawn and simulated (``"coupled"``).
    controllers : mapping of str to ControllerFactory, optional
        Controllers offered in live mode; default the twin's joint PID only.
    host : str
        Interface to listen on (default loopback only).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    fps : float
        Pose frames per second pushed to the clients.
    Ts : float
        Control period of live simulation (s); default the article's assumed period
        (:data:`twin.constants.ARTICLE_TS_ASSUMED_S`), which its controllers were designed for.
    verbose : bool
        Let Viser print its banner and connection log.
    """

    def __init__(
        self,
        runs: Mapping[str, RunRecord] | None = None,
        *,
        scene: str = "coupled",
        controllers: Mapping[str, ControllerFactory] | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        fps: float = 30.0,
        Ts: float = ARTICLE_TS_ASSUMED_S,
        verbose: bool = False,
    ) -> None:
        if not (math.isfinite(fps) and 1 <= fps <= 240):
            raise ValueError(f"fps must be in [1, 240] frames/s, got {fps!r}")
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port must be in [0, 65535] (0: a free port), got {port!r}")
        self.scene_name = scene
        self.fps = float(fps)
        self.Ts = float(Ts)
        self.controllers: dict[str, ControllerFactory] = dict(controllers or {})
        if not self.controllers:
            from controllers.pid import JointPID

            self.controllers["pid"] = lambda Ts, plant, reference: JointPID(
                Ts=Ts, n_joints=len(plant.joint_names)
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
        self._runs: dict[str, RunRecord] = {}
        self._tracks: dict[str, RecordTrack] = {}
        self._ghost_tracks: dict[str, RecordTrack] = {}
        for name, rec in (runs or {}).items():
            self.add_run(name, rec)

        self.server = viser.ViserServer(host=host, port=int(port), verbose=verbose)
        self.server.scene.set_up_direction("+z")
        self._set_initial_camera(self._poser.model)
        self.robot = ViserRobot(self.server, self._poser.model, root="/robot")
        self.robot.setup()
        self.ghost = ViserRobot(
            self.server,
            self._poser.model,
            root="/ghost",
            rgba=(0.35, 0.8, 1.0, 0.35),
            moving_only=True,
        )
        self.ghost.setup()
        self._reference_line, self._trail_line, self._ghost_line = (
            self.server.scene.add_line_segments(
                f"/paths/{name}",
                _segments(np.zeros((0, 3))),
                colour,
                thickness=thickness,
                thickness_units="screen",
            )
            for name, colour, thickness in (
                ("reference", (40, 200, 80), 3.0),
                ("trail", (255, 90, 25), 3.0),
                ("ghost_trail", (90, 200, 255), 2.0),
            )
        )
        self._handle_site = mujoco.mj_name2id(self._poser.model, mujoco.mjtObj.mjOBJ_SITE, "handle")

        # state
        self.mode = "Replay"
        self.playing = False
        self.replay_t = 0.0
        self.speed = 1.0
        self.loop_replay = True
        self.live: LiveSession | None = None
        self.live_running = False
        self._live_settings: dict[str, Any] = {}  # the settings self.live was started with
        self._live_path = np.zeros((0, 3))  # its reference handle path over one lap (m)
        self._live_wall: float | None = None
        self._live_trail: deque[NDArray[np.float64]] = deque(maxlen=600)
        self._last_frame: float | None = None
        self._last_lines = -1.0
        self._last_plots = -1.0
        self._last_slider = -1.0
        self._current: str | None = None
        self._build_gui()
        self._select_run(self.run_names[0] if self.run_names else None)
        self._push_frame(time.perf_counter())

    def _set_initial_camera(self, model: mujoco.MjModel) -> None:
        """Point the clients' camera like MuJoCo's free camera (``visual/global``, statistic)."""
        g = model.vis.global_
        az, el = deg_to_rad([g.azimuth, g.elevation])
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        look_at = np.asarray(model.stat.center, dtype=float)
        distance = float(model.stat.extent)
        self.server.initial_camera.look_at = look_at
        self.server.initial_camera.position = look_at - distance * forward
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    # ------------------------------------------------------------------ runs
    @property
    def run_names(self) -> tuple[str, ...]:
        """Names of the replayable runs."""
        return tuple(self._runs)

    def add_run(self, name: str, record: RunRecord) -> None:
        """Add a run to replay (its joints must be the scene's)."""
        with self._lock:
            self._tracks[name] = RecordTrack(record, self._poser)
            self._ghost_tracks[name] = RecordTrack(record, self._ghost_poser)
            self._runs[name] = record
        if hasattr(self, "_gui_run"):
            self._gui_run.options = self.run_names
            self._gui_ghost.options = ("none", *self.run_names)

    def select_run(self, name: str, ghost: str | None = None) -> None:
        """Show run ``name`` (and ``ghost`` as the ghost run; ``None`` keeps the current one)."""
        if name not in self._runs:
            raise KeyError(f"unknown run {name!r}; runs: {list(self._runs)}")
        if ghost is not None and ghost != "none" and ghost not in self._runs:
            raise KeyError(f"unknown ghost run {ghost!r}; runs: {list(self._runs)} or 'none'")
        self._gui_run.value = name  # triggers the GUI callbacks
        if ghost is not None:
            self._gui_ghost.value = ghost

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
        """Stop the frame thread and the server."""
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
            self._gui_run = gui.add_dropdown("Run", names, initial_value=names[0])
            self._gui_ghost = gui.add_dropdown(
                "Ghost run", ("none", *self.run_names), initial_value="none"
            )
            self._gui_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self._gui_speed = gui.add_dropdown("Speed", SPEEDS, initial_value="x1")
            self._gui_time = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=0.05, initial_value=0
            )
            self._gui_loop = gui.add_checkbox("Loop", True)

        with gui.add_folder("Plots"):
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

        with gui.add_folder("Run metrics"):
            self._gui_metrics = gui.add_markdown("")

        with gui.add_folder("Show"):
            self._gui_show_ghost = gui.add_checkbox("Show ghost", True)
            self._gui_show_ref = gui.add_checkbox("Show reference", True)
            self._gui_show_trail = gui.add_checkbox("Show trail", True)

        with gui.add_folder("Live simulation", expand_by_default=False):
            from twin.references import EllipseReference

            ref = EllipseReference()
            self._gui_ctrl = gui.add_dropdown(
                "Controller", tuple(self.controllers), initial_value=next(iter(self.controllers))
            )
            self._gui_xc = gui.add_number("Centre x (m)", ref.xc, step=0.005)
            self._gui_yc = gui.add_number("Centre y (m)", ref.yc, step=0.005)
            self._gui_a = gui.add_number("Semi-axis a (m)", ref.a, min=0.0, step=0.005)
            self._gui_b = gui.add_number("Semi-axis b (m)", ref.b, min=0.0, step=0.005)
            self._gui_omega = gui.add_number("Rate (rad/s)", ref.omega, step=0.1)
            self._gui_payload = gui.add_number("Payload (kg)", 0.0, min=0.0, max=10.0, step=0.1)
            self._gui_start = gui.add_button("Start", icon=viser.Icon.PLAYER_PLAY)
            self._gui_stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_PAUSE)
            self._gui_reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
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
        self._gui_run.on_update(rec("Run"))
        self._gui_run.on_update(lambda e: self._select_run(self._gui_run.value))
        self._gui_ghost.on_update(rec("Ghost run"))
        self._gui_ghost.on_update(lambda e: self._force_lines())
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
        ):
            h.on_update(rec(label))
        self._gui_start.on_click(rec("Start"))
        self._gui_start.on_click(lambda e: self.start_live())
        self._gui_stop.on_click(rec("Stop"))
        self._gui_stop.on_click(lambda e: self.stop_live())
        self._gui_reset.on_click(rec("Reset"))
        self._gui_reset.on_click(lambda e: self.reset_live())
        for h in self._gui_joints:
            h.on_update(rec(h.label))
            h.on_update(self._on_joint_slider)

    # ------------------------------------------------------------------ GUI actions
    def _set_status(self, text: str) -> None:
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
            if mode != "Live":
                self.live_running = False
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
            if not self._runs:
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

    def _select_run(self, name: str | None) -> None:
        with self._lock:
            if name is None or name not in self._runs:
                self._current = None
                self._gui_metrics.content = ""
                return
            self._current = name
            track = self._tracks[name]
            self.replay_t = track.t0
            step = float(np.median(np.diff(track.record.t))) if len(track.record) > 1 else 0.05
            self._gui_time.min = track.t0
            self._gui_time.max = max(track.t1, track.t0 + step)
            self._gui_time.step = step
            self._gui_time.value = track.t0
            self._gui_metrics.content = _metrics_markdown(track.record)
            self._force_lines()

    @property
    def _ghost(self) -> str | None:
        """The ghost run's name (the "Ghost run" dropdown), ``None`` for none."""
        name = str(self._gui_ghost.value)
        return None if name == "none" else name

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
        }

    def _new_session(self, s: dict[str, Any]) -> LiveSession:
        """A live session with settings ``s`` (:meth:`live_settings`); sets its reference path."""
        from twin.config import PayloadConfig, TwinConfig
        from twin.references import EllipseReference

        reference = EllipseReference(a=s["a"], b=s["b"], xc=s["xc"], yc=s["yc"], omega=s["omega"])
        plant = MujocoPlant.from_scene(
            self.scene_name, TwinConfig(payload=PayloadConfig(mass=s["payload"]))
        )
        controller = self.controllers[s["controller"]](self.Ts, plant, reference)
        session = LiveSession(plant, controller, reference, self.Ts)
        # the reference path over one lap, through the same kinematics as the robot
        period = 2 * np.pi / abs(s["omega"]) if s["omega"] else 1.0
        ts = np.linspace(0.0, period, 241)
        q = reference.joint(ts)
        pts = np.empty((len(ts), 3))
        for i, qi in enumerate(q):
            self._ghost_poser.set_joint_angles(qi)
            pts[i] = self._ghost_poser.data.site_xpos[self._handle_site]
        self._live_path = pts
        return session

    def start_live(self) -> None:
        """Start (or resume) live simulation with the GUI's settings."""
        with self._lock:
            self.set_mode("Live")
            s = self.live_settings()
            if self.live is None or self._live_settings != s or self.live.error:
                try:
                    self.live = self._new_session(s)
                except (ValueError, KeyError) as exc:
                    self.live = None
                    self._gui_live.content = f"**Cannot start:** {exc}"
                    return
                self._live_settings = s
                self._live_trail.clear()
            self._live_wall = None
            self.live_running = True
            self._force_lines()

    def stop_live(self) -> None:
        """Pause live simulation."""
        with self._lock:
            self.live_running = False

    def reset_live(self) -> None:
        """Discard the live session (the next start begins at t = 0)."""
        with self._lock:
            self.live_running = False
            self.live = None
            self._live_trail.clear()
            self._gui_live.content = ""
            self._force_lines()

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
        """Advance the active mode by one frame and push its pose to every client."""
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
        gtrack = self._ghost_tracks.get(self._ghost) if self._ghost else None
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
            self._set_status(f"**Replay** `{self._current}` — t = {t:.2f} s, x{self.speed:g}")
        if plots_due:
            rec = track.record
            sel = (rec.t <= t) & (rec.t >= t - 10.0)
            if sel.sum() >= 2 and "q_ref" in rec:
                q = rec["q_meas"] if "q_meas" in rec else rec[track.channel]
                err = rad_to_deg(rec["q_ref"][sel] - q[sel])
                pwm = rec["pwm"][sel] if "pwm" in rec else np.zeros_like(err)
                self._set_plots(rec.t[sel], err, pwm)

    def _frame_live(self, now: float, lines_due: bool, plots_due: bool) -> None:
        live = self.live
        assert live is not None
        ticks = 0
        if self.live_running and live.error is None:
            if self._live_wall is None:
                self._live_wall = now - live.t
            ticks = live.advance_to(now - self._live_wall)
            if live.error is not None:
                self.live_running = False
                self._gui_live.content = f"**Simulation stopped:** {live.error}"
        d = live.plant.data
        self.robot.sync(d)
        show_ghost = bool(self._gui_show_ghost.value)
        if show_ghost:  # the ghost is the reference pose
            self._ghost_poser.set_joint_angles(live.reference_q(live.t))
            self.ghost.sync(self._ghost_poser.data)
        self.ghost.visible = show_ghost
        if self._handle_site >= 0 and (ticks or not self._live_trail):
            # a point per frame that moved the robot: a stopped run keeps its trail
            self._live_trail.append(d.site_xpos[self._handle_site].copy())
        if lines_due:
            trail = np.array(self._live_trail) if self._live_trail else np.zeros((0, 3))
            self._set_lines(self._live_path, trail, np.zeros((0, 3)))
            state = "running" if self.live_running else "stopped"
            controller = self._live_settings["controller"]
            self._set_status(f"**Live** ({state}) `{controller}` — t = {live.t:.2f} s")
        if plots_due and len(live.log) >= 2:
            t = np.array([e[0] for e in live.log])
            err = rad_to_deg(np.array([e[1] for e in live.log]))
            pwm = np.array([e[2] for e in live.log])
            self._set_plots(t, err, pwm)
            rms = np.sqrt(np.mean(err**2, axis=0))
            self._gui_live.content = "RMS error over the plot window: " + ", ".join(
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
        self._reference_line.points = _segments(reference)
        self._reference_line.visible = bool(self._gui_show_ref.value) and len(reference) > 1
        self._trail_line.points = _segments(trail)
        self._trail_line.visible = bool(self._gui_show_trail.value) and len(trail) > 1
        self._ghost_line.points = _segments(ghost_trail)
        self._ghost_line.visible = bool(self._gui_show_trail.value) and len(ghost_trail) > 1

    def _set_plots(
        self, t: NDArray[np.float64], err: NDArray[np.float64], pwm: NDArray[np.float64]
    ) -> None:
        self._gui_plot_e.data = (t, *np.asarray(err, dtype=float).T)
        self._gui_plot_u.data = (t, *np.asarray(pwm, dtype=float).T)


def _metrics_markdown(record: RunRecord) -> str:
    """The run's metrics (:func:`twin.metrics.summary`) as a small Markdown table."""
    if "q_ref" not in record or "q_meas" not in record:
        return "*metrics need channels q_ref and q_meas*"
    m = summary(record)
    rows = [
        f"| RMSE {n} | {v:.3f} deg |"
        for n, v in m["joint_rmse_deg"].items()  # type: ignore[union-attr]
    ]
    rows += [
        f"| max error {n} | {v:.3f} deg |"
        for n, v in m["joint_max_error_deg"].items()  # type: ignore[union-attr]
    ]
    if "handle_error_mm" in m:
        h = m["handle_error_mm"]
        rows.append(f"| handle RMS / max | {h['rms_mm']:.2f} / {h['max_mm']:.2f} mm |")  # type: ignore[index]
    if "max_abs_pwm" in m:
        rows.append(f"| max abs PWM | {m['max_abs_pwm']:.0f} counts |")
    head = f"**{record.meta.get('controller', '?')}** on `{record.meta.get('scene', '?')}`, "
    head += f"{m['duration_s']:.2f} s\n\n| metric | value |\n|---|---|\n"
    return head + "\n".join(rows)
