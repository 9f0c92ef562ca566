"""What every viewer mode shares: the :class:`ViewerMode` protocol, the :class:`Frame` it draws,
and the :class:`ViewerScene` it draws into (the robot, the ghost, the paths, the patient's arm,
the status line, the plots and the "Show" switches).

A mode is handed what it shows — a result set of records (replay), loop factories built by the
one assembly (live), nothing but the scene (manual) — and never builds a plant or a controller
for a run; the shell (:class:`twin.visual.viewer.TwinViewer`) owns the server and the frame loop
and calls the active mode's :meth:`ViewerMode.on_frame` inside ``server.atomic()``.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray
from viser import uplot

from twin.batch import BatchedPlant
from twin.record import RunRecord
from twin.visual.scene import ViserRobot, segments
from twin.visual.viewer.patient import PatientOverlay

__all__ = [
    "COLOURS",
    "EVENT_HISTORY",
    "GHOST_INFLATE",
    "GHOST_OPACITY",
    "MODES",
    "ControllerFactory",
    "DecoupledFactory",
    "Frame",
    "GuiEventRecord",
    "ViewerMode",
    "ViewerScene",
]

#: Builds the live run of one named controller: ``factory(settings)`` returns a built
#: :class:`twin.loop.ClosedLoop` (plant, controller, reference and stages, assembled by whoever
#: hands the factory in: ``rehabtwin view`` hands in ``experiments.assemble``'s); ``settings``
#: are the live-mode settings in SI units: ``Ts`` (s), ``duration`` (s), the ellipse ``a``, ``b``,
#: ``xc``, ``yc`` (m) and ``omega`` (rad/s), the ``payload`` (kg), the ``patient`` profile name
#: (``"none"``: no arm) and the ``controller`` name.  The viewer draws ``loop.plant`` and shows
#: ``loop.reference``; ``twin`` assembles nothing.
ControllerFactory = Callable[[Mapping[str, Any]], Any]

#: The decoupled prediction of a coupled run: ``f(record, plant)`` with ``plant`` one of the
#: names handed in (``"bench"``, ``"ts"``), returning a record posable on the coupled robot.
DecoupledFactory = Callable[[RunRecord, str], RunRecord]

MODES: tuple[str, ...] = ("Replay", "Live", "Manual")
#: How many client GUI events :attr:`ViewerScene.events` keeps.
EVENT_HISTORY: int = 10_000

#: The colour key (RGB 0-255) of the overlays: the videos' key (``twin.visual.render``'s
#: ``REFERENCE_RGBA``, ``TRAIL_RGBA``, ``GHOST_RGBA``, ``VIOLATION_RGBA``), so a colour means
#: the same thing in a video and in the viewer.
COLOURS: dict[str, tuple[int, int, int]] = {
    "reference": (38, 217, 64),
    "trail": (255, 128, 13),
    "ghost": (199, 77, 255),
    "violation": (255, 31, 31),
    "force": (242, 64, 140),  # the videos' FORCE_RGBA: the robot's force on the patient's hand
}
#: Opacity of the ghost robot: clearly visible, the robot still seen through it.
GHOST_OPACITY: float = 0.6
#: The ghost's meshes are grown this much (m), so where it coincides with the robot it shows as
#: a violet skin rather than flickering with it (as the videos' ghost).
GHOST_INFLATE: float = 0.002


@dataclass(frozen=True)
class GuiEventRecord:
    """One GUI event a client sent: the control's label, its value and the server time (s)."""

    label: str
    value: Any
    time: float


@dataclass(frozen=True)
class Frame:
    """One display frame handed to :meth:`ViewerMode.on_frame`.

    Attributes
    ----------
    now : float
        Wall time of the frame (s, ``time.perf_counter``).
    dt : float
        Wall time since the previous frame (s; 0 for the first).
    lines_due, plots_due : bool
        Whether the paths and status line (every 0.1 s) and the plots (every 0.25 s) are due.
    """

    now: float
    dt: float
    lines_due: bool
    plots_due: bool


@runtime_checkable
class ViewerMode(Protocol):
    """One mode of the viewer (replay, live, manual), handed what it shows when it is made.

    The shell calls :meth:`setup` once (in mode order: the GUI folders appear in that order),
    :meth:`on_frame` on every display frame while the mode is active (inside
    ``server.atomic()``, holding :attr:`ViewerScene.lock`), :meth:`deactivate` when another mode
    becomes active and :meth:`teardown` when the viewer closes.
    """

    #: The mode's name in the "Mode" menu (one of :data:`MODES`).
    name: str

    def setup(self, scene: ViewerScene) -> None:
        """Add the mode's GUI (a folder of the panel) and its callbacks to ``scene``."""
        ...

    def on_frame(self, frame: Frame) -> bool:
        """Draw ``frame``; False when the mode has nothing to show (the replay is shown)."""
        ...

    def deactivate(self) -> None:
        """Another mode became active (pause what runs)."""
        ...

    def teardown(self) -> None:
        """Stop what the mode started (threads, runs)."""
        ...


def plot_series(joint_names: tuple[str, ...], unit: str) -> tuple[uplot.Series, ...]:
    """uPlot series: the time axis, then one line per joint (the colours repeat beyond three)."""
    colours = itertools.cycle(("#d62728", "#1f77b4", "#2ca02c"))
    per_joint = (
        uplot.Series(label=f"{n} {unit}", stroke=c, width=1.5)
        for n, c in zip(joint_names, colours, strict=False)
    )
    return (uplot.Series(label="t (s)"), *per_joint)


