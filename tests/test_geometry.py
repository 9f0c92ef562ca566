"""Geom -> mesh conversion checked against MuJoCo's own geometry.

Expected values come from MuJoCo, not from :mod:`twin.visual.geometry`: ray distances from
``mj_ray`` /
``mju_rayGeom``, volumes from the body masses MuJoCo derives from geom volumes and a density,
bounding boxes from ``geom_aabb``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from twin.visual.geometry import (
    SUPPORTED_GEOM_TYPES,
    TriMesh,
    body_visuals,
    geom_to_mesh,
    model_geom_mesh,
)

DENSITY = 1000.0
RES = 32

# One body per geom, 3 m apart so that a ray aimed at one geom cannot meet another first.  The
# mesh is a deliberately off-centre, rotated triangular prism: MuJoCo re-centres mesh vertices
# on compilation and moves the geom frame instead, which model_geom_mesh must follow.
XML = f"""
<mujoco>
  <compiler angle="radian"/>
  <asset>
    <mesh name="prism"
          vertex="0.3 0.1 0  0.5 0.1 0  0.3 0.4 0  0.3 0.1 0.2  0.5 0.1 0.2  0.3 0.4 0.2"/>
    <hfield name="terrain" nrow="3" ncol="4" size="0.4 0.3 0.1 0.05"
            elevation="0 1 2 3  4 5 6 7  8 9 10 11"/>
  </asset>
  <worldbody>
    <body name="b_sphere" pos="0 0 0">
      <geom name="sphere" type="sphere" size="0.11" density="{DENSITY}"/>
    </body>
    <body name="b_capsule" pos="3 0 0" quat="0.9 0.3 0.2 0.1">
      <geom name="capsule" type="capsule" size="0.05 0.12" pos="0.02 0 0.01" density="{DENSITY}"/>
    </body>
    <body name="b_ellipsoid" pos="6 0 0" euler="0.3 -0.2 0.7">
      <geom name="ellipsoid" type="ellipsoid" size="0.09 0.05 0.14" density="{DENSITY}"/>
    </body>
    <body name="b_cylinder" pos="9 0 0" euler="1.0 0.4 0">
      <geom name="cylinder" type="cylinder" size="0.06 0.1" density="{DENSITY}"/>
    </body>
    <body name="b_box" pos="12 0 0" euler="0.2 0.5 -0.4">
      <geom name="box" type="box" size="0.07 0.03 0.11" density="{DENSITY}"/>
    </body>
    <body name="b_mesh" pos="15 0 0" euler="0.5 0.1 0.9">
      <geom name="mesh" type="mesh" mesh="prism" density="{DENSITY}"/>
    </body>
    <geom name="plane" type="plane" size="0.4 0.25 0.1" pos="18 0 -0.2" euler="0 0 0.3"/>
    <geom name="hfield" type="hfield" hfield="terrain" pos="21 0 0" euler="0 0 0.6"/>
  </worldbody>
