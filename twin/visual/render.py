"""Offscreen video of recorded runs, MP4 or GIF, that explains itself.

A recorded run (:class:`twin.record.RunRecord`) is replayed pose by pose — the actuated joint
angles of channel ``q`` are set and the closed loop is solved analytically
(:meth:`twin.batch.BatchedPlant.set_joint_angles`) — and drawn with MuJoCo's own renderer
(:class:`twin.visual.offscreen.OffscreenRenderer`).  A second run can be overlaid as a tinted
translucent ghost (its robot drawn from a second ``MjData`` with ``mjv_addGeoms``), e.g. the
decoupled prediction of a coupled run.

On every frame, after the 3-D scene (:mod:`twin.visual.overlay`):

* the reference handle path (from ``q_ref``) and the handle trail (from ``q``), through the same
  forward kinematics as the robot, projected with MuJoCo's own camera and drawn in the horizontal
  plane through the top of the robot — no link or grip hides them, and the floor never reflects
  them (they are not scene geoms);
* the colour key (top right) and the read-out (top left): run time, joint errors (deg), handle
  error (mm) and, when the record carries ``meta['safety']``, its first violation from the time it
  happened on (also ringed on the trail).

Video time and run time are related by ``speed`` (run seconds per video second): ``speed = 10``
plays a 200 s run in 20 s (time-lapse).  Frame ``k`` shows the run at ``start + k speed / fps``.
Quality presets (:data:`twin.visual.offscreen.QUALITY_PRESETS`): ``fast`` (default) for software
rendering, ``high`` with the model's shadow and anti-aliasing settings and the floor reflection.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw
from tqdm import tqdm

from twin.batch import BatchedPlant
from twin.config import ConfigError, TwinConfig
from twin.errors import RenderOptionError
from twin.record import RunRecord
from twin.units import rad_to_deg
from twin.visual.offscreen import (
    QUALITY_PRESETS,
    OffscreenRenderer,
    RenderError,
    RenderQuality,
    fit_free_camera,
)
from twin.visual.overlay import (
    KeyEntry,
    ReadoutLine,
    Violation,
    draw_panel,
    draw_polyline,
    fault_lines,
    panel_rect,
    record_violations,
)
from twin.visual.writers import VIDEO_FORMATS, check_format, open_writer

__all__ = [
    "ARM_CHANNEL",
    "DEFAULT_ELEVATION",
    "FORCE_CHANNEL",
    "FORCE_SCALE_M_PER_N",
    "GHOST_LAYOUTS",
    "GHOST_RGBA",
    "QUALITY_PRESETS",
    "REFERENCE_RGBA",
    "TRAIL_RGBA",
    "VIDEO_FORMATS",
    "VIOLATION_RGBA",
    "OffscreenRenderer",
    "Poser",
    "RecordTrack",
    "RenderError",
    "RenderQuality",
    "RenderResult",
    "VideoCamera",
    "VideoOptions",
    "Violation",
    "fit_free_camera",
    "frame_camera",
    "frame_times",
    "poser_for",
    "record_violations",
    "render_run",
    "robot_top",
    "video_camera",
]

#: Run channels used to pose the robot, in order of preference (true angles, then encoder).
POSE_CHANNELS: tuple[str, ...] = ("q", "q_meas")

#: Site whose trajectory is drawn (the handle of the coupled robot; the crank tip on the bench).
TRACE_SITES: tuple[str, ...] = ("handle", "link1_tip")

#: Length of the interaction-force arrow per newton (m/N), in the videos and the viewer.
FORCE_SCALE_M_PER_N: float = 0.01
#: Record channel of the patient's arm joint angles (shoulder, elbow; rad).
ARM_CHANNEL: str = "arm_q"
#: Record channel of the robot's force on the patient's hand (N, base frame xy).
FORCE_CHANNEL: str = "interaction_force"


class Poser(Protocol):
    """Something that places a MuJoCo model at given actuated joint angles.

    :class:`twin.batch.BatchedPlant` of one twin is one (it closes the parallelogram loop
    analytically).
    """

    data: mujoco.MjData
    joint_names: tuple[str, ...]

    @property
    def model(self) -> mujoco.MjModel:
        """The model posed (read only)."""
        ...

    def set_joint_angles(self, q: ArrayLike) -> None:
        """Place the actuated joints at ``q`` (rad) and update kinematics (``mj_forward``)."""
        ...


def poser_for(record: RunRecord) -> Poser:
    """Return a plant of one twin (:class:`twin.batch.BatchedPlant`, with the scene's textures)
    of the scene a record was run on.

    Raises
    ------
    ValueError
        If the record names no MuJoCo scene (a run of the TS fuzzy model has none); pass a
        ``poser`` explicitly to draw such a run on a robot.
    """

    scene = record.meta.get("scene")
    if not scene:
        raise RenderOptionError(
            "the record names no MuJoCo scene (meta['scene']); it was not run on a MuJoCo plant. "
            "Valid scenes are those of models.SCENES; pass poser= to choose one."
        )
    cfg = record.meta.get("plant_config")
    if cfg:  # the twin as it ran: a patient's arm, a counterweight are drawn too
        try:
            return BatchedPlant.from_scene(str(scene), TwinConfig.from_dict(cfg), textures=True)
        except ConfigError:  # a config of another version: the bare scene still shows the run
            pass
    return BatchedPlant.from_scene(str(scene), textures=True)


# ---------------------------------------------------------------------------------------------
# a run resampled for display


def _pose_channel(record: RunRecord) -> str:
    for name in POSE_CHANNELS:
        if name in record:
            return name
    raise RenderOptionError(f"the record has none of the pose channels {POSE_CHANNELS}")


def _trace_site(model: mujoco.MjModel) -> int:
    for name in TRACE_SITES:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid >= 0:
            return sid
    return -1


@dataclass
class RecordTrack:
    """A run prepared for display: joint angles at any time and the drawn paths (world frame).

    Parameters
    ----------
    record : RunRecord
        The run; channel ``q`` (or ``q_meas``) poses the robot.
    poser : Poser
        Model to pose; its joint names must equal the record's.
    max_path_points : int
        The paths are sampled at no more than this many evenly spaced times.
    """

    record: RunRecord
    poser: Poser
    max_path_points: int = 600
    channel: str = field(init=False)
    path_t: NDArray[np.float64] = field(init=False)
    trail: NDArray[np.float64] = field(init=False)
    reference: NDArray[np.float64] | None = field(init=False)
    site: int = field(init=False)

    def __post_init__(self) -> None:
        rec = self.record
        if len(rec) < 1:
            raise RenderOptionError("the record has no samples")
        names = tuple(rec.joint_names) or tuple(self.poser.joint_names)
        if names != tuple(self.poser.joint_names):
            raise RenderOptionError(
                f"the record's joints {names} do not match the model's {self.poser.joint_names}"
            )
        self.channel = _pose_channel(rec)
        if self.max_path_points < 2:
            raise RenderOptionError(f"max_path_points must be >= 2, got {self.max_path_points}")
        self.site = _trace_site(self.poser.model)  # -1: the model has no traced site
        n = min(len(rec), self.max_path_points)
        self.path_t = np.linspace(rec.t[0], rec.t[-1], n)
        self.trail = self.site_path(self.path_t, self.channel)
        self.reference = self.site_path(self.path_t, "q_ref") if "q_ref" in rec else None

    @property
    def t0(self) -> float:
        """First sample time (s)."""
        return float(self.record.t[0])

    @property
    def t1(self) -> float:
        """Last sample time (s)."""
        return float(self.record.t[-1])

    def q_at(self, t: float, channel: str | None = None) -> NDArray[np.float64]:
        """Joint angles (rad) at time ``t`` (s), linearly interpolated, clamped to the run."""
        q = np.asarray(self.record[channel or self.channel], dtype=float)
        q = q.reshape(len(self.record), -1)
        tt = self.record.t
        return np.array([np.interp(t, tt, q[:, j]) for j in range(q.shape[1])])

    def site_path(self, times: NDArray[np.float64], channel: str) -> NDArray[np.float64]:
        """World positions (m) of the traced site at ``times`` posed from ``channel``.

        Shape (len(times), 3); empty (0, 3) if the model has no traced site.
        """
        if self.site < 0:
            return np.zeros((0, 3))
        out = np.empty((len(times), 3))
        for i, t in enumerate(times):
            self.poser.set_joint_angles(self.q_at(float(t), channel))
            out[i] = self.poser.data.site_xpos[self.site]
        return out

    def pose(self, t: float) -> None:
        """Pose the model at time ``t`` (s).

        A model with a patient's arm (``poser.patient_index``) whose record carries
        :data:`ARM_CHANNEL` has the arm posed from the record's arm angles (the arm as it ran),
        not from the hand-at-handle inverse kinematics of ``set_joint_angles``.
        """
        self.poser.set_joint_angles(self.q_at(t))
        ix = getattr(self.poser, "patient_index", None)
        if ix is not None and ARM_CHANNEL in self.record:
            d = self.poser.data
            d.qpos[ix.qadr] = self.q_at(t, ARM_CHANNEL)
            mujoco.mj_kinematics(self.poser.model, d)

    def trail_until(self, t: float) -> NDArray[np.float64]:
        """Trail points up to time ``t`` (s), ending at the current site position (world, m)."""
        if len(self.trail) == 0:
            return self.trail
        k = int(np.searchsorted(self.path_t, t, side="right"))
        return np.vstack([self.trail[:k], self.poser.data.site_xpos[self.site][None]])


RGBA = tuple[float, float, float, float]


def _rgb(rgba: RGBA) -> tuple[float, float, float]:
    """The colour of ``rgba`` without its alpha."""
    return rgba[0], rgba[1], rgba[2]


#: Colours of the key (RGBA in [0, 1]): one per drawn thing, the same in every video.
REFERENCE_RGBA: RGBA = (0.15, 0.85, 0.25, 1.0)
TRAIL_RGBA: RGBA = (1.0, 0.5, 0.05, 1.0)
GHOST_RGBA: RGBA = (0.78, 0.3, 1.0, 0.32)
VIOLATION_RGBA: RGBA = (1.0, 0.12, 0.12, 1.0)


#: How a ghost run is shown: over the run's robot, or beside it.
GHOST_LAYOUTS: tuple[str, ...] = ("overlay", "side")


@dataclass(kw_only=True)
class VideoOptions:
    """What a video shows and how it is drawn and encoded.

    Attributes
    ----------
    width, height : int
        Frame size in pixels (even numbers for MP4).
    fps : float
        Video frames per second.
    speed : float
        Run seconds per video second (time-lapse factor; 1 = real time).
    start, end : float or None
        Run time span to show (s); ``None`` for the record's first / last sample.
    camera : str or None
        A camera named in the model (e.g. ``"top"``, ``"perspective"``), or ``None`` for the free
        camera, set by ``azimuth`` and ``elevation`` (deg; default the model's azimuth and
        :data:`DEFAULT_ELEVATION`), ``distance`` (m) and ``lookat`` (m); the distance and look-at
        point default to a framing that keeps the robot and every drawn path inside the frame
        (:func:`fit_free_camera`).
    quality : str
        A preset of :data:`QUALITY_PRESETS` (``"fast"`` or ``"high"``).
    shadow, reflection : bool or None
        Override the preset's shadows / floor reflection; ``None`` keeps the preset's.
    reference, trail : bool
        Draw the reference handle path / the handle trail.
    key : bool
        Draw the colour key (top right).
    label : bool
        Draw the read-out (top left): run time, joint errors (deg), handle error (mm) and the
        safety state when the record carries it.
    ghost_label : str
        Name of the ghost in the key.
    ghost_layout : str
        ``"overlay"``: the ghost robot drawn tinted over the run's robot; ``"side"``: the frame
        split in two halves with the same camera, the run on the left, the ghost run on the
        right (each titled: ``run_label``, ``ghost_label``), the reference path in both.
    run_label : str
        Title of the run's half in the side-by-side layout.
    ghost_rgba, reference_rgba, trail_rgba, violation_rgba : tuple of 4 floats
        Colours in [0, 1] (the ghost's alpha is its robot's opacity).
    line_width : float
        Width of the drawn paths in pixels.
    force_arrow : bool
        With a patient (a record with ``interaction_force``): the robot's force on the hand as
        an arrow at the handle, ``force_scale`` m per N, and its magnitude in the read-out.
    force_scale : float
        Arrow length per newton (m/N), > 0.
    lift_paths : bool
        Draw the paths in the horizontal plane through the top of the robot (their x, y are the
        handle's), so no part of the robot hides them; ``False`` draws them at the handle site's
        height, where the grip and the links hide parts of them.
    mp4_quality : int
        MP4 quality 1-10 (imageio-ffmpeg's scale).
    backend : str or None
        ``"egl"``, ``"osmesa"`` or ``"glfw"``; ``None`` chooses (see the module docstring).
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    speed: float = 1.0
    start: float | None = None
    end: float | None = None
    camera: str | None = None
    azimuth: float | None = None
    elevation: float | None = None
    distance: float | None = None
    lookat: tuple[float, float, float] | None = None
    quality: str = "fast"
    shadow: bool | None = None
    reflection: bool | None = None
    reference: bool = True
    trail: bool = True
    key: bool = True
    label: bool = True
    ghost_label: str = "ghost run"
    ghost_layout: str = "overlay"
    run_label: str = "run"
    ghost_rgba: RGBA = GHOST_RGBA
    reference_rgba: RGBA = REFERENCE_RGBA
    trail_rgba: RGBA = TRAIL_RGBA
    violation_rgba: RGBA = VIOLATION_RGBA
    line_width: float = 2.0
    force_arrow: bool = True
    force_scale: float = FORCE_SCALE_M_PER_N
    lift_paths: bool = True
    mp4_quality: int = 7
    backend: str | None = None

    def validate(self) -> None:
        """Raise :class:`twin.errors.RenderOptionError` (a ``ValueError``) naming the bad option
        and its valid range."""
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or not 16 <= v <= 8192:
                raise RenderOptionError(
                    f"{name} must be an integer in [16, 8192] pixels, got {v!r}"
                )
        for name in ("fps", "speed", "line_width", "force_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise RenderOptionError(f"{name} must be a positive number, got {v!r}")
        if not 1 <= self.mp4_quality <= 10:
            raise RenderOptionError(f"mp4_quality must be in [1, 10], got {self.mp4_quality!r}")
        if self.ghost_layout not in GHOST_LAYOUTS:
            raise RenderOptionError(
                f"unknown ghost layout {self.ghost_layout!r}; valid: {GHOST_LAYOUTS}"
            )
        if self.quality not in QUALITY_PRESETS:
            raise RenderOptionError(
                f"unknown quality preset {self.quality!r}; valid: {tuple(QUALITY_PRESETS)}"
            )
        for name in ("ghost_rgba", "reference_rgba", "trail_rgba", "violation_rgba"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (4,) or np.any(v < 0) or np.any(v > 1):
                raise RenderOptionError(
                    f"{name} must be 4 values in [0, 1], got {getattr(self, name)!r}"
                )

    def render_quality(self) -> RenderQuality:
        """The preset with this video's ``shadow`` / ``reflection`` overrides applied."""
        q = QUALITY_PRESETS[self.quality]
        shadowsize = q.shadowsize if self.shadow in (None, True) else 0
        if self.shadow and shadowsize == 0:
            shadowsize = 1024
        reflection = q.reflection if self.reflection is None else bool(self.reflection)
        return RenderQuality(q.name, shadowsize, q.msaa, reflection)


#: Free-camera elevation (deg) of a video when none is given: steep enough that the ellipse of
#: the article reads as an ellipse, low enough that the links' heights stay visible.
DEFAULT_ELEVATION: float = -55.0


#: Geom types without a finite extent (skipped when bounding the robot).
_UNBOUNDED_GEOMS: tuple[int, ...] = (
    int(mujoco.mjtGeom.mjGEOM_PLANE),
    int(mujoco.mjtGeom.mjGEOM_HFIELD),
)


class ModelView(Protocol):
    """A MuJoCo model and its data (a :class:`Poser` is one)."""

    @property
    def model(self) -> mujoco.MjModel:
        """The model."""
        ...

    @property
    def data(self) -> mujoco.MjData:
        """Its data (the current pose)."""
        ...


def robot_top(poser: ModelView) -> float:
    """Height (m, world z) of the highest point of the model's visible non-plane geoms.

    Computed from each geom's axis-aligned box in its own frame (``geom_aabb``) at the current
    pose; the robot moves in the horizontal plane, so the value holds at every pose.
    """
    m, d = poser.model, poser.data
    mujoco.mj_kinematics(m, d)
    top = -np.inf
    for g in range(m.ngeom):
        if int(m.geom_type[g]) in _UNBOUNDED_GEOMS:
            continue
        if m.geom_group[g] > 2 or m.geom_rgba[g, 3] == 0:
            continue
        R = d.geom_xmat[g].reshape(3, 3)
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        top = max(top, float(d.geom_xpos[g, 2] + R[2] @ c + np.abs(R[2]) @ h))
    return float(top) if np.isfinite(top) else 0.0


@dataclass(frozen=True)
class VideoCamera:
    """The camera a video is drawn from: a model camera (``name``) or the free camera.

    Angles in degrees, lengths in metres; the free camera's values are ``None`` for a named one.
    """

    name: str | None
    azimuth: float | None
    elevation: float | None
    distance: float | None
    lookat: tuple[float, float, float] | None


def _fit_points(tracks: list[RecordTrack], lift: float | None, samples: int = 12) -> tuple:
    """Points (m) and radii (m) the free camera must keep in view: the drawn paths and the
    corners of the robot's visible geoms (their own bounding boxes) at ``samples`` poses."""
    pts, radii = [], []
    for tr in tracks:
        for path in (tr.trail, tr.reference):
            if path is not None and len(path):
                p = path.copy()
                if lift is not None:
                    p[:, 2] = lift
                pts.append(p)
                radii.append(np.zeros(len(p)))
        m, d = tr.poser.model, tr.poser.data
        keep = [
            g
            for g in range(m.ngeom)
            if int(m.geom_type[g]) not in _UNBOUNDED_GEOMS
            and m.geom_group[g] <= 2
            and m.geom_rgba[g, 3] > 0
        ]
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T  # 8 corners
        for t in np.linspace(tr.t0, tr.t1, samples):
            tr.pose(float(t))
            for g in keep:  # the corners of each geom's own bounding box, in the world
                R = d.geom_xmat[g].reshape(3, 3)
                local = m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]
                pts.append(d.geom_xpos[g] + local @ R.T)
                radii.append(np.zeros(len(local)))
    return np.concatenate(pts), np.concatenate(radii)


def video_camera(
    opts: VideoOptions,
    tracks: list[RecordTrack],
    lift: float | None = None,
    *,
    aspect: float | None = None,
    top_band: float = 0.0,
) -> VideoCamera:
    """The camera of a video: ``opts.camera``, or the free camera with the options' angles and,
    unless given, the look-at point and distance of :func:`fit_free_camera` for the robot's geoms
    (at 12 poses over each track) and every drawn path (at height ``lift``, m, if given), for a
    view of width/height ``aspect`` (default the frame's) with ``top_band`` (share of the
    height) kept free at the top for the key and the read-out.
    """
    if opts.camera is not None:
        return VideoCamera(opts.camera, None, None, None, None)
    model = tracks[0].poser.model
    azimuth = float(model.vis.global_.azimuth) if opts.azimuth is None else float(opts.azimuth)
    elevation = DEFAULT_ELEVATION if opts.elevation is None else float(opts.elevation)
    lookat, distance = opts.lookat, opts.distance
    if lookat is None or distance is None:
        pts, radii = _fit_points(tracks, lift)
        auto_lookat, auto_distance = fit_free_camera(
            pts,
            radii,
            azimuth=azimuth,
            elevation=elevation,
            fovy=float(model.vis.global_.fovy),
            aspect=opts.width / opts.height if aspect is None else aspect,
            top_band=top_band,
        )
        lookat = tuple(auto_lookat) if lookat is None else lookat
        distance = auto_distance if distance is None else distance
    x, y, z = (float(v) for v in lookat)
    return VideoCamera(None, azimuth, elevation, float(distance), (x, y, z))


def frame_times(t0: float, t1: float, fps: float, speed: float) -> NDArray[np.float64]:
    """Run times (s) of the video frames covering ``[t0, t1]``: ``t0 + k speed / fps``.

    The count is ``floor((t1 - t0) fps / speed) + 1`` (the first frame shows ``t0``).
    """
    if t1 < t0:
        raise RenderOptionError(f"end time {t1} s is before start time {t0} s")
    n = int(np.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    return t0 + np.arange(n) * (speed / fps)


# ---------------------------------------------------------------------------------------------
# the video of a run


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_run` wrote.

    Attributes
    ----------
    path : Path
        The video file.
    frames : int
        Number of frames.
    fps : float
        Video frame rate.
    span : tuple of float
        Run time span shown (s).
    wall_s : float
        Time spent (s), rendering and encoding.
    render_s : float
        Part of ``wall_s`` spent posing and drawing (the rest is encoding and writing).
    """

    path: Path
    frames: int
    fps: float
    span: tuple[float, float]
    wall_s: float
    render_s: float


#: Colour of the interaction-force arrow (RGBA in [0, 1]).
FORCE_RGBA: tuple[float, float, float, float] = (0.95, 0.25, 0.55, 1.0)


def draw_arrow(draw: Any, xy: NDArray[np.float64], rgba: Any, width: int) -> None:
    """An arrow from ``xy[0]`` to ``xy[1]`` (pixels) with a head of 20 % of its length."""
    (x0, y0), (x1, y1) = np.asarray(xy, dtype=float)[:2]
    if not np.all(np.isfinite([x0, y0, x1, y1])):
        return
    rgb = tuple(round(255 * c) for c in rgba[:3])
    draw.line([(x0, y0), (x1, y1)], fill=rgb, width=width)
    d = np.array([x1 - x0, y1 - y0])
    n = float(np.hypot(*d))
    if n < 2:
        return
    u, v = d / n, np.array([-d[1], d[0]]) / n
    h = max(4.0, 0.2 * n)
    a = np.array([x1, y1]) - h * u + 0.5 * h * v
    b = np.array([x1, y1]) - h * u - 0.5 * h * v
    draw.polygon([(x1, y1), tuple(a), tuple(b)], fill=rgb)


def _interp_rows(t: float, tt: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray:
    x = np.asarray(x, dtype=float).reshape(len(tt), -1)
    return np.array([np.interp(t, tt, x[:, j]) for j in range(x.shape[1])])


@dataclass
class _Readout:
    """Errors of a run at any time: joint (rad) and handle (m)."""

    track: RecordTrack

    def __post_init__(self) -> None:
        rec = self.track.record
        self.has_ref = "q_ref" in rec
        self.xy = (
            ("handle_xy", "handle_ref_xy")
            if all(k in rec for k in ("handle_xy", "handle_ref_xy"))
            else None
        )

    def force(self, t: float) -> NDArray[np.float64] | None:
        """The robot's force on the patient's hand (N, xy) at ``t`` (s); ``None`` without one."""
        rec = self.track.record
        if FORCE_CHANNEL not in rec:
            return None
        return _interp_rows(t, rec.t, rec[FORCE_CHANNEL])

    def joint_error(self, t: float) -> NDArray[np.float64] | None:
        """Reference minus joint angle (rad) at ``t`` (s), per joint; ``None`` without q_ref."""
        if not self.has_ref:
            return None
        return self.track.q_at(t, "q_ref") - self.track.q_at(t)

    def handle_error(self, t: float) -> float | None:
        """Distance (m) between handle and its reference in the plane at ``t`` (s)."""
        rec, tr = self.track.record, self.track
        if self.xy is not None:
            d = _interp_rows(t, rec.t, rec[self.xy[0]]) - _interp_rows(t, rec.t, rec[self.xy[1]])
            return float(np.linalg.norm(d[:2]))
        if tr.reference is None or len(tr.trail) == 0:
            return None
        d = _interp_rows(t, tr.path_t, tr.trail) - _interp_rows(t, tr.path_t, tr.reference)
        return float(np.linalg.norm(d[:2]))


def _readout_lines(
    t: float,
    opts: VideoOptions,
    readout: _Readout,
    names: tuple[str, ...],
    violations: list[Violation],
    has_safety: bool,
) -> list[Any]:

    lines = [ReadoutLine(f"t = {t:6.2f} s" + (f"  (x{opts.speed:g})" if opts.speed != 1 else ""))]
    e = readout.joint_error(t)
    if e is not None:
        deg = rad_to_deg(e)
        lines.append(
            ReadoutLine(
                "error  " + "   ".join(f"{n}: {v:+.2f}°" for n, v in zip(names, deg, strict=True))
            )
        )
    f = readout.force(t)
    if f is not None and opts.force_arrow:
        lines.append(ReadoutLine(f"force on hand {np.linalg.norm(f):5.1f} N", FORCE_RGBA[:3]))
    h = readout.handle_error(t)
    if h is not None:
        tr = readout.track
        site = mujoco.mj_id2name(tr.poser.model, mujoco.mjtObj.mjOBJ_SITE, tr.site) or "handle"
        what = "handle" if site == "handle" or readout.xy is not None else site
        lines.append(ReadoutLine(f"{what} error {1e3 * h:5.1f} mm"))
    if has_safety:
        seen = [v for v in violations if v.first_time_s <= t]
        if seen:
            lines.append(
                ReadoutLine(
                    f"SAFETY: {seen[0].name} from {seen[0].first_time_s:.2f} s"
                    + (f" (+{len(seen) - 1})" if len(seen) > 1 else ""),
                    _rgb(opts.violation_rgba),
                )
            )
        else:
            lines.append(ReadoutLine("safety: no violation", (0.75, 0.9, 0.75)))

    lines += fault_lines(readout.track.record, t)  # faults and the supervisor's state, if any
    return lines


def _panel_band(
    opts: VideoOptions,
    track: RecordTrack,
    keys: list,
    readout: _Readout,
    names: tuple[str, ...],
    violations: list[Violation],
    has_safety: bool,
) -> float:
    """Share of the frame height the key and the read-out cover at the top (their lowest edge,
    with the read-out at its longest), plus a 2 % gap; 0 when neither is drawn."""

    shape = (opts.height, opts.width)
    bottoms = [0]
    if keys:
        bottoms.append(panel_rect(keys, shape, "top-right")[3])
    if opts.label:
        lines = _readout_lines(track.t1, opts, readout, names, violations, has_safety)
        bottoms.append(panel_rect(lines, shape, "top-left")[3])
    band = max(bottoms) / opts.height
    return min(band + 0.02, 0.6) if band > 0 else 0.0


def frame_camera(
    opts: VideoOptions, track: RecordTrack, ghost: RecordTrack | None = None
) -> VideoCamera:
    """The camera :func:`render_run` draws a video from: :func:`video_camera` for the run (and
    its ghost), the paths at their drawn height, the view's aspect (half the frame wide in the
    side-by-side layout) and the top band the key and read-out cover."""
    violations, has_safety = record_violations(track.record)
    names = tuple(track.record.joint_names) or tuple(track.poser.joint_names)
    keys = _key_entries(opts, track, ghost is not None, has_safety) if opts.key else []
    side = ghost is not None and opts.ghost_layout == "side"
    return video_camera(
        opts,
        [tr for tr in (track, ghost) if tr is not None],
        robot_top(track.poser) + 0.003 if opts.lift_paths else None,
        aspect=(opts.width // 2) / opts.height if side else None,
        top_band=_panel_band(opts, track, keys, _Readout(track), names, violations, has_safety),
    )


def _key_entries(opts: VideoOptions, track: RecordTrack, ghost: bool, has_safety: bool) -> list:

    keys = []
    if opts.reference and track.reference is not None:
        keys.append(KeyEntry("reference path", _rgb(opts.reference_rgba)))
    if opts.trail and len(track.trail):
        keys.append(KeyEntry("handle trail", _rgb(opts.trail_rgba)))
    if ghost:
        keys.append(KeyEntry(opts.ghost_label, _rgb(opts.ghost_rgba)))
    if has_safety:
        keys.append(KeyEntry("safety violation", _rgb(opts.violation_rgba)))
    return keys


def render_run(
    record: RunRecord,
    out: str | os.PathLike[str],
    *,
    ghost: RunRecord | None = None,
    options: VideoOptions | None = None,
    poser: Poser | None = None,
    ghost_poser: Poser | None = None,
    progress: bool = True,
    on_frame: Callable[[int, NDArray[np.uint8]], None] | None = None,
) -> RenderResult:
    """Render a recorded run to an MP4 or GIF file.

    Every frame shows the robot at the run's pose, the reference path and the handle trail
    (drawn after the 3-D scene, through MuJoCo's camera, in the plane through the top of the
    robot: nothing hides them and the floor never reflects them), the ghost robot and its
    trail, the colour key (top right) and the read-out (top left: time, joint errors in deg,
    handle error in mm, safety state from the record's ``meta['safety']`` when it has one; a
    violation is also marked on the path where it first happened, from its first time on).

    Parameters
    ----------
    record : RunRecord
        The run (channel ``q`` or ``q_meas``; ``q_ref`` for the reference path and the errors).
    out : path-like
        ``.mp4`` or ``.gif``.  Written atomically.
    ghost : RunRecord, optional
        A second run drawn as a tinted translucent robot with its own trail, on the same robot
        (same joint names), e.g. the decoupled prediction against the coupled run.  Clamped to
        its own time span.
    options : VideoOptions, optional
        Size, fps, time-lapse, camera, quality preset, overlays.
    poser, ghost_poser : Poser, optional
        Models to pose; default a plant of one twin of ``record.meta['scene']``
        (the ghost is drawn on a second instance of the primary's model).
    progress : bool
        Show a tqdm progress bar on stderr.
    on_frame : callable, optional
        Called with ``(index, rgb)`` for every frame (e.g. to keep a still).

    Returns
    -------
    RenderResult
    """

    opts = options or VideoOptions()
    opts.validate()
    quality = opts.render_quality()
    path = Path(out)
    check_format(path)
    poser = poser or poser_for(record)
    track = RecordTrack(record, poser)
    gtrack = None
    if ghost is not None:
        if ghost_poser is None:
            ghost_poser = BatchedPlant.from_scene(
                str(getattr(poser, "scene", "coupled")), textures=True
            )
        gtrack = RecordTrack(ghost, ghost_poser)
    times = _frame_times(track, opts)
    plan = _plan_frames(record, opts, poser, track, gtrack)
    wall0 = time.perf_counter()
    render_s = 0.0
    renderer = OffscreenRenderer(
        poser.model,
        opts.width,
        opts.height,
        backend=opts.backend,
        shadowsize=max(quality.shadowsize, 1),
        msaa=quality.msaa,
    )
    writer = open_writer(path, opts.fps, opts.mp4_quality, (opts.width, opts.height))
    frame = np.empty((opts.height, opts.width, 3), dtype=np.uint8)
    try:
        cam = frame_camera(opts, track, gtrack)
        renderer.set_camera(
            cam.name,
            azimuth=cam.azimuth,
            elevation=cam.elevation,
            distance=cam.distance,
            lookat=cam.lookat,
        )
        renderer.set_flags(shadow=quality.shadowsize > 0, reflection=quality.reflection)
        bar = tqdm(total=len(times), unit="frame", disable=not progress, desc=path.name)
        for k, t in enumerate(times):
            r0 = time.perf_counter()
            _render_frame(renderer, plan, float(t), frame)
            render_s += time.perf_counter() - r0
            writer.append(frame)
            if on_frame is not None:
                on_frame(k, frame)
            bar.update(1)
        bar.close()
        writer.finish()
    except BaseException:
        writer.abort()
        raise
    finally:
        renderer.close()
    return RenderResult(
        path=path,
        frames=len(times),
        fps=opts.fps,
        span=(float(times[0]), float(times[-1])),
        wall_s=time.perf_counter() - wall0,
        render_s=render_s,
    )


def _frame_times(track: RecordTrack, opts: VideoOptions) -> NDArray[np.float64]:
    """The frames' run times, s: ``opts.start`` to ``opts.end`` (default the record's span) at
    ``opts.fps`` frames per second of video and ``opts.speed`` s of run per s of video.

    Raises
    ------
    RenderOptionError
        A start or end outside the record's span, or an end before the start.
    """
    t0 = track.t0 if opts.start is None else float(opts.start)
    t1 = track.t1 if opts.end is None else float(opts.end)
    if not (track.t0 <= t0 <= track.t1 and t0 <= t1):
        raise RenderOptionError(
            f"start/end ({t0}, {t1}) s must satisfy {track.t0} <= start <= end, start <= "
            f"{track.t1} (the record's span)"
        )
    return frame_times(t0, t1, opts.fps, opts.speed)


@dataclass
class _FramePlan:
    """What every frame of one video draws, fixed before the first frame: the tracks, the
    paths lifted to the drawing plane (world coordinates, m), the violation marks, the
    read-out and key, the layout (one view, or the run and the ghost side by side)."""

    opts: VideoOptions
    poser: Poser
    track: RecordTrack
    gtrack: RecordTrack | None
    lift: float | None  # the drawing plane's height, m (None: the paths as recorded)
    reference: NDArray[np.float64] | None
    trail: NDArray[np.float64]
    gtrail: NDArray[np.float64] | None
    marks: list[tuple[float, NDArray[np.float64]]]  # (first time s, world point m)
    readout: _Readout
    names: tuple[str, ...]
    violations: Any
    has_safety: bool
    keys: list[Any]
    lw: int
    side: bool
    half: int
    views: list[tuple[int, int, int, int] | None]
    violation_rgb: tuple[int, ...]

    def lifted(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """World points ``(n, 3)`` moved to the drawing plane (a copy), m."""
        return _lifted(p, self.lift)


def _lifted(p: NDArray[np.float64], lift: float | None) -> NDArray[np.float64]:
    """World points ``(n, 3)`` with their height set to ``lift`` (a copy; as given when
    ``lift`` is None or there are none), m."""
    if lift is None or len(p) == 0:
        return p
    q = p.copy()
    q[:, 2] = lift
    return q


def _plan_frames(
    record: RunRecord,
    opts: VideoOptions,
    poser: Poser,
    track: RecordTrack,
    gtrack: RecordTrack | None,
) -> _FramePlan:
    """Everything the frames draw that does not change from frame to frame."""
    violations, has_safety = record_violations(record)
    lift = robot_top(poser) + 0.003 if opts.lift_paths else None
    trail = _lifted(track.trail, lift)
    marks = []  # (first time, world point) of each violation, on the drawn trail
    for v in violations:
        if len(track.trail) and track.t0 <= v.first_time_s <= track.t1:
            k = int(np.clip(np.searchsorted(track.path_t, v.first_time_s), 0, len(trail) - 1))
            marks.append((v.first_time_s, trail[k]))
    side = gtrack is not None and opts.ghost_layout == "side"
    half = opts.width // 2
    views: list[tuple[int, int, int, int] | None] = (
        [(0, 0, half, opts.height), (half, 0, opts.width - half, opts.height)] if side else [None]
    )
    return _FramePlan(
        opts=opts,
        poser=poser,
        track=track,
        gtrack=gtrack,
        lift=lift,
        reference=None if track.reference is None else _lifted(track.reference, lift),
        trail=trail,
        gtrail=_lifted(gtrack.trail, lift) if gtrack is not None else None,
        marks=marks,
        readout=_Readout(track),
        names=tuple(record.joint_names) or tuple(poser.joint_names),
        violations=violations,
        has_safety=has_safety,
        keys=_key_entries(opts, track, gtrack is not None, has_safety) if opts.key else [],
        lw=max(1, round(opts.line_width)),
        side=side,
        half=half,
        views=views,
        violation_rgb=tuple(round(255 * c) for c in opts.violation_rgba[:3]),
    )


def _render_frame(
    renderer: OffscreenRenderer, plan: _FramePlan, t: float, frame: NDArray[np.uint8]
) -> None:
    """One frame at run time ``t`` (s) into ``frame``: the 3-D scene, then the overlays."""
    gtrack, side, views = plan.gtrack, plan.side, plan.views
    if gtrack is not None:
        gtrack.pose(t)
    plan.track.pose(t)
    renderer.update(plan.poser.data)
    if gtrack is not None and not side:
        renderer.add_ghost(gtrack.poser.data, plan.opts.ghost_rgba)
    renderer.draw(views[0])
    if side and gtrack is not None:  # the same camera, the ghost run's robot alone
        renderer.update(gtrack.poser.data)  # in the right half
        renderer.draw(views[1])
    renderer.read(out=frame)
    img = Image.fromarray(frame)
    _draw_paths(ImageDraw.Draw(img), renderer, plan, t)
    frame[:] = np.asarray(img)
    _draw_panels(frame, plan, t)


def _draw_paths(
    draw: ImageDraw.ImageDraw, renderer: OffscreenRenderer, plan: _FramePlan, t: float
) -> None:
    """The overlays drawn through the camera at run time ``t`` (s): the reference path, the
    ghost's and the run's trails, the force arrow, the violation marks, the layout's divider."""
    opts, lw, track, gtrack = plan.opts, plan.lw, plan.track, plan.gtrack
    main_view, ghost_view = plan.views[0], plan.views[-1]
    if opts.reference and plan.reference is not None:
        for view in plan.views:
            draw_polyline(draw, renderer.project(plan.reference, view), opts.reference_rgba, lw)
    if opts.trail and gtrack is not None and plan.gtrail is not None and len(plan.gtrail):
        g = plan.lifted(gtrack.trail_until(t))
        draw_polyline(draw, renderer.project(g, ghost_view), opts.ghost_rgba, lw)
    if opts.trail and len(track.trail):
        tr_xy = renderer.project(plan.lifted(track.trail_until(t)), main_view)
        draw_polyline(draw, tr_xy, opts.trail_rgba, lw)
    f = plan.readout.force(t) if opts.force_arrow else None
    if f is not None and track.site >= 0:
        tip = plan.lifted(plan.poser.data.site_xpos[track.site][None].copy())
        end = tip.copy()
        end[0, :2] += opts.force_scale * f[:2]
        draw_arrow(draw, renderer.project(np.vstack([tip, end]), main_view), FORCE_RGBA, lw + 1)
    for tv, p in plan.marks:
        if tv <= t:
            x, y = renderer.project(p, main_view)[0]
            if np.isfinite(x) and np.isfinite(y):
                r = 2 * lw + 2
                draw.ellipse([x - r, y - r, x + r, y + r], outline=plan.violation_rgb, width=lw)
    if plan.side:
        draw.line([(plan.half, 0), (plan.half, opts.height)], fill=(12, 14, 20), width=2)


def _draw_panels(frame: NDArray[np.uint8], plan: _FramePlan, t: float) -> None:
    """The text panels at run time ``t`` (s): the layout's labels, the read-out, the key."""
    opts, half = plan.opts, plan.half
    if plan.side:
        draw_panel(frame[:, :half], [ReadoutLine(opts.run_label)], "bottom-left")
        draw_panel(
            frame[:, half:],
            [ReadoutLine(opts.ghost_label, _rgb(opts.ghost_rgba))],
            "bottom-left",
        )
    if opts.label:
        draw_panel(
            frame,
            _readout_lines(t, opts, plan.readout, plan.names, plan.violations, plan.has_safety),
            "top-left",
        )
    if plan.keys:
        draw_panel(frame, plan.keys, "top-right")
