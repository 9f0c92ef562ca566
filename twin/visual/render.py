"""Offscreen video of recorded runs: MP4 (imageio-ffmpeg) or GIF, EGL or OSMesa.

A recorded run (:class:`twin.record.RunRecord`) is replayed pose by pose — the actuated joint
angles of channel ``q`` are set and the closed loop is solved analytically
(:meth:`twin.plant.MujocoPlant.set_joint_angles`) — and drawn with MuJoCo's own renderer.  The
reference handle path (from ``q_ref``, through the same forward kinematics as the robot) and the
handle trail (from ``q``) are drawn into the scene as line geoms; a second run can be overlaid as a
translucent ghost (its robot drawn from a second ``MjData`` with ``mjv_addGeoms``).

Video time and run time are related by ``speed`` (run seconds per video second): ``speed = 10``
plays a 200 s run in 20 s (time-lapse).  Frame ``k`` shows the run at ``start + k speed / fps``.

The OpenGL backend is chosen here, not by MuJoCo's import-time ``MUJOCO_GL`` switch: ``MUJOCO_GL``
if it names ``egl``, ``osmesa`` or ``glfw``, otherwise EGL and then OSMesa, whichever loads.
"""

from __future__ import annotations

import importlib
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.record import RunRecord, usual_file_mode

__all__ = [
    "OffscreenRenderer",
    "Poser",
    "RecordTrack",
    "RenderError",
    "RenderResult",
    "VideoOptions",
    "frame_times",
    "poser_for",
    "render_run",
]

#: Run channels used to pose the robot, in order of preference (true angles, then encoder).
POSE_CHANNELS: tuple[str, ...] = ("q", "q_meas")

#: Site whose trajectory is drawn (the handle of the coupled robot; the crank tip on the bench).
TRACE_SITES: tuple[str, ...] = ("handle", "link1_tip")


class RenderError(RuntimeError):
    """Offscreen rendering is unavailable or a video cannot be written."""


