"""Agent-centric features of the traffic prior: map chunks, agent histories, goal candidates, the influencer's future.

Everything a target sees is expressed in its own frame (origin at its frame-10 position, x along its frame-10 heading),
as fixed-size arrays with masks, so that targets of any scene stack into one batch without a collate step.

The map is resampled once per scene into chunks of `chunk_points` points `point_spacing` apart (`MapChunks`);
each target keeps the nearest lane and road-edge chunks of a window shifted forward with its speed. The points of
its lane chunks are also its dense goal candidates (DenseTNT's "dense goals on lane centrelines"); the kinematic
candidates (constant speed and yaw rate, see `kinematic_goals`) reach what the lane graph does not encode:
U-turns, driveways, parking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, N_FUTURE
from catbench.prior.config import PriorConfig
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, AgentType, MapFeatureType, RoadMap, Scenario

HISTORY = CURRENT_INDEX + 1
"""History frames given to the prior (0..10)."""

STEP_FEATURES = 7
"""Per history frame: x, y, cos(yaw), sin(yaw), vx, vy (target frame), valid."""

AGENT_FEATURES = HISTORY * STEP_FEATURES + len(AgentType) + 2
"""Flattened history, type one-hot, length and width."""

HORIZON = N_FUTURE * DT
"""Seconds predicted (8 s)."""

N_MAP_TYPES = 6
"""Chunk types: four lane types, road-edge boundary, road-edge median (unknown edges count as boundary)."""

_TYPE_ID = {
    MapFeatureType.LANE_FREEWAY: 0,
    MapFeatureType.LANE_SURFACE_STREET: 1,
    MapFeatureType.LANE_BIKE_LANE: 2,
    MapFeatureType.LANE_UNKNOWN: 3,
    MapFeatureType.ROAD_EDGE_BOUNDARY: 4,
    MapFeatureType.ROAD_EDGE_MEDIAN: 5,
    MapFeatureType.ROAD_EDGE_UNKNOWN: 4,
}


@dataclass(frozen=True)
class MapChunks:
    """A scene's lane centrelines and road edges resampled into fixed-length chunks (C chunks of P points).

    Attributes:
      points: [C, P, 2] float32 scene-frame positions (m).
      direction: [C, P, 2] float32 unit tangents (zero on padded points).
      mask: [C, P] bool, real points.
      type_id: [C] int64, chunk type (0..3 lanes, 4..5 road edges).
      is_lane: [C] bool.
    """

    points: np.ndarray
    direction: np.ndarray
    mask: np.ndarray
    type_id: np.ndarray
    is_lane: np.ndarray


def _resample(road_map: RoadMap, features: np.ndarray, spacing: float, chunk_points: int):
    """Resample `features` at `spacing` along their arc length and cut them into chunks sharing end points."""
    starts, ends = road_map.feature_start[features], road_map.feature_start[features + 1]
    counts = ends - starts
    keep = counts >= 1
    features, starts, counts = features[keep], starts[keep], counts[keep]
    n_f = len(features)
    if n_f == 0:
        empty = np.zeros((0, chunk_points, 2), np.float32)
        return empty, empty.copy(), np.zeros((0, chunk_points), bool), np.zeros(0, np.int64)
    offsets = np.cumsum(counts) - counts
    idx = np.repeat(starts - offsets, counts) + np.arange(counts.sum())
    pts = road_map.points[idx].astype(np.float64)
    seg = np.zeros(len(pts))
    seg[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    seg[first] = 1.0  # a fake unit gap between features keeps the global arc length strictly separated
    seg[0] = 0.0
    arc = np.cumsum(seg)
    arc_start = arc[first]
    length = arc[first + counts - 1] - arc_start
    n_samples = np.floor(length / spacing).astype(np.int64) + 1
    extra = (length - (n_samples - 1) * spacing) > 0.25 * spacing  # keep the real end point
    n_samples += extra
    sample_owner = np.repeat(np.arange(n_f), n_samples)
    local = np.arange(n_samples.sum()) - np.repeat(np.cumsum(n_samples) - n_samples, n_samples)
    s_local = np.minimum(local * spacing, length[sample_owner])
    s = arc_start[sample_owner] + s_local
    # Segment index inside the owner's points: clip so that single-point features use their point.
    seg_idx = np.searchsorted(arc, s, side="right") - 1
    lo = first[sample_owner]
    hi = np.maximum(first[sample_owner] + counts[sample_owner] - 2, lo)
    seg_idx = np.clip(seg_idx, lo, hi)
    nxt = np.minimum(seg_idx + 1, first[sample_owner] + counts[sample_owner] - 1)
    seg_len = arc[nxt] - arc[seg_idx]
    t = np.where(seg_len > 1e-9, (s - arc[seg_idx]) / np.maximum(seg_len, 1e-9), 0.0)
    t = np.clip(t, 0.0, 1.0)[:, None]
    sample = pts[seg_idx] * (1 - t) + pts[nxt] * t
    tangent = pts[nxt] - pts[seg_idx]
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(norm > 1e-9, tangent / np.maximum(norm, 1e-9), 0.0)
    # Chunks: chunk j of a feature holds its samples j*(P-1) .. j*(P-1)+P-1.
    step = chunk_points - 1
    n_chunks = np.maximum(1, -(-(n_samples - 1) // step))
    chunk_owner = np.repeat(np.arange(n_f), n_chunks)
    chunk_j = np.arange(n_chunks.sum()) - np.repeat(np.cumsum(n_chunks) - n_chunks, n_chunks)
    within = chunk_j[:, None] * step + np.arange(chunk_points)[None, :]
    mask = within < n_samples[chunk_owner][:, None]
    sample_base = np.cumsum(n_samples) - n_samples
    flat = np.where(mask, sample_base[chunk_owner][:, None] + within, 0)
    points = np.where(mask[..., None], sample[flat], 0.0).astype(np.float32)
    direction = np.where(mask[..., None], tangent[flat], 0.0).astype(np.float32)
    return points, direction, mask, features[chunk_owner]


def map_chunks(road_map: RoadMap, config: PriorConfig) -> MapChunks:
    """Resample a scene's lanes and road edges once; every target of the scene selects from the result."""
    lanes = road_map.features_of(LANE_TYPES)
    edges = road_map.features_of(ROAD_EDGE_TYPES)
    parts = [_resample(road_map, f, config.point_spacing, config.chunk_points) for f in (lanes, edges)]
    points = np.concatenate([p[0] for p in parts])
    direction = np.concatenate([p[1] for p in parts])
    mask = np.concatenate([p[2] for p in parts])
    feature = np.concatenate([p[3] for p in parts])
    lut = np.zeros(max(t.value for t in MapFeatureType) + 1, np.int64)
    for kind, value in _TYPE_ID.items():
        lut[kind.value] = value
    type_id = lut[road_map.feature_type[feature].astype(np.int64)] if len(feature) else np.zeros(0, np.int64)
    return MapChunks(points, direction, mask, type_id, type_id < 4)


