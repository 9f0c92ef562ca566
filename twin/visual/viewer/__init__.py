"""A Viser web viewer of the twin: browse a sweep's cases, replay them, simulate live, pose.

The robot is built from the MJCF (:class:`twin.visual.scene.ViserRobot`: one scene node per
body), so a pose update moves one node per moving body.  Each frame's updates (robot, ghost,
arm, lines, time slider) are batched inside ``server.atomic()`` and flushed at the display rate
(30 frames/s by default).

The viewer is split by mode, each behind the small :class:`~twin.visual.viewer.base.ViewerMode`
protocol (``setup(scene)`` / ``on_frame(frame)`` / ``deactivate()`` / ``teardown()``) and handed
what it shows, as mjlab's viewer is handed an env:

* **Replay** (:mod:`~twin.visual.viewer.replay`) — the cases of a sweep or compare folder, a run
  folder or records (:mod:`twin.visual.results`): the case table with the cases' parameters and a
  chosen metric; any case replayed with play/pause, speed and a time slider on which its safety
  violations are marked; a second case, or the selected case's decoupled run, as a clearly
  visible ghost (opaque violet) with its own trail; the metrics of the case's scoring window
  (computed with :func:`twin.metrics.summary` over the same window as the command line); plots
  of joint error and PWM.  A run recorded with a patient (``--patient NAME``) shows the arm posed
  from its ``arm_q`` channel and the force on the hand as an arrow, its value in the read-out.
* **Live** (:mod:`~twin.visual.viewer.live`) — a loop built by the factories handed in
  (:data:`ControllerFactory`; ``twin`` never imports ``controllers``, ``rehabtwin view`` hands in
  ``experiments.assemble``'s) along an editable ellipse with a payload and a patient profile,
  stepped by :class:`twin.loop.ClosedLoop` in its own thread (:class:`twin.visual.live.LiveRun`)
  at a speed factor of wall time (x0.25 ... x32, or as fast as possible).
* **Manual** (:mod:`~twin.visual.viewer.manual`) — joint sliders (deg) pose the robot; the handle
  position is shown.

The shell (:class:`TwinViewer`, :mod:`~twin.visual.viewer.server`) owns the server — on
127.0.0.1 by default, on a free port unless one is given (Viser moves to the next port when one
is taken: :attr:`TwinViewer.port` says which) — the frame loop and the camera fit.  GUI events
that clients send are recorded in :attr:`TwinViewer.events`.
"""

from twin.visual.scene import SceneSink, ViserRobot
from twin.visual.viewer.base import (
    COLOURS,
    GHOST_INFLATE,
    GHOST_OPACITY,
    MODES,
    ControllerFactory,
    DecoupledFactory,
    Frame,
    GuiEventRecord,
    ViewerMode,
    ViewerScene,
)
from twin.visual.viewer.live import LiveMode
from twin.visual.viewer.manual import ManualMode
from twin.visual.viewer.patient import PatientOverlay
from twin.visual.viewer.replay import DECOUPLED_LABELS, SPEEDS, TABLE_ROWS, ReplayMode
from twin.visual.viewer.server import TwinViewer, make_server

__all__ = [
    "COLOURS",
    "DECOUPLED_LABELS",
    "GHOST_INFLATE",
    "GHOST_OPACITY",
    "MODES",
    "SPEEDS",
    "TABLE_ROWS",
    "ControllerFactory",
    "DecoupledFactory",
    "Frame",
    "GuiEventRecord",
    "LiveMode",
    "ManualMode",
    "PatientOverlay",
    "ReplayMode",
    "SceneSink",
    "TwinViewer",
    "ViewerMode",
    "ViewerScene",
    "ViserRobot",
    "make_server",
]