class Poser(Protocol):
    """Something that places a MuJoCo model at given actuated joint angles.

    :class:`twin.plant.MujocoPlant` is one (it closes the parallelogram loop analytically).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    joint_names: tuple[str, ...]

    def set_joint_angles(self, q: ArrayLike) -> None:
        """Place the actuated joints at ``q`` (rad) and update kinematics (``mj_forward``)."""
        ...


def poser_for(record: RunRecord) -> Poser:
    """Return a :class:`twin.plant.MujocoPlant` of the scene a record was run on.

    Raises
    ------
    ValueError
        If the record names no MuJoCo scene (a run of the TS fuzzy model has none); pass a
        ``poser`` explicitly to draw such a run on a robot.
    """
    from twin.plant import MujocoPlant  # local: keeps this module light to import

    scene = record.meta.get("scene")
    if not scene:
        raise ValueError(
            "the record names no MuJoCo scene (meta['scene']); it was not run on a MuJoCo plant. "
            "Valid scenes are those of models.SCENES; pass poser= to choose one."
        )
    return MujocoPlant.from_scene(str(scene))


# ---------------------------------------------------------------------------------------------
# a run resampled for display


def _pose_channel(record: RunRecord) -> str:
    for name in POSE_CHANNELS:
        if name in record:
            return name
    raise ValueError(f"the record has none of the pose channels {POSE_CHANNELS}")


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
            raise ValueError("the record has no samples")
        names = tuple(rec.joint_names) or tuple(self.poser.joint_names)
        if names != tuple(self.poser.joint_names):
            raise ValueError(
                f"the record's joints {names} do not match the model's {self.poser.joint_names}"
            )
        self.channel = _pose_channel(rec)
        if self.max_path_points < 2:
            raise ValueError(f"max_path_points must be >= 2, got {self.max_path_points}")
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
        """Pose the model at time ``t`` (s)."""
        self.poser.set_joint_angles(self.q_at(t))

    def trail_until(self, t: float) -> NDArray[np.float64]:
        """Trail points up to time ``t`` (s), ending at the current site position (world, m)."""
        if len(self.trail) == 0:
            return self.trail
        k = int(np.searchsorted(self.path_t, t, side="right"))
        return np.vstack([self.trail[:k], self.poser.data.site_xpos[self.site][None]])


# ---------------------------------------------------------------------------------------------
# OpenGL context and MuJoCo's renderer


def _gl_context_class(backend: str | None) -> tuple[str, Any]:
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if backend is not None:
        candidates = [backend]
    elif env in ("egl", "osmesa", "glfw"):
        candidates = [env]
    else:
        candidates = ["egl", "osmesa"]
    errors = []
    for name in candidates:
        if name not in ("egl", "osmesa", "glfw"):
            raise ValueError(f"unknown GL backend {name!r}; valid: 'egl', 'osmesa', 'glfw'")
        try:
            return name, importlib.import_module(f"mujoco.{name}").GLContext
        except Exception as exc:  # ImportError, OSError, RuntimeError from the GL loaders
            errors.append(f"{name}: {exc}")
    raise RenderError(
        "no offscreen OpenGL backend could be loaded (" + "; ".join(errors) + "). Install EGL "
        "(libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL to one that is installed."
    )


@dataclass(kw_only=True)
class VideoOptions:
    """What a video shows and how it is encoded.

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
        camera, set by ``azimuth``, ``elevation`` (deg), ``distance`` (m) and ``lookat`` (m),
        each defaulting to the model's ``visual/global`` and ``statistic``.
    reference, trail : bool
        Draw the reference handle path / the handle trail.
    ghost_rgba, reference_rgba, trail_rgba : tuple of 4 floats
        Colours in [0, 1].
    line_width : float
        Width of the drawn paths in pixels.
    label : bool
        Print the run time in the top-left corner.
    reflection, shadow : bool
        MuJoCo's floor reflection and shadows (off: smaller GIFs).
    quality : int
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
    reference: bool = True
    trail: bool = True
    ghost_rgba: tuple[float, float, float, float] = (0.3, 0.6, 1.0, 0.25)
    reference_rgba: tuple[float, float, float, float] = (0.2, 0.9, 0.3, 1.0)
    trail_rgba: tuple[float, float, float, float] = (1.0, 0.35, 0.1, 1.0)
    line_width: float = 3.0
    label: bool = True
    reflection: bool = True
    shadow: bool = True
    quality: int = 7
    backend: str | None = None

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad option and its valid range."""
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or not 16 <= v <= 8192:
                raise ValueError(f"{name} must be an integer in [16, 8192] pixels, got {v!r}")
        for name in ("fps", "speed", "line_width"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not 1 <= self.quality <= 10:
            raise ValueError(f"quality must be in [1, 10], got {self.quality!r}")
        for name in ("ghost_rgba", "reference_rgba", "trail_rgba"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (4,) or np.any(v < 0) or np.any(v > 1):
                raise ValueError(f"{name} must be 4 values in [0, 1], got {getattr(self, name)!r}")


def frame_paths(
    model: mujoco.MjModel, *tracks: RecordTrack | None
) -> tuple[NDArray[np.float64], float]:
    """Free-camera ``lookat`` (m) and ``distance`` (m) that frame the robot base and the paths.

    The look-at point is the centre of the bounding box of the body origins (at the current
    pose) and every drawn path point; the distance is 2.6 times the box's half-diagonal, at
    least the model's extent.
    """
    points = []
    for tr in tracks:
        if tr is None:
            continue
        points.append(tr.trail)
        if tr.reference is not None:
            points.append(tr.reference)
        mujoco.mj_kinematics(tr.poser.model, tr.poser.data)
        points.append(tr.poser.data.xpos[1:])
    pts = np.concatenate([p for p in points if len(p)]) if points else np.zeros((0, 3))
    if len(pts) == 0:
        return np.asarray(model.stat.center, dtype=float).copy(), float(1.5 * model.stat.extent)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = 0.5 * float(np.linalg.norm(hi - lo))
    return 0.5 * (lo + hi), max(2.6 * half, float(model.stat.extent))


def frame_times(t0: float, t1: float, fps: float, speed: float) -> NDArray[np.float64]:
    """Run times (s) of the video frames covering ``[t0, t1]``: ``t0 + k speed / fps``.

    The count is ``floor((t1 - t0) fps / speed) + 1`` (the first frame shows ``t0``).
    """
    if t1 < t0:
        raise ValueError(f"end time {t1} s is before start time {t0} s")
    n = int(np.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    return t0 + np.arange(n) * (speed / fps)


class OffscreenRenderer:
    """MuJoCo's renderer on an offscreen OpenGL context, with overlays.

    Parameters
    ----------
    model : mujoco.MjModel
        The model drawn.  Its offscreen buffer is enlarged to ``width`` x ``height`` if needed.
    width, height : int
        Image size in pixels.
    backend : str or None
        GL backend (see the module docstring).
    max_geom : int
        Capacity of the scene (model geoms, ghost geoms and path segments).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 640,
        height: int = 480,
        *,
        backend: str | None = None,
        max_geom: int = 4000,
    ) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        g = model.vis.global_
        g.offwidth = max(int(g.offwidth), self.width)
        g.offheight = max(int(g.offheight), self.height)
        self.backend, cls = _gl_context_class(backend)
        try:
            self._gl = cls(self.width, self.height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as exc:
            raise RenderError(f"cannot create a {self.backend} OpenGL context: {exc}") from exc
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, self.camera)
        self._perturb = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._closed = False

    # -- camera
    def set_camera(
        self,
        name: str | None = None,
        *,
        azimuth: float | None = None,
        elevation: float | None = None,
        distance: float | None = None,
        lookat: ArrayLike | None = None,
    ) -> None:
        """Use a named model camera, or the free camera with the given overrides (deg, m)."""
        cam = mujoco.MjvCamera()
        if name is not None:
            cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cid < 0:
                names = [self.model.camera(i).name for i in range(self.model.ncam)]
                raise ValueError(f"the model has no camera {name!r}; valid cameras: {names}")
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cid
        else:
            mujoco.mjv_defaultFreeCamera(self.model, cam)
            if azimuth is not None:
                cam.azimuth = azimuth
            if elevation is not None:
                cam.elevation = elevation
            if distance is not None:
                cam.distance = distance
            if lookat is not None:
                cam.lookat[:] = np.asarray(lookat, dtype=float).reshape(3)
        self.camera = cam

    # -- scene building
    def update(self, data: mujoco.MjData) -> None:
        """Rebuild the scene from ``data`` (all geom categories)."""
        mujoco.mjv_updateScene(
            self.model,
            data,
            self.option,
            None,
            self.camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self.scene,
        )

    def add_ghost(self, data: mujoco.MjData, rgba: ArrayLike) -> None:
        """Add the moving geoms of ``data`` (same model) tinted with ``rgba`` (translucent)."""
        start = self.scene.ngeom
        mujoco.mjv_addGeoms(
            self.model,
            data,
            self.option,
            self._perturb,
            int(mujoco.mjtCatBit.mjCAT_DYNAMIC),
            self.scene,
        )
        colour = np.asarray(rgba, dtype=np.float32)
        for i in range(start, self.scene.ngeom):
            geom = self.scene.geoms[i]
            geom.rgba[:] = colour
            geom.matid = -1  # drop material textures so the tint shows
            geom.segid = -1

    def add_polyline(self, points: NDArray[np.float64], rgba: ArrayLike, width: float) -> int:
        """Add a polyline of line geoms (width in pixels); returns the number of segments added.

        Segments beyond the scene's capacity are dropped.
        """
        pts = np.asarray(points, dtype=float)
        if len(pts) < 2:
            return 0
        colour = np.asarray(rgba, dtype=np.float32)
        room = self.scene.maxgeom - self.scene.ngeom
        nseg = min(len(pts) - 1, room)
        mat = np.eye(3).ravel()
        zero = np.zeros(3)
        for i in range(nseg):
            geom = self.scene.geoms[self.scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zero, zero, mat, colour)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, pts[i], pts[i + 1])
            geom.category = mujoco.mjtCatBit.mjCAT_DECOR
            self.scene.ngeom += 1
        return nseg

    # -- pixels
    def render(self, *, out: NDArray[np.uint8] | None = None, text: str | None = None) -> Any:
        """Draw the scene; return RGB pixels, shape (height, width, 3), uint8, top row first."""
        if self._closed:
            raise RenderError("render called after close()")
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._ctx)
        if text:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._rect,
                text,
                "",
                self._ctx,
            )
        buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(buf, None, self._rect, self._ctx)
        img = buf[::-1]
        if out is not None:
            out[:] = img
            return out
        return np.ascontiguousarray(img)

    def segmentation(self) -> NDArray[np.int32]:
        """Render MuJoCo's segmentation of the current scene: geom id per pixel (-1: none).

        Only model geoms (``objtype == mjOBJ_GEOM``) are reported; overlays and ghosts are -1.
        """
        self._gl.make_current()
        flags = self.scene.flags
        old = flags.copy()
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            mujoco.mjr_render(self._rect, self.scene, self._ctx)
            buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(buf, None, self._rect, self._ctx)
        finally:
            flags[:] = old
        seg = buf[::-1].astype(np.int64)
        segid = seg[..., 0] + seg[..., 1] * 256 + seg[..., 2] * 65536 - 1
        lut = np.full(self.scene.ngeom + 2, -1, dtype=np.int32)
        for i in range(self.scene.ngeom):
            g = self.scene.geoms[i]
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid] = g.objid
        return lut[np.clip(segid, -1, len(lut) - 2)]

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._gl.make_current()
            self._ctx.free()
        finally:
            self._gl.free()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown
        try:
            self.close()
        except Exception:
            pass


