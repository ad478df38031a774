"""Traffic-rule flags of one vehicle track: driving the wrong way down a lane, and running a red light.

Wrong-way (`wrong_way`): at each frame the track moves (raw displacement faster than `MOVING_SPEED`) in some
direction; the lanes it can be following are the vehicle lanes (bike lanes excluded) whose centre line passes
within `LANE_REACH` of its centre. The frame is *against* its lane when there is such a lane, every one of them
runs against the motion (more than `AGAINST_ANGLE` from it: a car crossing a lane at a turn does not count), none
is a junction connector (`connector_lanes`: a lane that branches from, or merges into, another one along the lane
graph, as every path through an intersection does) and no lane of its own direction lies within `ALIGNED_REACH`
(a car over the centre line of a narrow two-way street, or on two coinciding opposite centre lines, is still
following its own lane). Lane-less areas (parking lots, driveways, an intersection's middle) never count. The track
is wrong-way after `WRONG_WAY_FRAMES` consecutive against frames (1 s). The direction of motion comes from
positions, not the heading, so a car driving nose-first the wrong way and one reversing down its lane both count.

Red light (`red_light_run`): the track's front bumper crosses the stop line of a signal showing red (stop, arrow
stop or flashing stop) while it moves along that signal's lane. Right on red is permitted, as in most of the US:
a crossing followed by a right turn (the heading turns clockwise by `RIGHT_TURN` or more within `TURN_WINDOW`)
does not count. A vehicle whose front is already over the line at frame 10 (or within `STOP_LINE_SLACK` of it) is
not counted: it entered before the red, or stopped over the line.

The constants were chosen on the WOMD train split's logged opponents (9 of 396 wrong-way flags with the nearest
lane's direction alone, 0 with `AGAINST_ANGLE` and `ALIGNED_REACH`; red light: 2, both straight on).
"""

from __future__ import annotations

import numpy as np

from catbench.constants import CURRENT_INDEX
from catbench.geometry import wrap_angle
from catbench.scenario.types import LaneState, MapFeatureType, RoadMap, Scenario

VEHICLE_LANES = (MapFeatureType.LANE_FREEWAY, MapFeatureType.LANE_SURFACE_STREET, MapFeatureType.LANE_UNKNOWN)
LANE_REACH = 2.0
"""m: a lane whose centre line is this close to the track's centre is one it can be following (half a lane)."""
LANE_SPACING = 0.5
"""m between the samples of a centre line that the reach test uses."""
MOVING_SPEED = 2.0
"""m/s: slower frames have no reliable direction of motion and never count as against the lane."""
WRONG_WAY_FRAMES = 10
AGAINST_ANGLE = np.deg2rad(150.0)
ALIGNED_REACH = 3.0
"""m: a lane of the track's own direction this close means the track is still following it."""
RED_STATES = (LaneState.ARROW_STOP, LaneState.STOP, LaneState.FLASHING_STOP)
STOP_LINE_REACH = 3.0
"""m: a stop line is crossed when the front passes within this distance of its stop point, along its lane."""
RIGHT_TURN = np.deg2rad(30.0)
STOP_LINE_SLACK = 1.0
"""m: a front this close to (or past) the stop line at frame 10 is already over it (the stop points' precision)."""
TURN_WINDOW = 50
"""Frames (5 s) after a crossing over which a right turn is looked for."""


def connector_lanes(road_map: RoadMap) -> np.ndarray:
    """[F] bool: lanes that leave a lane with several exits or enter a lane with several entries (read from the
    exit links alone, so a map without entry links gives the same answer)."""
    lanes = road_map.features_of(np.array([int(t) for t in VEHICLE_LANES], np.int16))
    exits = {int(g): road_map.links("exit", int(g)) for g in lanes}
    targets = np.concatenate([np.zeros(0, np.int64), *exits.values()]).astype(np.int64)
    n_entries = np.bincount(targets, minlength=road_map.n_features)
    conn = np.zeros(road_map.n_features, np.bool_)
    for g, out in exits.items():
        if len(out) > 1:
            conn[out] = True
        if np.any(n_entries[out] > 1):
            conn[g] = True
    return conn


