"""Per-frame realism features of one vehicle track (a plan or a logged future), measured the same way for both.

Kinematics come from the adversary stage's one estimator (`catbench.adversary.kinematics.future_kinematics`, the one
`plausibility` uses), so the join with the logged frame 10 counts; jerk and yaw acceleration are its first
differences. Map features use the map's road edges (drawn with the road on their left, as
`catbench.prior.metrics.beyond_edge` reads them) and lane centre lines (drawn in the travel direction). Interactive
features use the other agents' boxes (`Others`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from catbench.adversary.collision import SELF_COLLISION_TOLERANCE, overlap
from catbench.adversary.envelope import VRU_TYPE_NAMES
from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.bench.realism.flags import red_light_run, wrong_way
from catbench.bench.realism.gate import gate_measures
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.geometry import first_of_groups, near_pairs, point_segment_distance, wrap_angle
from catbench.prior.metrics import beyond_edge
from catbench.scenario.types import LANE_TYPES, Scenario

FEATURES = ("speed", "accel", "jerk", "yaw_rate", "yaw_accel", "edge_distance", "lane_misalignment",
            "nearest_distance", "ttc")  # fmt: skip
"""Per-frame features, in the order of `TrackFeatures.values`' rows."""

KINEMATIC = ("speed", "accel", "jerk", "yaw_rate", "yaw_accel")
TTC_CAP = 5.0
"""Time-to-collision above this (s), or with nothing closing ahead, is reported as the cap (WOSAC's histogram top)."""
SEARCH_MARGIN = 60.0
"""Map segments farther than this (m) from the track's bounding box are never nearest to it (WOSAC caps at 40 m)."""


VEHICLE = "vehicle"


def reference_type(scenario: Scenario, agent: int) -> str:
    """The logged tracks an agent's plan is judged against (`catbench.bench.realism.reference`): its VRU type's
    name, else `VEHICLE`."""
    return VRU_TYPE_NAMES.get(int(scenario.agent_type[agent]), VEHICLE)


@dataclass(frozen=True, eq=False)
class Others:
    """The agents around a track over frames 11..10+F (N agents).

    Attributes:
      xy: [N, F, 2] float64 box centres.
      yaw: [N, F] float64 headings.
      vel: [N, F, 2] float64 velocities (m/s).
      size: [N, 2] float64 length, width (m).
      valid: [N, F] bool.
      is_ego: [N] bool; the ego's contacts are the attack, not a collision with other traffic.
    """

    xy: np.ndarray
    yaw: np.ndarray
    vel: np.ndarray
    size: np.ndarray
    valid: np.ndarray
    is_ego: np.ndarray

    def validate(self) -> Others:
        n, f = self.valid.shape
        assert self.xy.shape == (n, f, 2) and self.vel.shape == (n, f, 2), "xy, vel must be [N, F, 2]"
        assert self.yaw.shape == (n, f) and self.size.shape == (n, 2) and self.is_ego.shape == (n,)
        return self

    def first(self, n: int) -> Others:
        """The same agents over the first n frames."""
        return Others(self.xy[:, :n], self.yaw[:, :n], self.vel[:, :n], self.size, self.valid[:, :n], self.is_ego)


@dataclass(frozen=True, eq=False)
class TrackFeatures:
    """One track's features over its F measured frames (11..10+F).

    Attributes:
      values: [len(FEATURES), F] float64, NaN where not measurable (no lane, no edge, nobody around).
      collision_other: the box overlaps (beyond label noise) an agent other than the ego at some frame.
      wrong_way: drives against its lane for 1 s or more (`catbench.bench.realism.flags.wrong_way`).
      red_light: ran a red light, right on red permitted (`flags.red_light_run`); None without signal states.
      gate: the physical gate's measures (`catbench.bench.realism.gate.GATE`).
    """

    values: np.ndarray
    collision_other: bool
    wrong_way: bool
    red_light: bool | None
    gate: Mapping[str, float | bool]

    def validate(self) -> TrackFeatures:
        assert self.values.ndim == 2 and self.values.shape[0] == len(FEATURES), "values must be [features, F]"
        return self

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[1])

    def feature(self, name: str) -> np.ndarray:
        return self.values[FEATURES.index(name)]


