"""The three reference predictors the learned prior is measured against, built from the log alone (the project's
choice, docs/paper_vs_release.md).

- `constant_velocity`: one mode, p(t) = p0 + v0 t with the logged frame-10 velocity.
- `kinematic6`: six fixed modes at the logged heading: straight at 0, 0.6, 1 and 1.25 x the current speed, and
  turning at +-0.12 rad/s at 0.85 x the speed (constant speed, constant yaw rate arcs).
- `lane_following`: constant speed along the lane graph: the lanes whose centreline passes within
  `LANE_SNAP_DISTANCE` of the agent, heading within `LANE_SNAP_HEADING`, nearest first, each followed through its
  exit lanes (depth first, in link order) until the travel distance is reached; one mode per path, up to 32.
  The agent's lateral offset from the centreline fades linearly over `OFFSET_FADE_S`. Without a matching lane it is
  constant velocity.

Every predictor returns (trajectories [K, 80, 3] x, y, yaw in the scenario frame, probs [K]) like the prior;
probabilities are uniform, and the modes are in the order documented above (which the K=6 metrics use).
"""

from __future__ import annotations

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, N_FUTURE
from catbench.kinematics import moving_average_yaw
from catbench.scenario.types import LANE_TYPES, RoadMap, Scenario

KINEMATIC6 = ((0.0, 0.0), (0.6, 0.0), (1.0, 0.0), (1.25, 0.0), (0.85, 0.12), (0.85, -0.12))
"""(speed factor, yaw rate rad/s) of the six kinematic modes."""

LANE_SNAP_DISTANCE = 3.0
LANE_SNAP_HEADING = np.pi / 4
MAX_START_LANES = 3
OFFSET_FADE_S = 3.0

_T = np.arange(1, N_FUTURE + 1) * DT


def _state(scenario: Scenario, agent: int) -> tuple[np.ndarray, float, np.ndarray]:
    t = CURRENT_INDEX
    p0 = np.array([scenario.x[agent, t], scenario.y[agent, t]], np.float64)
    v0 = np.array([scenario.vx[agent, t], scenario.vy[agent, t]], np.float64)
    return p0, float(scenario.yaw[agent, t]), v0


def _with_yaw(xy: np.ndarray, p0: np.ndarray, yaw0: float) -> tuple[np.ndarray, np.ndarray]:
    yaw = moving_average_yaw(xy, p0, yaw0)
    probs = np.full(len(xy), 1.0 / len(xy))
    return np.concatenate([xy, yaw[..., None]], axis=-1), probs


def constant_velocity(scenario: Scenario, agent: int) -> tuple[np.ndarray, np.ndarray]:
    p0, yaw0, v0 = _state(scenario, agent)
    xy = p0 + _T[:, None] * v0
    return _with_yaw(xy[None], p0, yaw0)


def arc(p0: np.ndarray, yaw0: float, speed: float, yaw_rate: float) -> np.ndarray:
    """[80, 2] constant speed, constant yaw-rate positions for frames 11..90 from p0 at heading yaw0."""
    if abs(yaw_rate) < 1e-9:
        local = np.stack([speed * _T, np.zeros_like(_T)], -1)
    else:
        r = speed / yaw_rate
        local = np.stack([r * np.sin(yaw_rate * _T), r * (1 - np.cos(yaw_rate * _T))], -1)
    c, s = np.cos(yaw0), np.sin(yaw0)
    return p0 + local @ np.array([[c, s], [-s, c]])


def kinematic6(scenario: Scenario, agent: int) -> tuple[np.ndarray, np.ndarray]:
    p0, yaw0, v0 = _state(scenario, agent)
    speed = float(np.hypot(*v0))
    xy = np.stack([arc(p0, yaw0, f * speed, w) for f, w in KINEMATIC6])
    return _with_yaw(xy, p0, yaw0)


def _project(line: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """(distance, arc length at the projection, tangent heading there) of point p onto a polyline [K, 2]."""
    if len(line) == 1:
        return float(np.linalg.norm(p - line[0])), 0.0, 0.0
    a, b = line[:-1], line[1:]
    ab = b - a
    seg2 = np.maximum((ab**2).sum(1), 1e-12)
    t = np.clip(((p - a) * ab).sum(1) / seg2, 0, 1)
    proj = a + t[:, None] * ab
    d = np.linalg.norm(proj - p, axis=1)
    i = int(np.argmin(d))
    seg_len = np.sqrt(seg2)
    s = float(seg_len[:i].sum() + t[i] * seg_len[i])
    return float(d[i]), s, float(np.arctan2(ab[i, 1], ab[i, 0]))


def _paths(road_map: RoadMap, start: int, need: float, limit: int) -> list[list[int]]:
    """Lane sequences from `start` through exit links (depth first) whose length reaches `need` or that dead-end."""
    out: list[list[int]] = []
    stack = [([start], _length(road_map.polyline(start)))]
    while stack and len(out) < limit:
        path, length = stack.pop()
        exits = [int(e) for e in road_map.links("exit", path[-1]) if int(e) not in path]
        if length >= need or not exits:
            out.append(path)
            continue
        for e in reversed(exits):  # reversed so that the first exit is explored first
            stack.append((path + [e], length + _length(road_map.polyline(e))))
    return out


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) if len(line) > 1 else 0.0


def _along(line: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s along a polyline, extrapolated straight past its end."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    line = line[keep]
    if len(line) < 2:
        return np.repeat(line[:1], len(s), axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    x = np.interp(s, cum, line[:, 0])
    y = np.interp(s, cum, line[:, 1])
    d = line[-1] - line[-2]
    d = d / np.linalg.norm(d)
    past = np.maximum(s - cum[-1], 0.0)
    return np.stack([x, y], -1) + past[:, None] * d


def lane_following(scenario: Scenario, agent: int, max_modes: int = 32) -> tuple[np.ndarray, np.ndarray]:
    p0, yaw0, v0 = _state(scenario, agent)
    speed = float(np.hypot(*v0))
    heading = float(np.arctan2(v0[1], v0[0])) if speed >= 0.5 else yaw0
    road_map = scenario.road_map
    starts = []
    for f in road_map.features_of(LANE_TYPES):
        line = road_map.polyline(int(f)).astype(np.float64)
        d, s, h = _project(line, p0)
        dh = abs((h - heading + np.pi) % (2 * np.pi) - np.pi)
        if d <= LANE_SNAP_DISTANCE and dh <= LANE_SNAP_HEADING and len(line) > 1:
            starts.append((d + 2.0 * dh, int(f), s))
    if not starts:
        return constant_velocity(scenario, agent)
    starts.sort()
    travel = speed * _T
    fade = np.clip(1.0 - _T / OFFSET_FADE_S, 0.0, 1.0)[:, None]
    modes = []
    for _, f, s0 in starts[:MAX_START_LANES]:
        for path in _paths(road_map, f, s0 + travel[-1], max_modes - len(modes)):
            line = np.concatenate([road_map.polyline(g).astype(np.float64) for g in path])
            on_lane = _along(line, s0 + travel)
            offset = p0 - _along(line, np.array([s0]))[0]
            modes.append(on_lane + fade * offset)
        if len(modes) >= max_modes:
            break
    return _with_yaw(np.stack(modes[:max_modes]), p0, yaw0)


REFERENCES = {"constant_velocity": constant_velocity, "lane_following": lane_following, "kinematic6": kinematic6}
"""The reference predictors by the names `prior eval` reports them under."""
