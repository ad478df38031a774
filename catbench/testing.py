"""Hand-built scenes for tests and worked examples, where the expected crash, off-road or route can be worked out by
hand (as Waymax's `utils/test_utils.py`). Every test that needs a map it can draw uses `road_map`; whole scenarios
of boxes on given tracks come from `handmade_scenario`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, N_FRAMES, N_FUTURE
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



PED_START = (50.0, 8.0)
"""The crossing scene's pedestrian: 8 m left of the ego's lane, where the ego (10 m/s from x = 0) is at frame 50."""


def vru_crossing_scenario(scenario_id: str = "ped_crossing") -> Scenario:
    """Ego east at 10 m/s on y = 0 between edges at y = +-12 m; a car parked far off (the scenario's vehicle
    adversary, agent 1); a 0.6 x 0.6 m pedestrian standing at `PED_START` (agent 2)."""
    tracks = [constant_track(0.0, 0.0, 0.0, 10.0), constant_track(-30.0, 40.0, 0.0, 0.0),
              constant_track(*PED_START, -np.pi / 2, 0.0)]  # fmt: skip
    edges = [np.array([[-50.0, 12.0], [250.0, 12.0]]), np.array([[-50.0, -12.0], [250.0, -12.0]])]
    return handmade_scenario(tracks, sizes=[(4.5, 2.0), (4.5, 2.0), (0.6, 0.6)],
                             types=[AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN], edges=edges,
                             scenario_id=scenario_id)  # fmt: skip


class CrossingPedPrior:
    """A VRU-prior double for `vru_crossing_scenario`: three pedestrian modes, stay (0.6), walk back along the
    sidewalk (0.3), and cross the road at 2 m/s (0.1), which reaches y = 0 at frame 50, where the ego is."""

    def predict(self, scenario: Scenario, agent_index: int, num_modes: int = 32) -> tuple[np.ndarray, np.ndarray]:
        t = np.arange(1, N_FUTURE + 1) * DT
        x0, y0 = PED_START
        stay = np.stack([np.full(N_FUTURE, x0), np.full(N_FUTURE, y0)], -1)
        back = np.stack([x0 - 1.2 * t, np.full(N_FUTURE, y0)], -1)
        cross = np.stack([np.full(N_FUTURE, x0), y0 - 2.0 * t], -1)
        xy = np.stack([stay, back, cross])
        return np.concatenate([xy, np.zeros((3, N_FUTURE, 1))], -1), np.array([0.6, 0.3, 0.1])

# ScenarioNet records of a map given only as lane polygons, as ScenarioNet's nuScenes converter writes it (no road
# edges, no lane links, no widths), for the importer's derivations (`catbench.scenario.importer.derive`).

LANE_HALF_WIDTH = 1.75
"""Half-width (m) of the lanes of the polygon-only scenes below."""


def lane_outline(centreline: np.ndarray, half_width: float = LANE_HALF_WIDTH) -> np.ndarray:
    """[2K, 2] a lane's polygon: its left boundary, then its right boundary backwards (offsets along the normals)."""
    line = np.asarray(centreline, np.float64)
    tangent = np.gradient(line, axis=0)
    tangent /= np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return np.concatenate([line + half_width * normal, (line - half_width * normal)[::-1]])