def kinematic_features(scenario: Scenario, agent: int, future_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([5, F] speed, accel, jerk, yaw rate, yaw accel at frames 11..10+F, [F] heading) of a future [F, 2]."""
    context_xy, context_yaw = logged_context(scenario, agent)
    kin = future_kinematics(context_xy, context_yaw, future_xy, scenario.dt)
    jerk = np.diff(kin.accel) / scenario.dt
    yaw_accel = np.diff(kin.yaw_rate) / scenario.dt
    values = np.stack([kin.speed[1:], kin.accel[1:], jerk, kin.yaw_rate[1:], yaw_accel])
    return values, kin.yaw[1:]


def _near(segments: np.ndarray, points: np.ndarray) -> np.ndarray:
    lo, hi = points.min(axis=0) - SEARCH_MARGIN, points.max(axis=0) + SEARCH_MARGIN
    keep = np.all((segments.max(axis=1) > lo) & (segments.min(axis=1) < hi), axis=1)
    return segments[keep]


def nearest_segment(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance [P], index [P]) of the nearest of segments [S, 2, 2] (S >= 1) to each point [P, 2]; ties to the
    lower index. Exhaustive over the pairs `near_pairs` keeps, so exactly the all-segment answer."""
    p_i, s_i = near_pairs(points, segments)
    d, _ = point_segment_distance(points[p_i], segments[s_i, 0], segments[s_i, 1])
    best = first_of_groups(p_i, d, s_i, len(points))
    return d[best], s_i[best]


def signed_edge_distance(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """[P] distance (m) to the nearest road edge, negative on the road and positive beyond it (WOSAC's sign); NaN
    without an edge nearby."""
    points = np.asarray(points, np.float64)
    edges = _near(np.asarray(edges, np.float64).reshape(-1, 2, 2), points)
    if len(edges) == 0:
        return np.full(len(points), np.nan)
    d, _ = nearest_segment(points, edges)
    return np.where(beyond_edge(points, edges), d, -d)


def lane_misalignment(points: np.ndarray, yaw: np.ndarray, lanes: np.ndarray) -> np.ndarray:
    """[P] |heading - nearest lane segment's direction| in [0, pi]; NaN without a lane nearby."""
    points = np.asarray(points, np.float64)
    lanes = _near(np.asarray(lanes, np.float64).reshape(-1, 2, 2), points)
    if len(lanes) == 0:
        return np.full(len(points), np.nan)
    _, i = nearest_segment(points, lanes)
    d = lanes[i, 1] - lanes[i, 0]
    return np.abs(wrap_angle(yaw - np.arctan2(d[:, 1], d[:, 0])))


def nearest_distance(xy: np.ndarray, others: Others) -> np.ndarray:
    """[F] centre distance (m) to the nearest valid other agent per frame; NaN when nobody is there."""
    d = np.linalg.norm(others.xy - xy[None], axis=-1)
    d = np.where(others.valid, d, np.inf)
    out = d.min(axis=0) if len(d) else np.full(len(xy), np.inf)
    return np.where(np.isfinite(out), out, np.nan)


def time_to_collision(xy: np.ndarray, yaw: np.ndarray, speed: np.ndarray, size: np.ndarray,
                      others: Others) -> np.ndarray:  # fmt: skip
    """[F] seconds until the track's front reaches the nearest agent ahead in its path (box overlapping the
    track's width), at constant speeds; `TTC_CAP` when nothing closes in."""
    c, s = np.cos(yaw), np.sin(yaw)
    rel = others.xy - xy[None]
    lon = rel[..., 0] * c + rel[..., 1] * s
    lat = -rel[..., 0] * s + rel[..., 1] * c
    gap = lon - 0.5 * (size[0] + others.size[:, 0:1])
    in_path = others.valid & (lon > 0) & (np.abs(lat) < 0.5 * (size[1] + others.size[:, 1:2]))
    closing = speed[None] - (others.vel[..., 0] * c + others.vel[..., 1] * s)
    ttc = np.where(in_path & (closing > 0), np.maximum(gap, 0.0) / np.maximum(closing, 1e-9), np.inf)
    out = ttc.min(axis=0) if len(ttc) else np.full(len(xy), np.inf)
    return np.minimum(out, TTC_CAP)


def collides_with_others(xyyaw: np.ndarray, size: np.ndarray, others: Others) -> bool:
    """Whether the track's box overlaps a non-ego agent's at a frame where both are valid, both boxes shrunk by
    `SELF_COLLISION_TOLERANCE` per side (the label noise CAT's self-collision rule tolerates)."""
    keep = ~others.is_ego
    if not keep.any():
        return False
    shrink = 2.0 * SELF_COLLISION_TOLERANCE
    theirs = np.concatenate([others.xy[keep], others.yaw[keep][..., None]], axis=-1)
    hit = overlap(xyyaw[None], np.asarray(size) - shrink, theirs, others.size[keep][:, None] - shrink)
    return bool(np.any(hit & others.valid[keep]))


def track_features(scenario: Scenario, agent: int, future_xyyaw: np.ndarray, others: Others,
                   edges: np.ndarray, lanes: np.ndarray) -> TrackFeatures:  # fmt: skip
    """The features of agent `agent`'s future poses [F, 3] (frames 11..10+F, F >= 2, F <= 80) among `others`
    (their first F frames are used); `edges`, `lanes` are the map's road-edge and lane segments [S, 2, 2]."""
    xyyaw = np.asarray(future_xyyaw, np.float64)
    f = xyyaw.shape[0]
    xy = xyyaw[:, :2]
    near = others.first(f)
    kin, heading = kinematic_features(scenario, agent, xy)
    size = np.array([scenario.length[agent], scenario.width[agent]], np.float64)
    misalign = lane_misalignment(xy, heading, lanes)
    edge = signed_edge_distance(xy, edges)
    values = np.concatenate([
        kin,
        edge[None],
        misalign[None],
        nearest_distance(xy, near)[None],
        time_to_collision(xy, heading, kin[0], size, near)[None],
    ])  # fmt: skip
    now = np.array([[scenario.x[agent, CURRENT_INDEX], scenario.y[agent, CURRENT_INDEX]]], np.float64)
    red = red_light_run(scenario, np.concatenate([now, xy]), np.concatenate([[scenario.yaw[agent, CURRENT_INDEX]],
                        xyyaw[:, 2]]), float(size[0]))  # fmt: skip
    against = wrong_way(scenario, xy)
    spawn = collides_with_others(xyyaw[:1], size, near.first(1))
    return TrackFeatures(
        values=values,
        collision_other=collides_with_others(xyyaw, size, near),
        wrong_way=against,
        red_light=red,
        gate=gate_measures(scenario, agent, xyyaw, edge, spawn, against),
    )


def map_segments(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(road-edge segments, lane centre-line segments) [S, 2, 2] of the scene's map."""
    return scenario.road_map.edge_segments(), scenario.road_map.segments(LANE_TYPES)


def logged_others(scenario: Scenario, agent: int, removed: tuple[int, ...] = (),
                  ego_xyyaw: np.ndarray | None = None) -> Others:  # fmt: skip
    """Every agent but `agent` and `removed` over frames 11..90, as logged; with `ego_xyyaw` ([K + 1, 3] frames
    0..K, the driven ego) the ego is where it drove, and absent after frame K."""
    fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    idx = np.array([i for i in range(scenario.n_agents) if i != agent and i not in removed], np.int64)
    xy = np.stack([scenario.x[idx, fut], scenario.y[idx, fut]], axis=-1).astype(np.float64)
    yaw = scenario.yaw[idx, fut].astype(np.float64)
    vel = np.stack([scenario.vx[idx, fut], scenario.vy[idx, fut]], axis=-1).astype(np.float64)
    valid = scenario.valid[idx, fut].copy()
    is_ego = idx == scenario.sdc
    if ego_xyyaw is not None and is_ego.any():
        e = int(np.flatnonzero(is_ego)[0])
        driven = np.asarray(ego_xyyaw, np.float64)
        n = min(max(driven.shape[0] - 1 - CURRENT_INDEX, 0), N_FUTURE)
        step = np.diff(driven[:, :2], axis=0) / scenario.dt
        played = driven[CURRENT_INDEX + 1 : CURRENT_INDEX + 1 + n]
        xy[e, :n], yaw[e, :n] = played[:, :2], played[:, 2]
        vel[e, :n] = step[CURRENT_INDEX : CURRENT_INDEX + n]
        valid[e] = np.arange(N_FUTURE) < n
    size = np.stack([scenario.length[idx], scenario.width[idx]], axis=-1).astype(np.float64)
    return Others(xy, yaw, vel, size, valid, is_ego).validate()