def _unit_rgb(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """0-1 RGB of 0-255 RGB."""
    return (rgb[0] / 255, rgb[1] / 255, rgb[2] / 255)


def hex_colour(rgb: tuple[int, int, int]) -> str:
    """``#rrggbb`` of 0-255 RGB."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


class ViewerScene:
    """The 3-D scene and the shared panel controls every mode draws into.

    Parameters
    ----------
    server : viser.ViserServer
        The server (made by :func:`twin.visual.viewer.server.make_server`).
    scene : str
        The MuJoCo scene drawn (``"coupled"``); :attr:`poser` and :attr:`ghost_poser` pose it.
    cast_shadow : bool
        Whether the robot casts shadows.

    Attributes
    ----------
    robot, ghost : ViserRobot
        The robot and the ghost (opaque violet, moving bodies only).
    patient : PatientOverlay
        The patient's arm and the interaction-force arrow (hidden without a patient).
    lock : threading.RLock
        Held by the frame loop and by every GUI action.
    events : deque of GuiEventRecord
        The most recent client events (bounded by :data:`EVENT_HISTORY`).
    """

    def __init__(self, server: viser.ViserServer, scene: str, *, cast_shadow: bool) -> None:
        self.server = server
        self.scene_name = scene
        self.lock = threading.RLock()
        self.events: deque[GuiEventRecord] = deque(maxlen=EVENT_HISTORY)
        self.poser = BatchedPlant.from_scene(scene, textures=True)
        self.ghost_poser = BatchedPlant.from_scene(scene, textures=True)
        self.joint_names = self.poser.joint_names
        m = self.poser.model
        self.handle_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "handle")
        self.robot = ViserRobot(server, m, root="/robot", cast_shadow=cast_shadow)
        self.robot.setup()
        self.ghost = ViserRobot(
            server,
            m,
            root="/ghost",
            rgba=(*_unit_rgb(COLOURS["ghost"]), GHOST_OPACITY),
            moving_only=True,
            inflate=GHOST_INFLATE,
        )
        self.ghost.setup()
        self._reference_line, self._trail_line, self._ghost_line = (
            server.scene.add_line_segments(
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
        self.patient = PatientOverlay(server)
        self.last_lines = -1.0
        self.last_plots = -1.0
        #: Switches the viewer's mode (set by the shell; modes call it, e.g. Play -> Replay).
        self.set_mode: Callable[[str], None] = lambda mode: None
        #: The active mode's name (set by the shell).
        self.mode = MODES[0]

    # ------------------------------------------------------------------ shared GUI
    def build_status_gui(self) -> None:
        """The mode menu's status line (under the "Mode" menu)."""
        self.gui_status = self.server.gui.add_markdown("")

    def build_shared_gui(self) -> None:
        """The "Plots" (joint error, PWM) and "Show" folders."""
        gui = self.server.gui
        with gui.add_folder("Plots", expand_by_default=False):
            scales = {"x": uplot.Scale(time=False, auto=True)}
            blank = tuple([np.zeros(2)] * (1 + len(self.joint_names)))
            self.gui_plot_e = gui.add_uplot(
                blank,
                plot_series(self.joint_names, "error (deg)"),
                title="Joint error (deg)",
                scales=scales,
                aspect=2.0,
            )
            self.gui_plot_u = gui.add_uplot(
                blank,
                plot_series(self.joint_names, "PWM"),
                title="PWM (counts)",
                scales=scales,
                aspect=2.0,
            )
        with gui.add_folder("Show", expand_by_default=False):
            self.gui_show_ghost = gui.add_checkbox("Show ghost", True)
            self.gui_show_ref = gui.add_checkbox("Show reference", True)
            self.gui_show_trail = gui.add_checkbox("Show trail", True)
        for box in (self.gui_show_ghost, self.gui_show_ref, self.gui_show_trail):
            box.on_update(self.record_event(box.label))
            box.on_update(lambda e: self.force_lines())

    @property
    def show_ghost(self) -> bool:
        """Whether the "Show ghost" switch is on."""
        return bool(self.gui_show_ghost.value)

    def record_event(self, label: str) -> Callable[[Any], None]:
        """A GUI callback that records client events on control ``label`` in :attr:`events`."""

        def cb(event: Any) -> None:
            if event.client is None:  # value set by the server itself
                return
            with self.lock:
                self.events.append(GuiEventRecord(label, event.target.value, time.time()))

        return cb

    # ------------------------------------------------------------------ drawing
    def set_status(self, text: str) -> None:
        """The status line under the "Mode" menu."""
        if self.gui_status.content != text:
            self.gui_status.content = text

    def force_lines(self) -> None:
        """Redraw the paths, status line and plots on the next frame."""
        self.last_lines = -1.0
        self.last_plots = -1.0

    def set_lines(
        self,
        reference: NDArray[np.float64],
        trail: NDArray[np.float64],
        ghost_trail: NDArray[np.float64],
    ) -> None:
        """The reference path, the handle trail and the ghost's trail (world, m)."""
        self._reference_line.points = segments(reference)
        self._reference_line.visible = bool(self.gui_show_ref.value) and len(reference) > 1
        self._trail_line.points = segments(trail)
        self._trail_line.visible = bool(self.gui_show_trail.value) and len(trail) > 1
        self._ghost_line.points = segments(ghost_trail)
        self._ghost_line.visible = bool(self.gui_show_trail.value) and len(ghost_trail) > 1

    def clear_lines(self) -> None:
        """No paths."""
        empty = np.zeros((0, 3))
        self.set_lines(empty, empty, empty)

    def set_plots(
        self, t: NDArray[np.float64], err: NDArray[np.float64], pwm: NDArray[np.float64]
    ) -> None:
        """The joint-error (deg) and PWM (counts) plots over times ``t`` (s)."""
        self.gui_plot_e.data = (t, *np.asarray(err, dtype=float).T)
        self.gui_plot_u.data = (t, *np.asarray(pwm, dtype=float).T)
