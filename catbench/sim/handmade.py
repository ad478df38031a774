"""Hand-built scenarios: a few boxes on given tracks, road edges as polylines. For tests and worked examples where
the expected crash, off-road or completion can be computed by hand."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, N_FRAMES
from catbench.scenario.types import AgentType, MapFeatureType, RoadMap, Scenario, TrafficLights, wrap_angle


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


def _road_map(features: Sequence[tuple[MapFeatureType, np.ndarray]]) -> RoadMap:
    points = [np.asarray(p, np.float32).reshape(-1, 2) for _, p in features]
    counts = np.array([len(p) for p in points], np.int64)
    n_f = len(points)
    empty = np.zeros(0, np.int64)
    csr = np.zeros(n_f + 1, np.int64)
    return RoadMap(
        points=np.concatenate(points) if points else np.zeros((0, 2), np.float32),
        feature_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        feature_type=np.array([int(t) for t, _ in features], np.int16),
        feature_id=np.array([str(i) for i in range(n_f)]),
        lane_width=np.full((int(counts.sum()), 2), np.nan, np.float32),
        speed_limit=np.full(n_f, np.nan, np.float32),
        entry_start=csr, entry_index=empty, exit_start=csr, exit_index=empty,
        left_start=csr, left_index=empty, right_start=csr, right_index=empty,
    )  # fmt: skip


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
        road_map=_road_map(features),
        traffic_lights=TrafficLights(
            lane=np.zeros(0, np.int64), stop_point=np.zeros((0, 2), np.float32), state=np.zeros((0, n_frames), np.int8)
        ),
    )
    return scenario.validate()