# ---------------------------------------------------------------------------------------------
# video writers


class _Writer(Protocol):
    def append(self, frame: NDArray[np.uint8]) -> None: ...
    def finish(self) -> None: ...
    def abort(self) -> None: ...


class _FfmpegWriter:
    """MP4 through imageio-ffmpeg, into a temporary file renamed on success.

    Frames go to ffmpeg from a background thread through a small queue, so drawing the next
    frame overlaps handing the previous one to the encoder.
    """

    def __init__(self, path: Path, fps: float, quality: int, size: tuple[int, int]) -> None:
        import queue
        import threading

        import imageio_ffmpeg

        self.path = path
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.tmp),
            size,
            fps=fps,
            codec="libx264",
            quality=quality,
            pix_fmt_out="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
            # encoding shares the CPU with a software GL renderer: keep it cheap
            output_params=["-preset", "veryfast"],
        )
        self._gen.send(None)  # start ffmpeg
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=4)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._feed, name="ffmpeg-feed", daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._gen.send(item)
                except BaseException as exc:  # surfaced by append/finish
                    self._error = exc

    def _check(self) -> None:
        if self._error is not None:
            raise RenderError(f"ffmpeg failed writing {str(self.path)!r}: {self._error}")

    def append(self, frame: NDArray[np.uint8]) -> None:
        self._check()
        self._queue.put(np.ascontiguousarray(frame).tobytes())

    def _close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        self._gen.close()

    def finish(self) -> None:
        self._close()
        self._check()
        os.replace(self.tmp, self.path)
        usual_file_mode(self.path)

    def abort(self) -> None:
        try:
            self._close()
        finally:
            self.tmp.unlink(missing_ok=True)