def kinematic_goals(speed: float, config: PriorConfig) -> tuple[np.ndarray, np.ndarray]:
    """[K, 4] endpoints (x, y, cos, sin of the final heading) of constant speed/yaw-rate arcs over 8 s, and a mask.

    Speeds are `kin_speed_factors` x the current speed plus `kin_abs_speeds`; candidates slower than 0.1 m/s are
    masked (they would all sit on the stopping point, which is the last candidate).
    """
    speeds = np.concatenate([np.asarray(config.kin_speed_factors) * speed, np.asarray(config.kin_abs_speeds)])
    rates = np.asarray(config.kin_yaw_rates, np.float64)
    u, w = np.meshgrid(speeds, rates, indexing="ij")
    u, w = u.ravel(), w.ravel()
    turn = w * HORIZON
    small = np.abs(w) < 1e-6
    w_safe = np.where(small, 1.0, w)
    x = np.where(small, u * HORIZON, u / w_safe * np.sin(turn))
    y = np.where(small, 0.0, u / w_safe * (1.0 - np.cos(turn)))
    goals = np.stack([x, y, np.cos(turn), np.sin(turn)], axis=1)
    goals = np.concatenate([goals, [[0.0, 0.0, 1.0, 0.0]]])
    mask = np.concatenate([u > 0.1, [True]])
    return goals.astype(np.float32), mask


