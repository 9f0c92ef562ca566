"""MuJoCo's renderer on an offscreen OpenGL context: quality presets, camera fitting, projection.

The OpenGL backend is chosen here, not by MuJoCo's import-time ``MUJOCO_GL`` switch: ``MUJOCO_GL``
if it names ``egl``, ``osmesa`` or ``glfw``, otherwise EGL and then OSMesa, whichever loads.

Cost on a software renderer (Mesa llvmpipe): the shadow pass and multisampling dominate, so the
presets of :data:`QUALITY_PRESETS` set the shadow map size, the MSAA samples and the floor
reflection, which MuJoCo reads when its GL context is made (``visual/quality`` of the model; the
caller's model keeps its own values).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import RenderError, RenderOptionError

__all__ = [
    "QUALITY_PRESETS",
    "OffscreenRenderer",
    "RenderError",
    "RenderQuality",
    "fit_free_camera",
]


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
            raise RenderOptionError(f"unknown GL backend {name!r}; valid: 'egl', 'osmesa', 'glfw'")
        try:
            return name, importlib.import_module(f"mujoco.{name}").GLContext
        except Exception as exc:  # ImportError, OSError, RuntimeError from the GL loaders
            errors.append(f"{name}: {exc}")
    raise RenderOptionError(
        "no offscreen OpenGL backend could be loaded (" + "; ".join(errors) + "). Install EGL "
        "(libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL to one that is installed."
    )


@dataclass(frozen=True)
class RenderQuality:
    """Renderer settings of a quality preset.

    Attributes
    ----------
    name : str
        Preset name.
    shadowsize : int
        Shadow map size, texels per side; 0: no shadows.
    msaa : int
        Multisample anti-aliasing samples (0: off).
    reflection : bool
        MuJoCo's floor reflection (the robot only: paths and overlays are drawn in 2-D after the
        scene, so they are never reflected).
    """

    name: str
    shadowsize: int
    msaa: int
    reflection: bool


#: Quality presets.  ``fast`` is fitted to software rendering (Mesa llvmpipe): the shadow pass and
#: multisampling dominate its cost, a 1024 shadow map without MSAA or reflection costs about 4.3x
#: less CPU a frame than ``high`` at 640x480 (``benchmarks/bench_render.py``).  ``high`` is the
#: model's own setting (``visual/quality``: 4096 shadow map, 4x MSAA) with the floor reflection.
QUALITY_PRESETS: dict[str, RenderQuality] = {
    "fast": RenderQuality("fast", shadowsize=1024, msaa=0, reflection=False),
    "high": RenderQuality("high", shadowsize=4096, msaa=4, reflection=True),
}


def _free_camera_axes(azimuth: float, elevation: float) -> tuple[NDArray, NDArray, NDArray]:
    """(forward, up, right) unit vectors of MuJoCo's free camera (angles in deg)."""
    az, el = np.radians(azimuth), np.radians(elevation)
    fwd = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    return fwd, up, np.cross(fwd, up)