class _GifWriter:
    """GIF through imageio (Pillow), frames kept in memory, written atomically."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.fps = fps
        self.frames: list[NDArray[np.uint8]] = []

    def append(self, frame: NDArray[np.uint8]) -> None:
        self.frames.append(frame.copy())

    def finish(self) -> None:
        import io

        import imageio.v3 as iio3

        from twin.record import atomic_write_bytes

        buf = io.BytesIO()
        iio3.imwrite(
            buf,
            np.stack(self.frames),
            extension=".gif",
            duration=1000.0 / self.fps,
            loop=0,
        )
        atomic_write_bytes(self.path, buf.getvalue())

    def abort(self) -> None:
        self.frames.clear()


VIDEO_FORMATS: tuple[str, ...] = (".mp4", ".gif")


def _check_format(path: Path) -> None:
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise ValueError(
            f"video format {suffix or '(none)'!r} not supported; valid: '.mp4', '.gif'"
        )


def _writer(path: Path, fps: float, quality: int, size: tuple[int, int]) -> _Writer:
    _check_format(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        return _FfmpegWriter(path, fps, quality, size)
    return _GifWriter(path, fps)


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

    Parameters
    ----------
    record : RunRecord
        The run (channel ``q`` or ``q_meas``; ``q_ref`` for the reference path).
    out : path-like
        ``.mp4`` or ``.gif``.  Written atomically.
    ghost : RunRecord, optional
        A second run drawn as a translucent ghost on the same robot (same joint names), e.g. the
        decoupled prediction against the coupled run.  Clamped to its own time span.
    options : VideoOptions, optional
        Size, fps, time-lapse, camera, overlays.
    poser, ghost_poser : Poser, optional
        Models to pose; default a :class:`twin.plant.MujocoPlant` of ``record.meta['scene']``
        (the ghost is drawn on a second instance of the primary's model).
    progress : bool
        Show a tqdm progress bar on stderr.
    on_frame : callable, optional
        Called with ``(index, rgb)`` for every frame (e.g. to keep a still).

    Returns
    -------
    RenderResult
    """
    from tqdm import tqdm

    opts = options or VideoOptions()
    opts.validate()
    path = Path(out)
    _check_format(path)
    poser = poser or poser_for(record)
    track = RecordTrack(record, poser)
    gtrack = None
    if ghost is not None:
        if ghost_poser is None:
            from twin.plant import MujocoPlant

            ghost_poser = MujocoPlant.from_scene(str(getattr(poser, "scene", "coupled")))
        gtrack = RecordTrack(ghost, ghost_poser)
    t0 = track.t0 if opts.start is None else float(opts.start)
    t1 = track.t1 if opts.end is None else float(opts.end)
    if not (track.t0 <= t0 <= track.t1 and t0 <= t1):
        raise ValueError(
            f"start/end ({t0}, {t1}) s must satisfy {track.t0} <= start <= end, start <= "
            f"{track.t1} (the record's span)"
        )
    times = frame_times(t0, t1, opts.fps, opts.speed)

    wall0 = time.perf_counter()
    render_s = 0.0
    renderer = OffscreenRenderer(poser.model, opts.width, opts.height, backend=opts.backend)
    writer = _writer(path, opts.fps, opts.quality, (opts.width, opts.height))
    frame = np.empty((opts.height, opts.width, 3), dtype=np.uint8)
    try:
        lookat, distance = opts.lookat, opts.distance
        if opts.camera is None and (lookat is None or distance is None):
            auto_lookat, auto_distance = frame_paths(poser.model, track, gtrack)
            lookat = auto_lookat if lookat is None else lookat
            distance = auto_distance if distance is None else distance
        renderer.set_camera(
            opts.camera,
            azimuth=opts.azimuth,
            elevation=opts.elevation,
            distance=distance,
            lookat=lookat,
        )
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = opts.reflection
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = opts.shadow
        bar = tqdm(total=len(times), unit="frame", disable=not progress, desc=path.name)
        for k, t in enumerate(times):
            r0 = time.perf_counter()
            if gtrack is not None:
                gtrack.pose(float(t))
            track.pose(float(t))
            renderer.update(poser.data)
            if gtrack is not None:
                renderer.add_ghost(gtrack.poser.data, opts.ghost_rgba)
            if opts.reference and track.reference is not None:
                renderer.add_polyline(track.reference, opts.reference_rgba, opts.line_width)
            if opts.trail:
                renderer.add_polyline(track.trail_until(float(t)), opts.trail_rgba, opts.line_width)
                if gtrack is not None:
                    ghost_line = (*opts.ghost_rgba[:3], 0.8)
                    renderer.add_polyline(gtrack.trail_until(float(t)), ghost_line, opts.line_width)
            text = f"t = {t:6.2f} s" + (f"  (x{opts.speed:g})" if opts.speed != 1 else "")
            renderer.render(out=frame, text=text if opts.label else None)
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
