"""Hand-built scenes for tests and worked examples, where the expected crash, off-road or route can be worked out by
hand (as Waymax's `utils/test_utils.py`). Every test that needs a map it can draw uses `road_map`; whole scenarios
of boxes on given tracks come from `handmade_scenario`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, N_FRAMES
from catbench.geometry import wrap_angle
from catbench.scenario.types import AgentType, MapFeatureType, RoadMap, Scenario, TrafficLights

Links = Mapping[int, Sequence[int]]
"""Feature index -> linked feature indices (exits or neighbours)."""


def _csr(links: Links | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    rows = [list((links or {}).get(i, ())) for i in range(n)]
    start = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
    return start, np.array([j for r in rows for j in r], np.int64)


def road_map(
    features: Sequence[tuple[MapFeatureType, np.ndarray]],
    exits: Links | None = None,
    neighbours: Links | None = None,
    half_width: Sequence[float] | None = None,
    speed_limit: Sequence[float] | None = None,
) -> RoadMap:
    """A map of `(type, polyline [K, 2])` features; `exits` and `neighbours` (left) link feature indices, per feature
    `half_width` (m, lanes) and `speed_limit` (m/s) default to NaN. Feature ids are "f0", "f1", ..."""
    points = [np.asarray(p, np.float32).reshape(-1, 2) for _, p in features]
    counts = np.array([len(p) for p in points], np.int64)
    n = len(points)
    width = np.repeat(np.full(n, np.nan) if half_width is None else np.asarray(half_width, np.float64), counts)
    entry, right = _csr(None, n), _csr(None, n)
    (exit_start, exit_index), (left_start, left_index) = _csr(exits, n), _csr(neighbours, n)
    return RoadMap(
        points=np.concatenate(points) if points else np.zeros((0, 2), np.float32),
        feature_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        feature_type=np.array([int(t) for t, _ in features], np.int16),
        feature_id=np.array([f"f{i}" for i in range(n)]),
        lane_width=np.repeat(width[:, None], 2, axis=1).astype(np.float32),
        speed_limit=(np.full(n, np.nan) if speed_limit is None else np.asarray(speed_limit)).astype(np.float32),
        entry_start=entry[0], entry_index=entry[1], exit_start=exit_start, exit_index=exit_index,
        left_start=left_start, left_index=left_index, right_start=right[0], right_index=right[1],
    )  # fmt: skip


def with_features(
    base: RoadMap, features: Sequence[tuple[MapFeatureType, np.ndarray]], speed_limit: Sequence[float] | None = None
) -> RoadMap:
    """`base` (a map without links) with `features` appended; their speed limits default to NaN."""
    old = [(MapFeatureType(int(base.feature_type[f])), base.polyline(f)) for f in range(base.n_features)]
    new_limits = [np.nan] * len(features) if speed_limit is None else list(speed_limit)
    return road_map([*old, *features], speed_limit=[*base.speed_limit.tolist(), *new_limits])


def no_lights(n_frames: int = N_FRAMES) -> TrafficLights:
    """Traffic lights of a scene without any."""
    return TrafficLights(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), np.zeros((0, n_frames), np.int8))


def constant_track(
    x0: float, y0: float, yaw: float, speed: float, accel: float = 0.0, n_frames: int = N_FRAMES
) -> np.ndarray:
    """[T, 3] (x, y, yaw) of a box moving straight along `yaw` from (x0, y0) at `speed` + `accel` t (m/s),
    stopping at 0."""
    t = np.arange(n_frames) * DT
    if accel < 0 and speed > 0:
        t_stop = speed / -accel
        s = np.where(t < t_stop, speed * t + 0.5 * accel * t * t, 0.5 * speed * t_stop)
    else:
        s = speed * t + 0.5 * accel * t * t
    return np.stack([x0 + s * np.cos(yaw), y0 + s * np.sin(yaw), np.full(n_frames, yaw)], axis=1)


def handmade_scenario(
    tracks: Sequence[np.ndarray],
    valid: Sequence[np.ndarray] | None = None,
    sizes: Sequence[tuple[float, float]] | None = None,
    types: Sequence[AgentType] | None = None,
    edges: Sequence[np.ndarray] = (),
    lines: Sequence[np.ndarray] = (),
    crosswalks: Sequence[np.ndarray] = (),
    sdc: int = 0,
    adversary: int = 1,
    scenario_id: str = "handmade",
) -> Scenario:
    """A validated scenario from per-agent `[T, 3]` (x, y, yaw) tracks.

    `valid` defaults to all frames, `sizes` to 4.5 x 2.0 m, `types` to vehicles (boxes are 1.5 m high); `edges`
    are road-edge polylines `[K, 2]`, `lines` white road lines, `crosswalks` polygons. Velocities are the finite
    differences of the positions. Coordinates are used as given (offset 0).
    """
    n = len(tracks)
    xyz = np.stack([np.asarray(t, np.float64) for t in tracks])  # [N, T, 3]
    n_frames = xyz.shape[1]
    valid_arr = np.ones((n, n_frames), bool) if valid is None else np.stack([np.asarray(v, bool) for v in valid])
    vel = np.gradient(xyz[..., :2], DT, axis=1)
    sizes = sizes or [(4.5, 2.0)] * n
    types = types or [AgentType.VEHICLE] * n
    features = [(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in edges]
    features += [(MapFeatureType.ROAD_LINE_SOLID_SINGLE_WHITE, e) for e in lines]
    features += [(MapFeatureType.CROSSWALK, c) for c in crosswalks]
    scenario = Scenario(
        scenario_id=scenario_id,
        source_scene_id=scenario_id,
        source="handmade",
        dt=DT,
        current_index=CURRENT_INDEX,
        offset=np.zeros(2),
        x=xyz[..., 0].astype(np.float32),
        y=xyz[..., 1].astype(np.float32),
        yaw=wrap_angle(xyz[..., 2]).astype(np.float32),
        vx=vel[..., 0].astype(np.float32),
        vy=vel[..., 1].astype(np.float32),
        valid=valid_arr,
        length=np.array([s[0] for s in sizes], np.float32),
        width=np.array([s[1] for s in sizes], np.float32),
        height=np.full(n, 1.5, np.float32),
        agent_type=np.array([int(t) for t in types], np.int8),
        track_id=np.array([str(100 + i) for i in range(n)]),
        sdc=sdc,
        adversary=adversary,
        adversary_rule="objects_of_interest",
        road_map=road_map(features),
        traffic_lights=no_lights(n_frames),
    )
    return scenario.validate()
