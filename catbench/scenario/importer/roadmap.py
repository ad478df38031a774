"""The map features and traffic lights of one ScenarioNet record, in float64 source coordinates."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from catbench.scenario.importer.derive import MapParts, derive_missing
from catbench.scenario.importer.fields import RecordError, _field
from catbench.scenario.types import LaneState, MapFeatureType, RoadMap, TrafficLights

MPH = 0.44704
"""Metres per second in one mile per hour."""

MAX_LANE_HALF_WIDTH = 8.0
"""Largest credible lane half-width (m). ScenarioNet's WOMD converter measures a half-width as the distance to the
nearest point of the boundary polyline after an index offset, which for about 5 % of known WOMD values lands on a far
part of the boundary (up to 200 m); larger values are treated as unknown (NaN)."""

_MAP_TYPES: dict[str, MapFeatureType] = {t.name: t for t in MapFeatureType}
_MAP_TYPES.update(
    {
        "LANE_SURFACE_UNSTRUCTURE": MapFeatureType.LANE_UNKNOWN,
        "UNKNOWN_LINE": MapFeatureType.ROAD_LINE_UNKNOWN,
        "UNKNOWN": MapFeatureType.ROAD_EDGE_UNKNOWN,
        "ROAD_EDGE_SIDEWALK": MapFeatureType.ROAD_EDGE_UNKNOWN,
    }
)
_POLYGON_TYPES = {MapFeatureType.CROSSWALK, MapFeatureType.SPEED_BUMP, MapFeatureType.DRIVEWAY}
_LINK_FIELDS = {"entry": "entry_lanes", "exit": "exit_lanes", "left": "left_neighbor", "right": "right_neighbor"}

_LANE_STATES: dict[object, LaneState] = {s.value: s for s in LaneState}
_LANE_STATES.update({f"LANE_STATE_{s.name}": s for s in LaneState})
_LANE_STATES.update(
    {
        "TRAFFIC_LIGHT_GREEN": LaneState.GO,
        "TRAFFIC_LIGHT_YELLOW": LaneState.CAUTION,
        "TRAFFIC_LIGHT_RED": LaneState.STOP,
        "TRAFFIC_LIGHT_UNKNOWN": LaneState.UNKNOWN,
    }
)


@dataclass(frozen=True)
class _MapSource:
    """The map in float64 source coordinates; `road_map(offset)` recentres it for one window."""

    points: np.ndarray
    fields: dict[str, np.ndarray]
    lane_start: dict[str, int]  # source id of each lane -> point index of its first point
    derived: list[dict[str, str]]  # what the importer derived where the source had none (`derive.derive_missing`)

    def road_map(self, offset: np.ndarray) -> RoadMap:
        return RoadMap(points=(self.points - offset).astype(np.float32), **self.fields)


def _csr(rows: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    start = np.zeros(len(rows) + 1, np.int64)
    start[1:] = np.cumsum([len(r) for r in rows])
    index = np.array([i for r in rows for i in r], np.int64)
    return start, index


def _link_ids(value: object) -> list[str]:
    """Source ids of a link list: plain ids (entry/exit lanes) or dicts with "feature_id" (neighbours)."""
    if not isinstance(value, list | tuple | np.ndarray):
        return []
    return [str(v["feature_id"]) if isinstance(v, Mapping) and "feature_id" in v else str(v) for v in value]


def _speed_limit(feature: Mapping) -> float:
    for key, scale in (("speed_limit_mph", MPH), ("speed_limit_kmh", 1 / 3.6), ("speed_limit", 1.0)):
        value = feature.get(key)
        if isinstance(value, int | float | np.number) and np.isfinite(value) and value > 0:
            return float(value) * scale
    return float("nan")


def _feature_points(feature: Mapping, ftype: MapFeatureType, path: str, file: str) -> np.ndarray | None:
    if ftype == MapFeatureType.STOP_SIGN:
        keys = ("position", "polyline", "polygon")
    elif ftype in _POLYGON_TYPES:
        keys = ("polygon", "polyline")
    else:
        keys = ("polyline", "polygon")
    key = next((k for k in keys if k in feature and feature[k] is not None), None)
    if key is None:
        return None
    try:
        arr = np.asarray(feature[key], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise RecordError(file, f"{path}.{key}: not a numeric array ({err})") from None
    if key == "position" or arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise RecordError(file, f"{path}.{key}: shape {arr.shape}, expected [K, >=2]")
    pts = arr[:, :2]
    if not np.all(np.isfinite(pts)):
        raise RecordError(file, f"{path}.{key}: NaN or inf points")
    if ftype == MapFeatureType.STOP_SIGN:
        return pts[:1]
    if ftype in _POLYGON_TYPES and len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        return pts[:-1]  # RoadMap polygons do not repeat the first point
    if str(feature.get("type")) == "ROAD_EDGE_SIDEWALK" and len(pts) > 1 and not np.array_equal(pts[0], pts[-1]):
        return np.concatenate([pts, pts[:1]])  # a closed ring as an edge polyline
    return pts


def _lane_polygon(feature: Mapping) -> np.ndarray | None:
    """A lane's outline [K, 2] (ScenarioNet's nuScenes converter writes one per lane), first point not repeated;
    None where there is none or it is not a finite [K >= 3, >= 2] array (it is optional: the lane is kept)."""
    try:
        arr = np.asarray(feature.get("polygon", ()), dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[0] < 3 or arr.shape[1] < 2 or not np.all(np.isfinite(arr[:, :2])):
        return None
    pts = arr[:, :2]
    return pts[:-1] if np.array_equal(pts[0], pts[-1]) else pts


def _map_parts(features: Mapping, file: str) -> tuple[MapParts, list[dict[str, list[str]]]]:
    """The features catbench keeps, in source order, and each one's links as source ids."""
    parts, raw_links = MapParts(), []
    for key, feature in features.items():
        path = f"map_features[{str(key)!r}]"
        if not isinstance(feature, Mapping):
            raise RecordError(file, f"{path}: must be a dict")
        ftype = _MAP_TYPES.get(str(feature.get("type")))
        if ftype is None:
            continue
        pts = _feature_points(feature, ftype, path, file)
        if pts is None or len(pts) == 0:
            continue
        width = np.full((len(pts), 2), np.nan)
        links: dict[str, list[str]] = {}
        if ftype.is_lane:
            w = np.asarray(feature.get("width", ()), dtype=np.float64)
            if w.shape == (len(pts), 2):
                width = np.where(np.isfinite(w) & (w > 0) & (w <= MAX_LANE_HALF_WIDTH), w, np.nan)
            links = {kind: _link_ids(feature.get(name)) for kind, name in _LINK_FIELDS.items()}
        parts.points.append(pts)
        parts.width.append(width)
        parts.types.append(int(ftype))
        parts.ids.append(str(key))
        parts.limits.append(_speed_limit(feature) if ftype.is_lane else np.nan)
        parts.polygons.append(_lane_polygon(feature) if ftype.is_lane else None)
        raw_links.append(links)
    return parts, raw_links