</mujoco>
"""

CURVED = ("sphere", "capsule", "ellipsoid", "cylinder")
EXACT = ("box", "mesh")


@pytest.fixture(scope="module")
def model_data() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _gid(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def _world_mesh(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> TriMesh:
    g = _gid(model, name)
    return model_geom_mesh(model, g, resolution=RES).transformed(
        data.geom_xpos[g], data.geom_xmat[g]
    )


def _ray_mesh(mesh: TriMesh, origin: np.ndarray, direction: np.ndarray) -> float:
    """Nearest hit distance of a ray with a triangle mesh (Moller-Trumbore), -1 when missed."""
    a, b, c = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    tol = 1e-12
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t > 0)
    return float(t[hit].min()) if hit.any() else -1.0


def _directions(n: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _inner_scale() -> float:
    # Every face of a tessellation with vertices on the surface and angular edge length <= alpha
    # lies at radius >= r * sqrt(cos alpha) (a convex combination of unit vectors whose pairwise
    # angles are <= alpha has norm >= sqrt(cos alpha)).  Longitude and latitude steps are both
    # 2*pi/RES, so a quad diagonal spans at most sqrt(2) * 2*pi/RES.
    alpha = np.sqrt(2.0) * 2.0 * np.pi / RES
    return float(np.sqrt(np.cos(alpha)))


@pytest.mark.parametrize("name", CURVED + EXACT)
def test_ray_hits_match_mujoco(model_data, name):
    model, data = model_data
    g = _gid(model, name)
    mesh = _world_mesh(model, data, name)
    centre = data.geom_xpos[g]
    inner_size = model.geom_size[g].copy()
    if name in CURVED:  # a shape of the same type shrunk to the tessellation's inner bound
        k = _inner_scale()
        if name == "ellipsoid":
            inner_size *= k
        else:
            inner_size[0] *= k
    for d in _directions(48, seed=7):
        start = centre + d * (model.geom_rbound[g] + 0.3)
        mj = mujoco.mj_ray(model, data, start, -d, None, 1, -1, np.zeros(1, np.int32))
        ours = _ray_mesh(mesh, start, -d)
        if name in EXACT:
            assert ours == pytest.approx(mj, abs=1e-9)
        else:
            inner = mujoco.mju_rayGeom(
                centre, data.geom_xmat[g], inner_size, start, -d, int(model.geom_type[g])
            )
            assert mj > 0 and inner > 0
            assert mj - 1e-9 <= ours <= inner + 1e-9


def test_volume_matches_mujoco_mass(model_data):
    model, _ = model_data
    for name in CURVED + EXACT:
        g = _gid(model, name)
        mesh = model_geom_mesh(model, g, resolution=RES)
        true_volume = model.body_mass[model.geom_bodyid[g]] / DENSITY
        if name in EXACT:
            # MuJoCo stores mesh vertices in float32: agreement to float32 precision
            assert mesh.volume == pytest.approx(true_volume, rel=1e-6), name
        else:
            # Inscribed: smaller than the solid, but not smaller than the inner-bound solid.
            assert _inner_scale() ** 3 * true_volume <= mesh.volume <= true_volume, name
            # and the error shrinks ~ 1/res^2: res 128 is 16x closer than res 32
            fine = model_geom_mesh(model, g, resolution=4 * RES).volume
            assert true_volume - fine < (true_volume - mesh.volume) / 10, name


def test_extents_match_geom_aabb(model_data):
    model, _ = model_data
    for name in CURVED + EXACT:
        g = _gid(model, name)
        v = model_geom_mesh(model, g, resolution=RES).vertices
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        np.testing.assert_allclose(v.min(axis=0), centre - half, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(v.max(axis=0), centre + half, atol=1e-9, err_msg=name)


def test_plane_matches_rays_from_above(model_data):
    model, data = model_data
    g = _gid(model, "plane")
    mesh = _world_mesh(model, data, "plane")
    rng = np.random.default_rng(3)
    R = data.geom_xmat[g].reshape(3, 3)
    for _ in range(30):
        local = np.array([*rng.uniform(-0.38, 0.38, 1), *rng.uniform(-0.24, 0.24, 1), 1.0])
        start = data.geom_xpos[g] + R @ local
        down = -R[:, 2]
        mj = mujoco.mj_ray(model, data, start, down, None, 1, -1, np.zeros(1, np.int32))
        assert _ray_mesh(mesh, start, down) == pytest.approx(mj, abs=1e-9)
    np.testing.assert_allclose(np.ptp(mesh.vertices @ R, axis=0), [0.8, 0.5, 0.0], atol=1e-12)


def test_hfield_nodes_match_rays_from_above(model_data):
    model, data = model_data
    g = _gid(model, "hfield")
    mesh = _world_mesh(model, data, "hfield")
    rx, ry = model.hfield_size[0, :2]
    R = data.geom_xmat[g].reshape(3, 3)
    for x in np.linspace(-rx, rx, 4)[1:-1]:  # interior nodes (edges are ambiguous for rays)
        for y in np.linspace(-ry, ry, 3)[1:-1]:
            start = data.geom_xpos[g] + R @ np.array([x, y, 1.0])
            down = -R[:, 2]
            mj = mujoco.mj_ray(model, data, start, down, None, 1, -1, np.zeros(1, np.int32))
            assert mj > 0
            assert _ray_mesh(mesh, start, down) == pytest.approx(mj, abs=1e-9)
    # a closed solid from -z_bottom to the elevation: volume > base slab volume
    assert mesh.volume > 4 * rx * ry * model.hfield_size[0, 3]


@pytest.mark.parametrize("name", (*CURVED, "box"))
def test_closed_and_outward(model_data, name):
    model, _ = model_data
    mesh = model_geom_mesh(model, _gid(model, name), resolution=RES)
    # watertight once coincident vertices (sharp edges are split for shading) are welded: every
    # directed edge appears once and its reverse once
    _, weld = np.unique(np.round(mesh.vertices, 12), axis=0, return_inverse=True)
    f = weld.ravel()[mesh.faces]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = {tuple(x) for x in e.tolist()}
    assert len(directed) == len(e)
    assert all((b, a) in directed for a, b in directed)
    # outward: each face normal points away from the (convex) geom centre
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals(), centroids) > 0)


def test_body_visuals_in_body_frames():
    xml = """
    <mujoco><worldbody>
      <body name="arm" pos="0.1 0.2 0.3" euler="0.2 0.3 0.4">
        <joint type="hinge" axis="0 0 1"/>
        <geom type="box" size="0.1 0.02 0.02" pos="0.1 0 0" rgba="1 0 0 1"/>
        <geom type="capsule" size="0.02 0.05" pos="0 0 0.05" euler="1 0 0" rgba="0 1 0 1"/>
        <geom type="sphere" size="0.03" pos="0.2 0 0" rgba="1 0 0 1"/>
        <geom type="sphere" size="0.5" group="3" rgba="0 0 1 1"/>
        <geom type="sphere" size="0.5" rgba="0 0 1 0"/>
      </body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.7
    mujoco.mj_forward(model, data)
    (arm,) = body_visuals(model, resolution=16)
    assert arm.name == "arm"
    assert len(arm.parts) == 2  # red (box + sphere) and green (capsule); hidden ones dropped
    world = TriMesh.merge(
        [m.transformed(data.xpos[arm.body_id], data.xmat[arm.body_id]) for m, _ in arm.parts]
    )
    # the merged body-frame mesh, placed at the body's pose, has the box's top face exactly where
    # MuJoCo's ray (visible groups only) meets it
    box = 0  # first geom of the body
    R = data.geom_xmat[box].reshape(3, 3)
    start = data.geom_xpos[box] + R @ np.array([0.05, 0.0, 1.0])
    down = -R[:, 2]
    mj = mujoco.mj_ray(
        model,
        data,
        start,
        down,
        np.array([1, 0, 0, 0, 0, 0], np.uint8),
        1,
        -1,
        np.zeros(1, np.int32),
    )
    assert _ray_mesh(world, start, down) == pytest.approx(mj, abs=1e-9)