def fit_free_camera(
    points: ArrayLike,
    radii: ArrayLike | None,
    *,
    azimuth: float,
    elevation: float,
    fovy: float,
    aspect: float,
    margin: float = 0.05,
    top_band: float = 0.0,
) -> tuple[NDArray[np.float64], float]:
    """Look-at point (m) and distance (m) of the closest free camera that sees every point.

    Every point, grown by its radius (m), must project inside the image less ``margin`` (share
    of the width / height) on each side and less ``top_band`` (share of the height, e.g. kept for
    text panels) at the top, for a pinhole camera of vertical field of view ``fovy`` (deg),
    width/height ``aspect`` and the given ``azimuth`` / ``elevation`` (deg).

    With ``t = tan(fovy / 2)`` and, for a point at ``v`` from the bounding box's centre, right /
    up / forward components ``x, y, z``: sideways ``|x| <= aspect t (1 - 2 margin) (z + d)``
    (a lower bound on the distance ``d``, closed form); vertically, with the look-at point moved
    by ``s`` along the camera's up axis, ``-lo (z + d) <= y - s <= hi (z + d)`` where
    ``lo = t (1 - 2 margin)`` and ``hi = t (1 - 2 margin - 2 top_band)``: feasible ``s`` exist
    from some ``d`` on (both bounds are monotone in ``d``), found by bisection.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        raise RenderOptionError("fit_free_camera needs at least one point")
    r = (
        np.zeros(len(pts))
        if radii is None
        else np.broadcast_to(np.asarray(radii, float), (len(pts),))
    )
    if not 0 <= margin < 0.5:
        raise RenderOptionError(f"margin must be in [0, 0.5), got {margin}")
    if not 0 <= top_band < 1 - 2 * margin:
        raise RenderOptionError(f"top_band must be in [0, {1 - 2 * margin:g}), got {top_band}")
    lo_pt, hi_pt = (pts - r[:, None]).min(axis=0), (pts + r[:, None]).max(axis=0)
    centre = 0.5 * (lo_pt + hi_pt)
    fwd, up, right = _free_camera_axes(azimuth, elevation)
    t = np.tan(np.radians(fovy) / 2)
    lo, hi = t * (1 - 2 * margin), t * (1 - 2 * margin - 2 * top_band)
    v = pts - centre
    x, y, z = v @ right, v @ up, v @ fwd
    # nearer by r along the view, wider by r sideways: conservative for a sphere
    d_min = float(np.max((np.abs(x) + r) / (aspect * lo) - z + r))

    def shift_range(d: float) -> tuple[float, float]:
        depth = z + d - r
        return float(np.max(y + r - hi * depth)), float(np.min(y - r + lo * depth))

    d_lo = max(d_min, 1e-3)
    d_hi = d_lo
    for _ in range(60):
        s0, s1 = shift_range(d_hi)
        if s0 <= s1:
            break
        d_hi *= 2
    if shift_range(d_lo)[0] <= shift_range(d_lo)[1]:
        d_hi = d_lo
    for _ in range(60):
        if d_hi - d_lo <= 1e-7 * d_hi:
            break
        mid = 0.5 * (d_lo + d_hi)
        s0, s1 = shift_range(mid)
        d_lo, d_hi = (d_lo, mid) if s0 <= s1 else (mid, d_hi)
    s0, s1 = shift_range(d_hi)
    return centre + 0.5 * (s0 + s1) * up, float(d_hi)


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
    shadowsize : int or None
        Shadow map size (texels per side); ``None``: the model's ``visual/quality/shadowsize``.
        ``0`` keeps a 1-texel map (turn shadows off with the scene flag, see :meth:`set_quality`).
    msaa : int or None
        Multisample anti-aliasing samples of the offscreen buffer (0 = off); ``None``: the
        model's ``visual/quality/offsamples``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 640,
        height: int = 480,
        *,
        backend: str | None = None,
        max_geom: int = 4000,
        shadowsize: int | None = None,
        msaa: int | None = None,
    ) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        g = model.vis.global_
        g.offwidth = max(int(g.offwidth), self.width)
        g.offheight = max(int(g.offheight), self.height)
        q = model.vis.quality
        self.shadowsize = int(q.shadowsize) if shadowsize is None else int(shadowsize)
        self.msaa = int(q.offsamples) if msaa is None else int(msaa)
        if not 0 <= self.shadowsize <= 16384:
            raise RenderOptionError(
                f"shadowsize must be in [0, 16384] texels, got {self.shadowsize}"
            )
        if self.msaa not in (0, 1, 2, 4, 8, 16):
            raise RenderOptionError(
                f"msaa must be one of 0, 1, 2, 4, 8, 16 samples, got {self.msaa}"
            )
        self.backend, cls = _gl_context_class(backend)
        saved = (int(q.shadowsize), int(q.offsamples))
        try:
            self._gl = cls(self.width, self.height)
            self._gl.make_current()
            # the context reads its shadow map size and MSAA samples from the model: set them for
            # its creation only, the caller's model keeps its own
            q.shadowsize, q.offsamples = max(self.shadowsize, 1), self.msaa
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as exc:
            raise RenderOptionError(
                f"cannot create a {self.backend} OpenGL context: {exc}"
            ) from exc
        finally:
            q.shadowsize, q.offsamples = saved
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
                raise RenderOptionError(f"the model has no camera {name!r}; valid cameras: {names}")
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

    def add_ghost(self, data: mujoco.MjData, rgba: ArrayLike, inflate: float = 0.002) -> None:
        """Add the moving geoms of ``data`` (same model) tinted with ``rgba`` (translucent).

        Each ghost geom is grown by ``inflate`` (m) in every size parameter.
        """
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
            # a little larger than the robot: where both poses agree the ghost's surface encloses
            # the robot's instead of fighting it for the same depth (speckles)
            geom.size[:] = np.asarray(geom.size) + inflate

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
    def _viewport(self, viewport: tuple[int, int, int, int] | None) -> mujoco.MjrRect:
        if viewport is None:
            return self._rect
        x, y, w, h = (int(v) for v in viewport)
        if not (
            0 <= x and 0 <= y and w > 0 and h > 0 and x + w <= self.width and y + h <= self.height
        ):
            raise RenderOptionError(
                f"viewport {viewport} (left, top, width, height) must lie inside the "
                f"{self.width}x{self.height} image"
            )
        return mujoco.MjrRect(x, self.height - y - h, w, h)  # MuJoCo counts rows from the bottom

    def draw(self, viewport: tuple[int, int, int, int] | None = None) -> None:
        """Draw the scene into the whole image or into ``viewport`` (left, top, width, height;
        pixels from the top-left corner) of it; read the pixels with :meth:`read`."""
        if self._closed:
            raise RenderOptionError("render called after close()")
        self._gl.make_current()
        mujoco.mjr_render(self._viewport(viewport), self.scene, self._ctx)

    def read(self, out: NDArray[np.uint8] | None = None) -> Any:
        """RGB pixels of the whole image, shape (height, width, 3), uint8, top row first."""
        buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(buf, None, self._rect, self._ctx)
        img = buf[::-1]
        if out is not None:
            out[:] = img
            return out
        return np.ascontiguousarray(img)

    def render(self, *, out: NDArray[np.uint8] | None = None, text: str | None = None) -> Any:
        """Draw the scene; return RGB pixels, shape (height, width, 3), uint8, top row first."""
        self.draw()
        if text:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._rect,
                text,
                "",
                self._ctx,
            )
        return self.read(out)

    def project(
        self, points: ArrayLike, viewport: tuple[int, int, int, int] | None = None
    ) -> NDArray[np.float64]:
        """Pixel coordinates ``(x, y)`` (x right, y down, from the image's top-left corner) of
        world points (m), through the camera of the last :meth:`update` (MuJoCo's own scene
        cameras, averaged over the two eyes as ``mjr_render`` does without stereo, and their
        frustum), for a scene drawn into the whole image or into ``viewport`` (see :meth:`draw`).
        Shape (N, 2); points at or behind the near plane are ``nan``.
        """
        vx, vy, vw, vh = (0, 0, self.width, self.height) if viewport is None else viewport
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        # the scene holds one camera per eye, ipd apart; without stereo MuJoCo draws their average
        cam = mujoco.mjv_averageCamera(self.scene.camera[0], self.scene.camera[1])
        fwd = np.asarray(cam.forward, float)
        up = np.asarray(cam.up, float)
        right = np.cross(fwd, up)
        v = pts - np.asarray(cam.pos, float)
        z = v @ fwd
        near = float(cam.frustum_near)
        with np.errstate(divide="ignore", invalid="ignore"):
            if cam.orthographic:
                xs, ys = v @ right, v @ up
            else:
                xs, ys = (v @ right) * near / z, (v @ up) * near / z
        c = float(cam.frustum_center)
        bottom, top = float(cam.frustum_bottom), float(cam.frustum_top)
        # mjr_render fits the frustum's half-width to the viewport's aspect ratio
        w = 0.5 * (top - bottom) * vw / vh
        px = vx + (xs - (c - w)) / (2 * w) * vw
        py = vy + (top - ys) / (top - bottom) * vh
        out = np.stack([px, py], axis=1)
        out[z <= near] = np.nan
        return out

    def set_flags(self, *, shadow: bool, reflection: bool) -> None:
        """Turn MuJoCo's shadows and floor reflection on or off."""
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadow)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflection)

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
