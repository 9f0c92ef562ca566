"""The robot in a Viser scene, and the camera that frames it.

:class:`ViserRobot` builds a MuJoCo model's visible geoms as meshes under one scene node per body
(mjlab-style :class:`SceneSink`: ``setup`` / ``sync`` / ``close``), so a pose update moves one
node per moving body.  :func:`fit_camera` places a perspective camera so that given points (the
robot's mesh vertices and the drawn paths) fill the view.
"""

from __future__ import annotations

from typing import Any, Protocol

import mujoco
import numpy as np
import viser
from numpy.typing import ArrayLike, NDArray

from twin.visual.geometry import body_visuals

__all__ = ["SceneSink", "ViserRobot", "fit_camera", "inflated", "segments"]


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


def rgb255(rgba: ArrayLike) -> tuple[int, int, int]:
    """RGB(A) floats in [0, 1] as 0-255 integers."""
    r, g, b = (round(255 * float(np.clip(c, 0, 1))) for c in np.asarray(rgba)[:3])
    return (r, g, b)


def inflated(vertices: ArrayLike, faces: ArrayLike, distance: float) -> NDArray[np.float64]:
    """Vertices moved ``distance`` (m) along the mesh's vertex normals (outward for a closed,
    counter-clockwise mesh).

    Vertex normals are the normalised sums of the area-weighted normals of the faces around each
    vertex *position*, so vertices duplicated at a sharp edge move together and the surface
    stays closed.
    """
    v = np.asarray(vertices, dtype=float)
    if distance == 0 or len(v) == 0:
        return v.copy()
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # area-weighted
    _, where = np.unique(np.round(v / 1e-7).astype(np.int64), axis=0, return_inverse=True)
    where = where.reshape(-1)
    acc = np.zeros((int(where.max()) + 1, 3))
    for k in range(3):
        np.add.at(acc, where[f[:, k]], fn)
    n = acc[where]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return v + distance * np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def segments(points: NDArray[np.float64]) -> NDArray[np.float32]:
    """Polyline (n, 3) -> line segments (n - 1, 2, 3); a degenerate segment if n < 2."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        p = np.zeros((2, 3), dtype=np.float32) if len(p) == 0 else np.vstack([p, p])
    return np.stack([p[:-1], p[1:]], axis=1)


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
    cast_shadow : bool
        Whether the meshes cast and receive shadows (off by default: a shadow pass costs a
        software-WebGL browser a large part of its frame rate).
    inflate : float
        Grow every mesh by this distance (m) along its vertex normals: a ghost drawn in the
        same pose as the robot then shows as a skin around it instead of z-fighting with it.
    body_prefix : str, optional
        Only the bodies whose names start with this (e.g. ``"arm_"``: a patient's arm alone).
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
        cast_shadow: bool = False,
        inflate: float = 0.0,
        body_prefix: str | None = None,
    ) -> None:
        self.server = server
        self.model = model
        self.root = root
        self.rgba = rgba
        self.moving_only = moving_only
        self.resolution = resolution
        self.cast_shadow = bool(cast_shadow)
        self.inflate = float(inflate)
        self.body_prefix = body_prefix
        self._frames: dict[int, Any] = {}
        self._handles: list[Any] = []
        self._moving: list[int] = []
        self._local: dict[int, NDArray[np.float64]] = {}  # body id -> mesh vertices, body frame
        self._visible = True

    def setup(self) -> None:
        """Mesh the geoms and add them under ``root/<body>`` (planes become grids)."""
        m = self.model
        weld = m.body_weldid
        planes = (int(mujoco.mjtGeom.mjGEOM_PLANE),)  # drawn as grid lines by _add_planes
        for vis in body_visuals(m, resolution=self.resolution, skip_types=planes):
            moving = bool(weld[vis.body_id] != 0)
            if self.body_prefix is not None and not vis.name.startswith(self.body_prefix):
                continue
            if self.moving_only and not moving:
                continue
            frame = self.server.scene.add_frame(f"{self.root}/{vis.name}", show_axes=False)
            self._frames[vis.body_id] = frame
            if moving:
                self._moving.append(vis.body_id)
            self._local[vis.body_id] = np.concatenate([m.vertices for m, _ in vis.parts])
            for i, (mesh, rgba) in enumerate(vis.parts):
                colour = rgba if self.rgba is None else np.asarray(self.rgba)
                opacity = float(colour[3]) if colour[3] < 1 else None
                self._handles.append(
                    self.server.scene.add_mesh_simple(
                        f"{self.root}/{vis.name}/part{i}",
                        inflated(mesh.vertices, mesh.faces, self.inflate).astype(np.float32),
                        mesh.faces.astype(np.uint32),
                        color=rgb255(colour),
                        opacity=opacity,
                        flat_shading=False,
                        side="double",
                        cast_shadow=self.cast_shadow,
                        receive_shadow=self.cast_shadow,
                    )
                )
        data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, data)
        if not self.moving_only and self.body_prefix is None:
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

    def vertices(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """World positions (m) of every mesh vertex at the pose of ``data``, shape (n, 3)."""
        out = [v @ data.xmat[b].reshape(3, 3).T + data.xpos[b] for b, v in self._local.items()]
        return np.concatenate(out) if out else np.zeros((0, 3))

    def close(self) -> None:
        """Remove every scene object this robot added."""
        for h in [*self._handles, *self._frames.values()]:
            h.remove()
        self._handles.clear()
        self._frames.clear()
        self._moving.clear()
        self._local.clear()


def fit_camera(
    points: ArrayLike,
    *,
    azimuth: float,
    elevation: float,
    fov: float,
    aspect: float = 1.0,
    fill: float = 0.9,
    window: tuple[float, float] = (0.0, 1.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera position and look-at point (m) that frame ``points`` in a perspective view.

    The camera looks along the direction given by MuJoCo's free-camera angles (``azimuth``,
    ``elevation``, rad; z up).  Its distance is the nearest at which every point projects inside
    ``fill`` of the image's half-height and of the half-width of the horizontal ``window`` (a
    part of the image left free, e.g. beside a GUI panel), and it is aimed so that the points'
    image is centred in that window (a few fixed-point iterations: refit the distance, centre
    the projected extents).

    Parameters
    ----------
    points : array_like, shape (n, 3)
        What must be in view (m), e.g. a robot's mesh vertices and its paths.
    azimuth, elevation : float
        View direction (rad), as ``mjvCamera``: forward = (cos el cos az, cos el sin az, sin el).
    fov : float
        Vertical field of view (rad).
    aspect : float
        Image width / height.
    fill : float
        Fraction of the window's half-size the outermost point may reach, in (0, 1].
    window : (float, float)
        Left and right edges of the free part of the image, as fractions of its width.

    Returns
    -------
    position, look_at : ndarray, shape (3,)
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    x0, x1 = (float(w) for w in window)
    if len(p) == 0:
        raise ValueError("fit_camera needs at least one point")
    if not (0 < fov < np.pi and aspect > 0 and 0 < fill <= 1 and 0 <= x0 < x1 <= 1):
        raise ValueError(
            "need 0 < fov < pi, aspect > 0, 0 < fill <= 1, 0 <= window[0] < window[1] <= 1; "
            f"got fov {fov}, aspect {aspect}, fill {fill}, window {window}"
        )
    forward = np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight down or up
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_v = np.tan(fov / 2)
    tan_h = tan_v * aspect
    uc = (x0 + x1 - 1.0) * tan_h  # window centre, image-plane units (tan of the angle)
    hu = fill * (x1 - x0) * tan_h  # its half-width
    hv = fill * tan_v
    lo, hi = p.min(axis=0), p.max(axis=0)
    extent = max(float(np.linalg.norm(hi - lo)), 1e-3)
    centre = 0.5 * (lo + hi)
    d = extent
    for _ in range(12):
        rel = p - centre
        x, y, z = rel @ right, rel @ up, rel @ forward
        # a point at depth d + z is seen at x / (d + z): |x / (d + z) - uc| <= hu and
        # |y / (d + z)| <= hv give lower bounds on d (hu > |uc| as the window is inside)
        d = max(
            float(np.max((x - (uc + hu) * z) / (uc + hu))) if uc + hu > 0 else 0.0,
            float(np.max((-x + (uc - hu) * z) / (hu - uc))) if hu - uc > 0 else 0.0,
            float(np.max(np.abs(y) / hv - z)),
            float(np.max(-z)) + 0.05 * extent,  # every point in front of the camera
        )
        u, v = x / (d + z), y / (d + z)
        du, dv = 0.5 * (u.max() + u.min()) - uc, 0.5 * (v.max() + v.min())
        if abs(du) < 1e-3 * hu and abs(dv) < 1e-3 * hv:
            break
        centre = centre + d * (du * right + dv * up)  # aim so the extents centre in the window
    return centre - d * forward, centre