def test_body_visual_colours_are_the_ones_mujoco_draws():
    """A geom's own rgba overrides its material's unless left at the default (mjv_updateScene)."""
    xml = """
    <mujoco>
      <asset><material name="green" rgba="0 1 0 1"/></asset>
      <worldbody>
        <geom type="sphere" size="0.1" material="green"/>
        <geom type="sphere" size="0.1" pos="1 0 0" material="green" rgba="1 0 0 1"/>
        <geom type="sphere" size="0.1" pos="2 0 0" rgba="0 0 1 1"/>
        <geom type="sphere" size="0.1" pos="3 0 0"/>
      </worldbody>
    </mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=10)
    mujoco.mjv_updateScene(
        model,
        data,
        mujoco.MjvOption(),
        None,
        mujoco.MjvCamera(),
        mujoco.mjtCatBit.mjCAT_ALL,
        scene,
    )
    drawn = {tuple(np.round(scene.geoms[i].rgba, 4)) for i in range(scene.ngeom)}
    (world,) = body_visuals(model, resolution=8)
    assert {tuple(np.round(rgba, 4)) for _, rgba in world.parts} == drawn
    assert len(drawn) == 4


def test_errors_name_what_is_valid():
    with pytest.raises(ValueError, match="valid types: plane"):
        geom_to_mesh(mujoco.mjtGeom.mjGEOM_SDF, [1, 1, 1])
    with pytest.raises(ValueError, match="sizes must be positive"):
        geom_to_mesh(mujoco.mjtGeom.mjGEOM_SPHERE, [0, 0, 0])
    with pytest.raises(ValueError, match="multiple of 4"):
        geom_to_mesh(mujoco.mjtGeom.mjGEOM_SPHERE, [1, 0, 0], resolution=10)
    with pytest.raises(ValueError, match="mesh_vertices"):
        geom_to_mesh(mujoco.mjtGeom.mjGEOM_MESH, [0, 0, 0])
    assert int(mujoco.mjtGeom.mjGEOM_MESH) in SUPPORTED_GEOM_TYPES