def bezier_lane(start: Sequence[float], control: Sequence[float], end: Sequence[float], n: int = 21) -> np.ndarray:
    """[n, 2] a quadratic Bezier centreline (a junction's turning lane: tangent to both lanes it joins)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    p0, p1, p2 = (np.asarray(p, np.float64) for p in (start, control, end))
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2


def straight_lane(start: Sequence[float], end: Sequence[float], spacing: float = 1.0) -> np.ndarray:
    """[K, 2] a straight centreline from `start` to `end` with points about `spacing` apart."""
    start_arr, end_arr = np.asarray(start, np.float64), np.asarray(end, np.float64)
    k = max(int(np.ceil(np.hypot(*(end_arr - start_arr)) / spacing)), 1) + 1
    return np.linspace(start_arr, end_arr, k)


def two_lane_road(opposite: bool = True, x0: float = -60.0, x1: float = 140.0) -> dict[str, np.ndarray]:
    """Lane "east" along y = 0 (+x) and lane "north" along y = 3.5, driven -x (`opposite`) or +x: a road from
    y = -1.75 to y = 5.25 between x0 and x1."""
    other = straight_lane((x1, 3.5), (x0, 3.5)) if opposite else straight_lane((x0, 3.5), (x1, 3.5))
    return {"east": straight_lane((x0, 0.0), (x1, 0.0)), "north": other}


def t_junction_lanes() -> dict[str, np.ndarray]:
    """A two-way main road along x (eastbound y = 0, westbound y = 3.5) and a two-way side road from the south
    (northbound x = 1.75, southbound x = -1.75), split at the junction (|x| < 5, y > -5) as nuScenes lanes are:
    "e_in" -> "e_out" through "e_through", "w_in" -> "w_out" through "w_through", "n_in" turning right into
    "e_out" ("n_right") and left into "w_out" ("n_left"), "e_in" turning right into "s_out" ("e_right") and
    "w_in" turning left into it ("w_left")."""
    return {
        "e_in": straight_lane((-80.0, 0.0), (-5.0, 0.0)),
        "e_through": straight_lane((-5.0, 0.0), (5.0, 0.0)),
        "e_out": straight_lane((5.0, 0.0), (80.0, 0.0)),
        "w_in": straight_lane((80.0, 3.5), (5.0, 3.5)),
        "w_through": straight_lane((5.0, 3.5), (-5.0, 3.5)),
        "w_out": straight_lane((-5.0, 3.5), (-80.0, 3.5)),
        "n_in": straight_lane((1.75, -80.0), (1.75, -5.0)),
        "s_out": straight_lane((-1.75, -5.0), (-1.75, -80.0)),
        "n_right": bezier_lane((1.75, -5.0), (1.75, 0.0), (5.0, 0.0)),
        "n_left": bezier_lane((1.75, -5.0), (1.75, 3.5), (-5.0, 3.5)),
        "e_right": bezier_lane((-5.0, 0.0), (-1.75, 0.0), (-1.75, -5.0)),
        "w_left": bezier_lane((5.0, 3.5), (-1.75, 3.5), (-1.75, -5.0)),
    }


T_JUNCTION_EXITS = {
    "e_in": ["e_right", "e_through"],
    "e_through": ["e_out"],
    "w_in": ["w_left", "w_through"],
    "w_through": ["w_out"],
    "n_in": ["n_left", "n_right"],
    "n_right": ["e_out"],
    "n_left": ["w_out"],
    "e_right": ["s_out"],
    "w_left": ["s_out"],
}
"""The exit links of `t_junction_lanes` (lanes not named lead nowhere in the map)."""


def path_track(path: np.ndarray, speed: float, start: float = 0.0, n_frames: int = N_FRAMES) -> np.ndarray:
    """[T, 3] (x, y, yaw) of a car driving along the polyline `path` [K, 2] at `speed` (m/s) from arc length
    `start` (m); yaw is the path's direction. The path must be long enough for the whole track."""
    path = np.asarray(path, np.float64)
    seg = np.diff(path, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    s = start + speed * DT * np.arange(n_frames)
    if s[-1] > arc[-1]:
        raise ValueError(f"path of {arc[-1]:.1f} m is shorter than the track's {s[-1]:.1f} m")
    i = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - arc[i]) / np.maximum(arc[i + 1] - arc[i], 1e-12)
    xy = path[i] + t[:, None] * seg[i]
    return np.stack([xy[:, 0], xy[:, 1], np.arctan2(seg[i, 1], seg[i, 0])], axis=1)


def lane_polygon_record(
    lanes: Mapping[str, np.ndarray],
    tracks: Mapping[str, np.ndarray],
    sdc: str = "ego",
    origin: Sequence[float] = (500.0, -200.0),
    scene_id: str = "polygon-road",
) -> dict:
    """A ScenarioNet scene whose map is only lanes given as centreline `polyline` plus `polygon` (`lane_outline`),
    without widths, links or road edges; `tracks` are cars (4.5 x 2.0 x 1.5 m) as [T, 3] (x, y, yaw) in the
    lanes' frame, all valid. Everything is moved by `origin` (source coordinates are not recentred)."""
    shift = np.asarray(origin, np.float64)

    def lifted(xy: np.ndarray) -> np.ndarray:  # [K, 3] with z = 0, as converters write points
        return np.concatenate([np.asarray(xy, np.float64) + shift, np.zeros((len(xy), 1))], axis=1)

    features = {
        lane_id: {"type": "LANE_SURFACE_STREET", "polyline": lifted(line), "polygon": lifted(lane_outline(line))}
        for lane_id, line in lanes.items()
    }
    states = {}
    for track_id, xyyaw in tracks.items():
        xyyaw = np.asarray(xyyaw, np.float64)
        n = len(xyyaw)
        states[track_id] = {
            "type": "VEHICLE",
            "state": {
                "position": lifted(xyyaw[:, :2]),
                "heading": xyyaw[:, 2],
                "velocity": np.gradient(xyyaw[:, :2], DT, axis=0),
                "valid": np.ones(n, bool),
                "length": np.full(n, 4.5),
                "width": np.full(n, 2.0),
                "height": np.full(n, 1.5),
            },
        }
    n_frames = len(next(iter(tracks.values())))
    metadata = {"ts": np.arange(n_frames) * DT, "sdc_id": sdc, "dataset": "polygon-lanes", "scenario_id": scene_id}
    return {"id": scene_id, "tracks": states, "map_features": features, "dynamic_map_states": {}, "metadata": metadata}
