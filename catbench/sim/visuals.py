"""The road's paint in a compiled scene: white lines, yellow lines and crosswalks as three flat meshes in geom group
`GROUP_VISUAL`, one geom each, so that thousands of segments cost nothing in `mj_kinematics`; contype = conaffinity =
0, they never collide (`catbench.sim.compiler` chooses which segments are near enough the route to draw)."""

from __future__ import annotations

import mujoco
import numpy as np

from catbench.scenario.types import MapFeatureType

GROUP_VISUAL = 2

WHITE_LINES = {
    MapFeatureType.ROAD_LINE_BROKEN_SINGLE_WHITE,
    MapFeatureType.ROAD_LINE_SOLID_SINGLE_WHITE,
    MapFeatureType.ROAD_LINE_SOLID_DOUBLE_WHITE,
    MapFeatureType.ROAD_LINE_UNKNOWN,
}
YELLOW_LINES = {
    MapFeatureType.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    MapFeatureType.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    MapFeatureType.ROAD_LINE_SOLID_SINGLE_YELLOW,
    MapFeatureType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    MapFeatureType.ROAD_LINE_PASSING_DOUBLE_YELLOW,
}


def _quad_mesh(spec: mujoco.MjSpec, name: str, segments: np.ndarray, width: float, z: float) -> bool:
    """A flat mesh of one quad per segment; False (nothing added) when there are none."""
    seg = segments.astype(np.float64)
    d = seg[:, 1] - seg[:, 0]
    length = np.linalg.norm(d, axis=1)
    seg, d, length = seg[length > 1e-6], d[length > 1e-6], length[length > 1e-6]
    if len(seg) == 0:
        return False
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None] * (0.5 * width)
    quad = np.stack([seg[:, 0] - n, seg[:, 1] - n, seg[:, 1] + n, seg[:, 0] + n], axis=1)
    return _add_mesh(spec, name, quad, np.array([[0, 1, 2], [0, 2, 3]]), z)


def _polygon_mesh(spec: mujoco.MjSpec, name: str, polygons: list[np.ndarray], z: float) -> bool:
    verts, faces, base = [], [], 0
    for poly in polygons:
        if len(poly) < 3:
            continue
        k = len(poly)
        verts.append(poly.astype(np.float64))
        faces.append(base + np.stack([np.zeros(k - 2, int), np.arange(1, k - 1), np.arange(2, k)], axis=1))
        base += k
    if not verts:
        return False
    xy = np.concatenate(verts)
    vert = np.concatenate([xy, np.full((len(xy), 1), z)], axis=1)
    mesh = spec.add_mesh(name=name, uservert=vert.ravel().tolist(), userface=np.concatenate(faces).ravel().tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return True


def _add_mesh(spec: mujoco.MjSpec, name: str, quads: np.ndarray, quad_faces: np.ndarray, z: float) -> bool:
    n = len(quads)
    vert = np.concatenate([quads.reshape(-1, 2), np.full((n * 4, 1), z)], axis=1)
    faces = (np.arange(n)[:, None, None] * 4 + quad_faces[None]).reshape(-1)
    mesh = spec.add_mesh(name=name, uservert=vert.ravel().tolist(), userface=faces.tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return True


def add_road_paint(
    spec: mujoco.MjSpec, white: np.ndarray, yellow: np.ndarray, crosswalks: list[np.ndarray], line_width: float
) -> None:
    """A ground plane, a light, and the given line segments ([S, 2, 2]) and crosswalk polygons as meshes."""
    world = spec.worldbody
    world.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], contype=0, conaffinity=0, group=GROUP_VISUAL,
        rgba=[0.25, 0.25, 0.27, 1],
    )  # fmt: skip
    world.add_light(pos=[0, 0, 200], dir=[0, 0, -1], castshadow=False)
    lines = (("lines_white", white, [0.9, 0.9, 0.9, 1]), ("lines_yellow", yellow, [0.95, 0.8, 0.1, 1]))
    for name, segments, rgba in lines:
        if _quad_mesh(spec, name, segments, line_width, 0.01):
            world.add_geom(
                type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, contype=0, conaffinity=0, group=GROUP_VISUAL,
                rgba=rgba,
            )  # fmt: skip
    if _polygon_mesh(spec, "crosswalks", crosswalks, 0.005):
        world.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname="crosswalks", contype=0, conaffinity=0, group=GROUP_VISUAL,
            rgba=[0.6, 0.6, 0.6, 1],
        )  # fmt: skip