def to_local(xy: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Scene-frame points [..., 2] to a frame at `origin` with x along `heading`."""
    c, s = np.cos(heading), np.sin(heading)
    d = np.asarray(xy, np.float64) - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def to_scene(xy: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Inverse of `to_local`."""
    c, s = np.cos(heading), np.sin(heading)
    xy = np.asarray(xy, np.float64)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1) + origin


def agent_history(scenario: Scenario, agents: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """[A, AGENT_FEATURES] float32 histories (frames 0..10) in the target frame; invalid frames are all zero."""
    t = slice(0, HISTORY)
    valid = scenario.valid[agents, t]
    xy = to_local(np.stack([scenario.x[agents, t], scenario.y[agents, t]], -1), origin, heading)
    c, s = np.cos(heading), np.sin(heading)
    vx, vy = scenario.vx[agents, t], scenario.vy[agents, t]
    vel = np.stack([c * vx + s * vy, -s * vx + c * vy], -1)
    rel = scenario.yaw[agents, t] - heading
    steps = np.concatenate([xy, np.cos(rel)[..., None], np.sin(rel)[..., None], vel, valid[..., None]], axis=-1)
    steps = np.where(valid[..., None], steps, 0.0)
    onehot = np.eye(len(AgentType))[scenario.agent_type[agents].astype(np.int64)]
    size = np.stack([scenario.length[agents], scenario.width[agents]], -1)
    return np.concatenate([steps.reshape(len(agents), -1), onehot, size], axis=1).astype(np.float32)


def influencer_input(
    scenario: Scenario,
    influencer: int,
    origin: np.ndarray,
    heading: float,
    config: PriorConfig,
    future: np.ndarray | None = None,
) -> np.ndarray:
    """[S, 3] (x, y, valid) samples of the influencer's future (every `influencer_stride` frames) in the target frame.

    `future` ([80, 2] scene frame, frames 11..90) replaces the logged future; NaN rows count as missing.
    """
    samples = np.arange(
        CURRENT_INDEX + config.influencer_stride, CURRENT_INDEX + N_FUTURE + 1, config.influencer_stride
    )
    if future is not None:
        fut = np.asarray(future, np.float64)
        if fut.shape != (N_FUTURE, 2):
            raise ValueError(f"influencer future must be [{N_FUTURE}, 2], got {list(fut.shape)}")
        fut = fut[samples - CURRENT_INDEX - 1]
        ok = np.all(np.isfinite(fut), axis=1)
    else:
        fut = np.stack([scenario.x[influencer, samples], scenario.y[influencer, samples]], -1)
        ok = scenario.valid[influencer, samples]
    out = np.zeros((len(samples), 3), np.float32)
    out[:, :2] = np.where(ok[:, None], to_local(np.where(ok[:, None], fut, 0.0), origin, heading), 0.0)
    out[:, 2] = ok
    return out


def current_speed(scenario: Scenario, agent: int) -> float:
    return float(np.hypot(scenario.vx[agent, CURRENT_INDEX], scenario.vy[agent, CURRENT_INDEX]))


def target_frame(scenario: Scenario, agent: int) -> tuple[np.ndarray, float]:
    """Origin (frame-10 position, float64) and heading (frame-10 yaw) of the agent-centric frame."""
    if not scenario.valid[agent, CURRENT_INDEX]:
        raise ValueError(f"{scenario.scenario_id}: agent {agent} is not valid at frame {CURRENT_INDEX}")
    t = CURRENT_INDEX
    origin = np.array([scenario.x[agent, t], scenario.y[agent, t]], np.float64)
    return origin, float(scenario.yaw[agent, t])


def _select(local: np.ndarray, mask: np.ndarray, candidates: np.ndarray, centre: float, radius: float, k: int):
    """Indices (nearest first, ties by index) of up to k chunks with a point within `radius` of (centre, 0)."""
    if len(candidates) == 0:
        return candidates
    pts = local[candidates]
    d = np.hypot(pts[..., 0] - centre, pts[..., 1])
    d = np.where(mask[candidates], d, np.inf).min(axis=1)
    order = np.argsort(d, kind="stable")
    order = order[d[order] < radius][:k]
    return candidates[order]


def target_features(
    scenario: Scenario,
    agent: int,
    chunks: MapChunks,
    config: PriorConfig,
    influencer: int | None = None,
    influencer_future: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The fixed-size inputs of one target (shapes in `FEATURE_SHAPES`), plus its frame and, where logged, its future.

    `influencer_future` ([80, 2] scene frame, frames 11..90) overrides the influencer's logged future; frames with
    NaN count as missing. Without `influencer` the conditional input is absent (marginal prediction).
    """
    origin, heading = target_frame(scenario, agent)
    speed = current_speed(scenario, agent)
    out: dict[str, np.ndarray] = {}
    out["agent"] = agent_history(scenario, np.array([agent]), origin, heading)[0]

    others = np.flatnonzero(scenario.valid[:, CURRENT_INDEX])
    others = others[others != agent]
    pos = np.stack([scenario.x[others, CURRENT_INDEX], scenario.y[others, CURRENT_INDEX]], -1)
    dist = np.hypot(pos[:, 0] - origin[0], pos[:, 1] - origin[1])
    order = np.argsort(dist, kind="stable")
    order = order[dist[order] < config.neighbour_radius][: config.max_neighbours]
    nbr = np.zeros((config.max_neighbours, AGENT_FEATURES), np.float32)
    nbr_mask = np.zeros(config.max_neighbours, bool)
    if len(order):
        nbr[: len(order)] = agent_history(scenario, others[order], origin, heading)
        nbr_mask[: len(order)] = True
    out["nbr"], out["nbr_mask"] = nbr, nbr_mask

    reach = speed * HORIZON
    local = to_local(chunks.points, origin, heading).astype(np.float32)
    c, s = np.cos(heading), np.sin(heading)
    d = chunks.direction
    local_dir = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1).astype(np.float32)
    centre = min(0.4 * reach, 100.0)
    for name, is_lane, k, radius in (
        ("lane", True, config.max_lane_chunks, config.map_radius + 0.6 * reach),
        ("edge", False, config.max_edge_chunks, config.map_radius),
    ):
        pick = _select(local, chunks.mask, np.flatnonzero(chunks.is_lane == is_lane), centre, radius, k)
        feat = np.zeros((k, config.chunk_points, 4), np.float32)
        mask = np.zeros((k, config.chunk_points), bool)
        types = np.zeros(k, np.int64)
        n = len(pick)
        feat[:n, :, :2], feat[:n, :, 2:] = local[pick], local_dir[pick]
        mask[:n], types[:n] = chunks.mask[pick], chunks.type_id[pick]
        feat[~mask] = 0.0
        out[name], out[f"{name}_mask"], out[f"{name}_type"] = feat, mask, types

    out["kin"], out["kin_mask"] = kinematic_goals(speed, config)

    present = influencer is not None
    if present:
        infl = influencer_input(scenario, influencer, origin, heading, config, influencer_future)
    else:
        infl = np.zeros((N_FUTURE // config.influencer_stride, 3), np.float32)
    out["infl"], out["infl_mask"] = infl, np.array(present)

    fut_t = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    fmask = scenario.valid[agent, fut_t]
    fut = to_local(np.stack([scenario.x[agent, fut_t], scenario.y[agent, fut_t]], -1), origin, heading)
    out["future"] = np.where(fmask[:, None], fut, 0.0).astype(np.float32)
    out["future_mask"] = fmask.copy()
    out["origin"], out["heading"], out["speed"] = origin, np.array(heading), np.array(speed, np.float32)
    return out


FEATURE_KEYS = (
    "agent",
    "nbr",
    "nbr_mask",
    "lane",
    "lane_mask",
    "lane_type",
    "edge",
    "edge_mask",
    "edge_type",
    "kin",
    "kin_mask",
    "infl",
    "infl_mask",
    "future",
    "future_mask",
    "origin",
    "heading",
    "speed",
)
"""Keys of `target_features` (a batch stacks each along a new first axis B):
agent [83]; nbr [N, 83], nbr_mask [N]; lane [L, P, 4] (x, y, tangent), lane_mask [L, P], lane_type [L];
edge [E, P, 4], edge_mask [E, P], edge_type [E]; kin [K, 4] (x, y, cos, sin), kin_mask [K]; infl [S, 3]
(x, y, valid), infl_mask []; future [80, 2], future_mask [80]; origin [2] float64; heading []; speed []."""


def stack(records: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack per-target records into a batch (every array is fixed-size)."""
    return {k: np.stack([r[k] for r in records]) for k in FEATURE_KEYS}
