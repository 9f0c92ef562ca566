"""The patient's arm in the viewer, and the robot's force on the hand as an arrow.

The arm is drawn from a model that has it (a :class:`twin.batch.BatchedPlant` of one twin with a
``patient`` section: a replayed record's twin as it ran, :func:`twin.visual.render.poser_for`,
or the live loop's plant), through the same geom meshes as the robot
(:class:`twin.visual.scene.ViserRobot` restricted to the bodies named ``arm_...``: the torso,
the upper arm and the forearm + hand).  The force arrow starts above the arm's grip point
(site ``arm_hand``) and is :data:`twin.visual.render.FORCE_SCALE_M_PER_N` metres long per newton,
in the force's direction (base-frame xy), with a head of :data:`ARROW_HEAD` of its length, as the
videos draw it: in the horizontal plane just above the top of the robot and the arm
(:func:`twin.visual.render.robot_top`), so neither hides it.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import viser
from numpy.typing import ArrayLike, NDArray

from twin.patient import ARM_PREFIX
from twin.visual.render import FORCE_RGBA, FORCE_SCALE_M_PER_N, robot_top
from twin.visual.scene import ViserRobot, rgb255

__all__ = ["ARROW_HEAD", "PatientOverlay", "arrow_segments"]

#: Length of the arrow's head as a fraction of the arrow's (the videos' ``draw_arrow``).
ARROW_HEAD: float = 0.2
#: Shortest head drawn (m), so a small force still shows a direction.
ARROW_HEAD_MIN: float = 0.004
#: Height of the arrow above the top of the model's visible geoms (m).
ARROW_LIFT: float = 0.003


def arrow_segments(start: ArrayLike, vector: ArrayLike) -> NDArray[np.float64]:
    """Line segments of an arrow from ``start`` along ``vector`` (m): shaft, then two head
    strokes in the horizontal plane; shape (3, 2, 3).  The shaft is segment 0."""
    p = np.asarray(start, dtype=float).reshape(3)
    v = np.asarray(vector, dtype=float).reshape(3)
    end = p + v
    n = float(np.linalg.norm(v[:2]))
    out = np.empty((3, 2, 3))
    out[0] = (p, end)
    if n < 1e-12:
        out[1] = out[2] = (end, end)
        return out
    u = np.array([v[0], v[1], 0.0]) / n
    w = np.array([-u[1], u[0], 0.0])
    h = max(ARROW_HEAD_MIN, ARROW_HEAD * n)
    out[1] = (end, end - h * u + 0.5 * h * w)
    out[2] = (end, end - h * u - 0.5 * h * w)
    return out


class _Pose:
    """A model and a data to measure (what :func:`twin.visual.render.robot_top` reads)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data


class PatientOverlay:
    """The arm's scene nodes (built for the model last shown) and the force arrow.

    Parameters
    ----------
    server : viser.ViserServer
        The server.
    root : str
        Scene-tree prefix of the arm (``root/arm/<body>``) and the arrow (``root/force``).
    force_scale : float
        Arrow length per newton (m/N).

    Attributes
    ----------
    arm : ViserRobot or None
        The arm's nodes (None until a model with an arm is shown).
    force : ndarray, shape (2,), or None
        The force (N, base xy) the arrow shows now; None when hidden.
    hand : ndarray, shape (3,), or None
        The grip point now (world, m); the arrow starts above it, at :attr:`arrow_z`.
    arrow_z : float
        Height of the arrow's plane (m): :data:`ARROW_LIFT` above the model's top.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        root: str = "/patient",
        force_scale: float = FORCE_SCALE_M_PER_N,
    ) -> None:
        if not (np.isfinite(force_scale) and force_scale > 0):
            raise ValueError(
                f"force_scale must be a positive length per newton (m/N), got {force_scale!r}"
            )
        self.server = server
        self.root = root
        self.force_scale = float(force_scale)
        self.arm: ViserRobot | None = None
        self.force: NDArray[np.float64] | None = None
        self.hand: NDArray[np.float64] | None = None
        self._model: mujoco.MjModel | None = None
        self._hand_site = -1
        self.arrow_z = 0.0
        self._arrow: Any = server.scene.add_line_segments(
            f"{root}/force",
            arrow_segments(np.zeros(3), np.zeros(3)).astype(np.float32),
            rgb255(FORCE_RGBA),
            thickness=6.0,
            thickness_units="screen",
            visible=False,
        )
        self.visible = False

    @staticmethod
    def has_arm(model: mujoco.MjModel) -> bool:
        """Whether ``model`` has a patient's arm (its grip site ``arm_hand``)."""
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, ARM_PREFIX + "hand") >= 0

    def show(self, model: mujoco.MjModel, data: mujoco.MjData, force: ArrayLike | None) -> None:
        """Pose the arm from ``data`` (a model with an arm) and draw ``force`` (N, base xy) at
        its grip; ``force`` None hides the arrow.  Call inside ``server.atomic()``."""
        if model is not self._model:
            if self.arm is not None:
                self.arm.close()
            self.arm = ViserRobot(
                self.server, model, root=f"{self.root}/arm", body_prefix=ARM_PREFIX
            )
            self.arm.setup()
            self._model = model
            self.arrow_z = robot_top(_Pose(model, mujoco.MjData(model))) + ARROW_LIFT
            self._hand_site = mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_SITE, ARM_PREFIX + "hand"
            )
        assert self.arm is not None
        self.arm.visible = True
        self.arm.sync(data)
        self.visible = True
        self.hand = np.array(data.site_xpos[self._hand_site], dtype=float)
        if force is None:
            self.force = None
            self._arrow.visible = False
            return
        f = np.asarray(force, dtype=float).reshape(-1)[:2]
        self.force = f
        vec = np.array([f[0], f[1], 0.0]) * self.force_scale
        start = np.array([self.hand[0], self.hand[1], self.arrow_z])
        self._arrow.points = arrow_segments(start, vec).astype(np.float32)
        self._arrow.visible = bool(np.all(np.isfinite(f)))

    def hide(self) -> None:
        """Hide the arm and the arrow (a run without a patient)."""
        if self.arm is not None:
            self.arm.visible = False
        self._arrow.visible = False
        self.visible = False
        self.force = None
        self.hand = None

    @property
    def arrow_points(self) -> NDArray[np.float64]:
        """The arrow's segments as drawn (shape (3, 2, 3), m; the shaft first)."""
        return np.asarray(self._arrow.points, dtype=float).reshape(-1, 2, 3)

    def vertices(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """World vertices (m) of the arm at the pose of ``data`` (empty when hidden)."""
        if self.arm is None or not self.visible:
            return np.zeros((0, 3))
        return self.arm.vertices(data)

    def readout(self) -> str:
        """The force's magnitude for the status line (``""`` without one)."""
        if self.force is None or not np.all(np.isfinite(self.force)):
            return ""
        return f"; force on hand {float(np.linalg.norm(self.force)):.1f} N"
