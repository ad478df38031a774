"""What a video draws into the scene besides the simulator's boxes: the ego's route and goal, trails of the ego
and the opponent, the opponent's path ahead (its plan), heading arrows, halos under pedestrians and cyclists, and
the crash ring.

Everything lies flat just above the road markings (lane lines are at 1 cm) and under the boxes, so it never hides
a car, except the heading arrows, drawn on the roofs; lines are MuJoCo line geoms (width in pixels, the same at
every zoom). The crash is a ring around the contact, so the contact itself stays visible. Colours:
`catbench.sim.colors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from catbench.constants import DT
from catbench.render.camera import Box
from catbench.scenario.types import AgentType, Scenario
from catbench.sim.colors import CRASH, EGO, OPPONENT, ROUTE, VRU
from catbench.sim.compiler import GEOM_EGO
from catbench.sim.frames import SceneRenderer

LINE = mujoco.mjtGeom.mjGEOM_LINE
Z_ROUTE, Z_TRAIL, Z_PLAN, Z_RING = 0.02, 0.03, 0.035, 0.05
"""Heights (m) of the flat marks: above the lane lines (0.01), under every box."""
ROUTE_STEP = 2
"""Route points (1 m apart) per drawn route segment."""
ARROW_RGBA = (0.97, 0.97, 0.97, 0.95)
VRU_TYPES = (int(AgentType.PEDESTRIAN), int(AgentType.CYCLIST))


def _alpha(rgba, a: float) -> tuple[float, float, float, float]:
    return (rgba[0], rgba[1], rgba[2], a)


def ego_box(sim, scenario: Scenario) -> Box:
    e = scenario.sdc
    return Box(sim.ego.x, sim.ego.y, sim.ego.yaw, float(scenario.length[e]), float(scenario.width[e]),
               float(scenario.height[e]))  # fmt: skip


def agent_box(sim, scenario: Scenario, agent: int) -> Box | None:
    """The agent's box at the simulator's frame, None when it is not there."""
    t, f = sim.tracks, sim.frame
    if not t.valid[agent, f]:
        return None
    return Box(float(t.x[agent, f]), float(t.y[agent, f]), float(t.yaw[agent, f]), float(scenario.length[agent]),
               float(scenario.width[agent]), float(scenario.height[agent]))  # fmt: skip


def agent_speed(sim, agent: int) -> float | None:
    """m/s over the last frame (the next one at frame 0), None when the agent was not there on both frames."""
    t = sim.tracks
    f = max(sim.frame, 1)
    if f >= t.valid.shape[1] or not (t.valid[agent, f] and t.valid[agent, f - 1]):
        return None
    return float(math.hypot(t.x[agent, f] - t.x[agent, f - 1], t.y[agent, f] - t.y[agent, f - 1]) / DT)


def contact_point(sim, agent: int) -> tuple[float, float]:
    """Where the ego touches `agent`: the mean of MuJoCo's contact points between them (the last collision pass),
    else the midpoint of the two centres."""
    data, geom_agent = sim.data, sim.scene.geom_agent
    pts = []
    for c in range(int(data.ncon)):
        con = data.contact[c]
        a, b = (int(geom_agent[g]) for g in con.geom)
        if con.dist < 0 and {a, b} == {GEOM_EGO, int(agent)}:
            pts.append(np.array(con.pos[:2]))
    if pts:
        x, y = np.mean(pts, axis=0)
        return float(x), float(y)
    f = sim.frame
    return 0.5 * (sim.ego.x + float(sim.tracks.x[agent, f])), 0.5 * (sim.ego.y + float(sim.tracks.y[agent, f]))


def _polyline(r: SceneRenderer, xy: np.ndarray, z: float, width: float, rgba, dash: int = 0) -> None:
    """Line segments through [P, 2] points; `dash` > 0 draws `dash` segments, then leaves `dash` out."""
    for k in range(len(xy) - 1):
        if dash and (k // dash) % 2:
            continue
        r.add_connector(LINE, width, (*xy[k], z), (*xy[k + 1], z), rgba)


def _ring(r: SceneRenderer, centre: tuple[float, float], radius: float, z: float, width: float, rgba) -> None:
    t = np.linspace(0.0, 2.0 * math.pi, 33)
    _polyline(r, np.c_[centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], z, width, rgba)


def _arrow(r: SceneRenderer, box: Box) -> None:
    """A heading arrow drawn in lines on the box's roof: a shaft from behind its centre to near its front, and a
    head (crisp at every zoom, and flat, so it does not loom in the chase view)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    half = max(0.35 * box.length, 0.4)
    head = min(0.45 * half, 0.4 * box.width) + 0.1
    z = box.height + 0.03
    tip = (box.x + half * c, box.y + half * s, z)
    r.add_connector(LINE, 3.0, (box.x - half * c, box.y - half * s, z), tip, ARROW_RGBA)
    for side in (1.0, -1.0):
        back = (tip[0] - head * c - side * head * s, tip[1] - head * s + side * head * c, z)
        r.add_connector(LINE, 3.0, back, tip, ARROW_RGBA)


def _route(r: SceneRenderer, sim) -> None:
    """The ego's route from its projection to the logged end (its goal: a disc with a ring)."""
    route = sim.route
    ahead = (route.s >= sim.projection.s) & (route.s <= route.path_length)
    pts = route.points[ahead][::ROUTE_STEP]
    if len(pts):
        pts = np.concatenate([pts, route.end[None]])
        _polyline(r, pts, Z_ROUTE, 5.0, _alpha(ROUTE, 0.8))
    r.add_geom(mujoco.mjtGeom.mjGEOM_CYLINDER, (1.6, 0.01, 0.0), (*route.end, Z_ROUTE), 0.0, _alpha(ROUTE, 0.55))
    _ring(r, (float(route.end[0]), float(route.end[1])), 1.6, Z_ROUTE + 0.005, 3.0, _alpha(EGO, 0.9))


@dataclass
class Marks:
    """The marks of one episode; `draw(r, sim, crash_xy)` is the `decorate` of `SceneRenderer.frame`."""

    scenario: Scenario
    opponent: int

    def draw(self, r: SceneRenderer, sim, crash_xy: tuple[float, float] | None) -> None:
        s, t, f, opp = self.scenario, sim.tracks, sim.frame, self.opponent
        _route(r, sim)
        ego_path = np.asarray(sim.trajectory, np.float64)[:, :2]
        _polyline(r, ego_path, Z_TRAIL, 3.0, _alpha(EGO, 0.9))
        xy = np.stack([t.x[opp], t.y[opp]], axis=1).astype(np.float64)
        past = np.flatnonzero(t.valid[opp, : f + 1])
        _polyline(r, xy[past], Z_TRAIL, 3.0, _alpha(OPPONENT, 0.9))
        ahead = f + np.flatnonzero(t.valid[opp, f:])
        _polyline(r, xy[ahead], Z_PLAN, 2.5, _alpha(OPPONENT, 0.85), dash=2)
        for a in np.flatnonzero(t.valid[:, f]):
            if a == s.sdc:
                continue
            box = agent_box(sim, s, int(a))
            if int(s.agent_type[a]) in VRU_TYPES:
                r.add_geom(mujoco.mjtGeom.mjGEOM_CYLINDER, (1.1, 0.01, 0.0), (box.x, box.y, Z_TRAIL), 0.0,
                           _alpha(VRU, 0.45))  # fmt: skip
            _arrow(r, box)
        ego = ego_box(sim, s)
        _arrow(r, ego)
        if crash_xy is not None:
            _ring(r, crash_xy, 0.5 * ego.length + 1.0, Z_RING, 4.0, CRASH)