def lane_samples(road_map: RoadMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points [K, 2], direction [K] rad, on a connector [K] bool) every `LANE_SPACING` m along the vehicle lanes;
    built once per map."""
    cached = road_map.__dict__.get("_lane_samples")
    if cached is not None:
        return cached
    conn = connector_lanes(road_map)
    pts, heading, flag = [np.zeros((0, 2))], [np.zeros(0)], [np.zeros(0, np.bool_)]
    for f in road_map.features_of(np.array([int(t) for t in VEHICLE_LANES], np.int16)):
        line = road_map.polyline(int(f)).astype(np.float64)
        if len(line) < 2:
            continue
        d = np.diff(line, axis=0)
        n = np.maximum(np.ceil(np.linalg.norm(d, axis=1) / LANE_SPACING).astype(np.int64), 1)
        seg = np.repeat(np.arange(len(d)), n)
        t = (np.arange(seg.shape[0]) - np.repeat(np.cumsum(n) - n, n)) / n[seg]
        pts.append(line[seg] + t[:, None] * d[seg])
        heading.append(np.arctan2(d[seg, 1], d[seg, 0]))
        flag.append(np.full(seg.shape[0], conn[f]))
    out = (np.concatenate(pts), np.concatenate(heading), np.concatenate(flag))
    object.__setattr__(road_map, "_lane_samples", out)
    return out


def motion(xy: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """([F] direction of motion (rad), [F] speed (m/s)) of positions [F, 2] from central differences."""
    v = np.gradient(np.asarray(xy, np.float64), dt, axis=0) if len(xy) > 1 else np.zeros_like(xy)
    return np.arctan2(v[:, 1], v[:, 0]), np.hypot(v[:, 0], v[:, 1])


def against_lane(xy: np.ndarray, direction: np.ndarray, moving: np.ndarray, road_map: RoadMap) -> np.ndarray:
    """[F] bool: moving frames whose lanes in reach all run against the motion, none of them a connector."""
    from scipy.spatial import cKDTree

    pts, heading, conn = lane_samples(road_map)
    out = np.zeros(len(xy), np.bool_)
    if len(pts) == 0:
        return out
    tree = cKDTree(pts)
    near = tree.query_ball_point(np.asarray(xy, np.float64), LANE_REACH)
    wide = tree.query_ball_point(np.asarray(xy, np.float64), ALIGNED_REACH)
    for k in np.flatnonzero(moving):
        if not near[k]:
            continue
        g, w = np.asarray(near[k], np.int64), np.asarray(wide[k], np.int64)
        off = np.abs(wrap_angle(heading[w] - direction[k]))
        against = np.abs(wrap_angle(heading[g] - direction[k])) > AGAINST_ANGLE
        out[k] = bool(against.all() and not conn[g].any() and (off > 0.5 * np.pi).all())
    return out


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of consecutive True values."""
    padded = np.concatenate([[0], np.asarray(mask, np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return int((edges[1::2] - edges[::2]).max()) if len(edges) else 0


def wrong_way(scenario: Scenario, xy: np.ndarray) -> bool:
    """Whether positions [F, 2] (frames 11..10+F) drive against their lane for `WRONG_WAY_FRAMES` in a row."""
    direction, speed = motion(xy, scenario.dt)
    return longest_run(against_lane(xy, direction, speed > MOVING_SPEED, scenario.road_map)) >= WRONG_WAY_FRAMES


def _lane_direction(scenario: Scenario, lane: int, point: np.ndarray) -> np.ndarray | None:
    """Unit direction of `lane` at its point nearest to `point`; None for a lane of under 2 points."""
    line = scenario.road_map.polyline(lane).astype(np.float64)
    if len(line) < 2:
        return None
    mid = 0.5 * (line[:-1] + line[1:])
    i = int(np.argmin(np.linalg.norm(mid - point, axis=1)))
    d = line[i + 1] - line[i]
    return d / max(float(np.linalg.norm(d)), 1e-9)


def turns_right(yaw: np.ndarray, start: int) -> bool:
    """Whether the heading turns clockwise by `RIGHT_TURN` or more within `TURN_WINDOW` frames after `start`."""
    turn = np.unwrap(yaw[start : start + TURN_WINDOW + 1]) - yaw[start]
    return bool(len(turn) and turn.min() <= -RIGHT_TURN)


def red_light_run(scenario: Scenario, xy: np.ndarray, yaw: np.ndarray, length: float) -> bool | None:
    """Whether poses (frames 10..10+F: the logged frame 10 first) cross a red stop line front first, not turning
    right after it; None without signal states."""
    lights = scenario.traffic_lights
    f = len(xy)
    state = lights.state[:, CURRENT_INDEX : CURRENT_INDEX + f]
    if lights.lane.shape[0] == 0 or not (state != LaneState.UNKNOWN).any():
        return None
    xy, yaw = np.asarray(xy, np.float64), np.asarray(yaw, np.float64)
    front = xy + 0.5 * length * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    _, speed = motion(xy, scenario.dt)
    for s in np.flatnonzero(lights.lane >= 0):
        stop = lights.stop_point[s].astype(np.float64)
        direction = _lane_direction(scenario, int(lights.lane[s]), stop)
        if direction is None:
            continue
        rel = front - stop
        along = rel @ direction
        across = np.abs(rel[:, 0] * direction[1] - rel[:, 1] * direction[0])
        aligned = np.abs(wrap_angle(yaw - np.arctan2(direction[1], direction[0]))) < 0.25 * np.pi
        red = np.isin(state[s], RED_STATES)
        if along[0] > -STOP_LINE_SLACK:
            continue
        crossed = (along[:-1] < 0) & (along[1:] >= 0) & (across[1:] < STOP_LINE_REACH) & aligned[1:]
        hits = np.flatnonzero(crossed & red[1:] & (speed[1:] > 1.0)) + 1
        if any(not turns_right(yaw, int(k)) for k in hits):
            return True
    return False