def _parse_map(features: object, file: str) -> _MapSource:
    if not isinstance(features, Mapping):
        raise RecordError(file, f"map_features: must be a dict, got {type(features).__name__}")
    parts, raw_links = _map_parts(features, file)
    lane_index = {fid: i for i, fid in enumerate(parts.ids) if MapFeatureType(parts.types[i]).is_lane}
    for kind in RoadMap.LINKS:
        parts.links[kind] = [[lane_index[t] for t in links.get(kind, []) if t in lane_index] for links in raw_links]
    derived = derive_missing(parts, MAX_LANE_HALF_WIDTH)
    n = len(parts.points)
    feature_start = np.zeros(n + 1, np.int64)
    feature_start[1:] = np.cumsum([len(p) for p in parts.points])
    fields: dict[str, np.ndarray] = {
        "feature_start": feature_start,
        "feature_type": np.array(parts.types, np.int16),
        "feature_id": np.array(parts.ids, dtype=str) if parts.ids else np.zeros(0, "<U1"),
        "lane_width": (np.concatenate(parts.width) if parts.width else np.zeros((0, 2))).astype(np.float32),
        "speed_limit": np.array(parts.limits, np.float32),
    }
    for kind in RoadMap.LINKS:
        fields[f"{kind}_start"], fields[f"{kind}_index"] = _csr(parts.links[kind])
    points = np.concatenate(parts.points) if parts.points else np.zeros((0, 2))
    lane_start = {fid: int(feature_start[i]) for fid, i in lane_index.items()}
    return _MapSource(points=points, fields=fields, lane_start=lane_start, derived=derived)


@dataclass(frozen=True)
class _LightsSource:
    lane: np.ndarray  # [S] feature index or -1
    stop_point: np.ndarray  # [S, 2] float64 source coordinates
    state: np.ndarray  # [S, T] int8

    def window(self, offset: np.ndarray, frames: slice) -> TrafficLights:
        return TrafficLights(
            lane=self.lane,
            stop_point=(self.stop_point - offset).astype(np.float32).reshape(-1, 2),
            state=self.state[:, frames],
        )


def _lane_state(value: object) -> int:
    if isinstance(value, np.generic):
        value = value.item()
    return int(_LANE_STATES.get(value, LaneState.UNKNOWN)) if isinstance(value, int | str) else 0


def _parse_lights(states: object, road: _MapSource, n_frames: int, file: str) -> _LightsSource:
    if not isinstance(states, Mapping):
        raise RecordError(file, f"dynamic_map_states: must be a dict, got {type(states).__name__}")
    lane_index = {str(fid): i for i, fid in enumerate(road.fields["feature_id"])}
    lanes, stops, frames = [], [], []
    for key, light in states.items():
        path = f"dynamic_map_states[{str(key)!r}]"
        if not isinstance(light, Mapping) or light.get("type", "TRAFFIC_LIGHT") != "TRAFFIC_LIGHT":
            continue
        lane_id = str(light.get("lane"))
        lane = lane_index.get(lane_id, -1)
        if lane >= 0 and not MapFeatureType(int(road.fields["feature_type"][lane])).is_lane:
            lane = -1
        stop = light.get("stop_point")
        if stop is not None:
            stop = np.asarray(stop, np.float64).reshape(-1)
        if stop is None or stop.shape[0] < 2 or not np.all(np.isfinite(stop[:2])):
            if lane < 0:
                continue  # neither a stop point nor a lane to place it on
            stop = road.points[road.lane_start[lane_id]]
        raw = _field(_field(light, "state", path, file), "object_state", f"{path}.state", file)
        if not isinstance(raw, list | tuple | np.ndarray) or len(raw) != n_frames:
            raise RecordError(file, f"{path}.state.object_state: needs {n_frames} entries")
        lanes.append(lane)
        stops.append(stop[:2])
        frames.append([_lane_state(v) for v in raw])
    return _LightsSource(
        lane=np.array(lanes, np.int64),
        stop_point=np.array(stops, np.float64).reshape(-1, 2),
        state=np.array(frames, np.int8).reshape(-1, n_frames),
    )
