"""Scenario datatypes: frozen dataclasses of numpy arrays, shapes in the docstrings, each with `validate()`.

Every array is float32 on coordinates recentred on the SDC's current position (the float64 offset is kept),
so that geometry stays precise where WOMD coordinates reach 4e4 m. Headings are wrapped to [-pi, pi).
Invalid frames keep whatever value the source had at that slot but must never be read: always mask with `valid`.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, DT_TOLERANCE
from catbench.errors import CatbenchError
from catbench.geometry import polylines_to_segments
from catbench.geometry import wrap_angle as wrap_angle  # re-exported: the scenario datatypes' angle convention


class ScenarioError(CatbenchError):
    """A scenario or a source record that breaks an invariant; the message names the field."""


class AgentType(enum.IntEnum):
    VEHICLE = 0
    PEDESTRIAN = 1
    CYCLIST = 2
    OTHER = 3


class MapFeatureType(enum.IntEnum):
    """Map feature types, following the WOMD / ScenarioNet vocabulary."""

    LANE_FREEWAY = 1
    LANE_SURFACE_STREET = 2
    LANE_BIKE_LANE = 3
    LANE_UNKNOWN = 4
    ROAD_LINE_BROKEN_SINGLE_WHITE = 10
    ROAD_LINE_SOLID_SINGLE_WHITE = 11
    ROAD_LINE_SOLID_DOUBLE_WHITE = 12
    ROAD_LINE_BROKEN_SINGLE_YELLOW = 13
    ROAD_LINE_BROKEN_DOUBLE_YELLOW = 14
    ROAD_LINE_SOLID_SINGLE_YELLOW = 15
    ROAD_LINE_SOLID_DOUBLE_YELLOW = 16
    ROAD_LINE_PASSING_DOUBLE_YELLOW = 17
    ROAD_LINE_UNKNOWN = 18
    ROAD_EDGE_BOUNDARY = 20
    ROAD_EDGE_MEDIAN = 21
    ROAD_EDGE_UNKNOWN = 22
    CROSSWALK = 30
    SPEED_BUMP = 31
    DRIVEWAY = 32
    STOP_SIGN = 40

    @property
    def is_lane(self) -> bool:
        return 1 <= self.value <= 4

    @property
    def is_road_line(self) -> bool:
        return 10 <= self.value <= 18

    @property
    def is_road_edge(self) -> bool:
        return 20 <= self.value <= 22


LANE_TYPES = np.array([t.value for t in MapFeatureType if t.is_lane], dtype=np.int16)
ROAD_LINE_TYPES = np.array([t.value for t in MapFeatureType if t.is_road_line], dtype=np.int16)
ROAD_EDGE_TYPES = np.array([t.value for t in MapFeatureType if t.is_road_edge], dtype=np.int16)


class LaneState(enum.IntEnum):
    """Traffic-light state of a lane (WOMD's LANE_STATE_* values)."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


def _csr_ok(start: np.ndarray, index: np.ndarray, n_rows: int, n_targets: int) -> bool:
    return (
        start.shape == (n_rows + 1,)
        and start[0] == 0
        and start[-1] == index.shape[0]
        and bool(np.all(np.diff(start) >= 0))
        and bool(np.all((index >= 0) & (index < n_targets)))
    )


def _check(condition: bool, field: str, what: str) -> None:
    if not condition:
        raise ScenarioError(f"{field}: {what}")


@dataclass(frozen=True, eq=False)
class RoadMap:
    """The map as typed polylines, packed so that a whole map is a handful of arrays (F features, P points).

    Feature f's points are `points[feature_start[f]:feature_start[f + 1]]`. Crosswalks and speed bumps are
    closed polygons (first point not repeated); a stop sign is a single point. Links between lanes are in
    CSR form over feature indices (not source ids): lane f's exit lanes are
    `exit_index[exit_start[f]:exit_start[f + 1]]`; non-lanes have no links.

    Attributes:
      points: [P, 2] float32, recentred x, y (m).
      feature_start: [F + 1] int64 offsets into `points`.
      feature_type: [F] int16, `MapFeatureType` values.
      feature_id: [F] str, the source's feature id.
      lane_width: [P, 2] float32 half-widths (left, right) of the lane at each point (m); NaN off lanes
        or where the source gives none.
      speed_limit: [F] float32, m/s; NaN where unknown and on non-lanes.
      entry_start, entry_index: CSR [F + 1], [E_in] int64, lanes leading into each lane.
      exit_start, exit_index: CSR [F + 1], [E_out] int64, lanes each lane leads to.
      left_start, left_index: CSR [F + 1], [E_l] int64, left neighbour lanes.
      right_start, right_index: CSR [F + 1], [E_r] int64, right neighbour lanes.
    """

    points: np.ndarray
    feature_start: np.ndarray
    feature_type: np.ndarray
    feature_id: np.ndarray
    lane_width: np.ndarray
    speed_limit: np.ndarray
    entry_start: np.ndarray
    entry_index: np.ndarray
    exit_start: np.ndarray
    exit_index: np.ndarray
    left_start: np.ndarray
    left_index: np.ndarray
    right_start: np.ndarray
    right_index: np.ndarray

    LINKS = ("entry", "exit", "left", "right")

    @property
    def n_features(self) -> int:
        return int(self.feature_type.shape[0])

    def polyline(self, feature: int) -> np.ndarray:
        """[K, 2] points of one feature."""
        return self.points[self.feature_start[feature] : self.feature_start[feature + 1]]

    def links(self, kind: str, feature: int) -> np.ndarray:
        """Feature indices linked to `feature`; `kind` is one of `LINKS`."""
        start = getattr(self, f"{kind}_start")
        return getattr(self, f"{kind}_index")[start[feature] : start[feature + 1]]

    def features_of(self, types: np.ndarray) -> np.ndarray:
        """Indices of the features whose type is in `types` (e.g. `ROAD_EDGE_TYPES`)."""
        return np.flatnonzero(np.isin(self.feature_type, types))

    def polylines(self, types: Iterable[int]) -> list[np.ndarray]:
        """The [K, 2] polylines (K >= 2) of the features whose type is in `types` (any iterable of type values),
        in feature order."""
        lines = (self.polyline(int(f)) for f in self.features_of(np.array([int(v) for v in types], np.int16)))
        return [line for line in lines if len(line) >= 2]

    def segments(self, types: Iterable[int], tolerance: float | None = None) -> np.ndarray:
        """[S, 2, 2] float32 consecutive point pairs of every polyline of the given types (edges, lines), each
        polyline Douglas-Peucker simplified to `tolerance` (m) first when given; see `polylines_to_segments`."""
        return polylines_to_segments(self.polylines(types), tolerance)

    def edge_segments(self) -> np.ndarray:
        """[S, 2, 2] float32 road-edge segments, in the direction the source draws them (the road on their left).

        The one source of road edges for every stage: the prior's "beyond an edge" test on points
        (`catbench.prior.metrics.beyond_edge`) and the adversary's "box crossing an edge" test
        (`catbench.adversary.plausibility.crosses_edges`) read the same segments. Built once per map (read-only):
        the prior, the adversary and the metrics ask for them on every call.
        """
        cached = self.__dict__.get("_edge_segments")
        if cached is None:
            cached = self.segments(ROAD_EDGE_TYPES)
            cached.flags.writeable = False
            object.__setattr__(self, "_edge_segments", cached)
        return cached

    def validate(self) -> None:
        n_f, n_p = self.n_features, self.points.shape[0]
        _check(
            self.points.dtype == np.float32 and self.points.shape == (n_p, 2), "map.points", "must be [P, 2] float32"
        )
        _check(bool(np.all(np.isfinite(self.points))), "map.points", "must be finite")
        _check(self.feature_start.shape == (n_f + 1,), "map.feature_start", "must be [F + 1]")
        _check(
            n_f == 0 or (self.feature_start[0] == 0 and self.feature_start[-1] == n_p),
            "map.feature_start",
            "must start at 0 and end at P",
        )
        _check(bool(np.all(np.diff(self.feature_start) >= 1)), "map.feature_start", "every feature needs a point")
        _check(self.feature_id.shape == (n_f,), "map.feature_id", "must be [F]")
        _check(
            bool(np.all(np.isin(self.feature_type, [t.value for t in MapFeatureType]))),
            "map.feature_type",
            "unknown MapFeatureType value",
        )
        _check(
            self.lane_width.shape == (n_p, 2) and self.lane_width.dtype == np.float32,
            "map.lane_width",
            "must be [P, 2] float32",
        )
        _check(self.speed_limit.shape == (n_f,), "map.speed_limit", "must be [F]")
        for kind in self.LINKS:
            _check(
                _csr_ok(getattr(self, f"{kind}_start"), getattr(self, f"{kind}_index"), n_f, n_f),
                f"map.{kind}_start/{kind}_index",
                "must be CSR over feature indices",
            )


@dataclass(frozen=True, eq=False)
class TrafficLights:
    """Traffic-light states per controlled lane (S signals, T frames).

    Attributes:
      lane: [S] int64, feature index of the controlled lane (-1 when the lane is not in the map).
      stop_point: [S, 2] float32, recentred stop-line position (m).
      state: [S, T] int8, `LaneState` values per frame.
    """

    lane: np.ndarray
    stop_point: np.ndarray
    state: np.ndarray

    def validate(self, n_frames: int, n_features: int) -> None:
        n_s = self.lane.shape[0]
        _check(self.stop_point.shape == (n_s, 2), "traffic_lights.stop_point", "must be [S, 2]")
        _check(self.state.shape == (n_s, n_frames), "traffic_lights.state", f"must be [S, {n_frames}]")
        _check(bool(np.all((self.lane >= -1) & (self.lane < n_features))), "traffic_lights.lane", "out of range")
        _check(bool(np.all(np.isfinite(self.stop_point))), "traffic_lights.stop_point", "must be finite")


AGENT_ARRAYS = ("x", "y", "yaw", "vx", "vy")


@dataclass(frozen=True, eq=False)
class Scenario:
    """One 91-frame traffic scene at 10 Hz (N agents, T frames), recentred on the SDC's current position.

    Attributes:
      scenario_id: unique id in the bank (source scene id, plus `@w<start>` for windows of longer scenes).
      source_scene_id: the scene id in the source dataset.
      source: dataset and file the scene came from (e.g. "waymo:raw_scenes_500/12.pkl", "synthetic:merge").
      dt: seconds between frames (0.1).
      current_index: index of the current frame (10).
      offset: [2] float64, the source coordinates of the recentring origin: source = stored + offset.
      x, y: [N, T] float32 recentred position of each agent's box centre (m).
      yaw: [N, T] float32 heading, wrapped to [-pi, pi).
      vx, vy: [N, T] float32 velocity (m/s).
      valid: [N, T] bool; invalid frames must not be read, interpolated over or drawn.
      length, width, height: [N] float32 box size (m).
      agent_type: [N] int8, `AgentType` values.
      track_id: [N] str, the source's track id.
      sdc: index of the self-driving car (the ego); valid at the current frame.
      adversary: index of the opponent, a vehicle other than the SDC valid at the current frame.
      adversary_rule: how `adversary` was chosen: "objects_of_interest" (the first of the source's labelled
        objects of interest, other than the SDC, that is a vehicle valid at the current frame) or
        "closest_to_sdc_path" (where there is none: the vehicle valid at the current frame whose valid positions
        come closest to any valid SDC position of the scenario, a path distance over all pairs of frames, not a
        time-aligned one; ties go to the lower index).
      road_map: the map.
      traffic_lights: the signal states.
    """

    scenario_id: str
    source_scene_id: str
    source: str
    dt: float
    current_index: int
    offset: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    valid: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    agent_type: np.ndarray
    track_id: np.ndarray
    sdc: int
    adversary: int
    adversary_rule: str
    road_map: RoadMap
    traffic_lights: TrafficLights

    @property
    def n_agents(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_frames(self) -> int:
        return int(self.x.shape[1])

    def replace(self, **changes: object) -> Scenario:
        """A copy with some fields changed (the dataclass is frozen)."""
        return dataclasses.replace(self, **changes)

    def validate(self) -> Scenario:
        """Raise `ScenarioError` naming the first broken field; return self so it chains."""
        _check(bool(self.scenario_id), "scenario_id", "must not be empty")
        _check(abs(self.dt - DT) <= DT_TOLERANCE, "dt", f"must be {DT} s, got {self.dt}")
        _check(self.current_index == CURRENT_INDEX, "current_index", f"must be {CURRENT_INDEX}")
        _check(self.offset.shape == (2,) and self.offset.dtype == np.float64, "offset", "must be [2] float64")
        _check(bool(np.all(np.isfinite(self.offset))), "offset", "must be finite")
        n = self.n_agents
        _check(n >= 1, "x", "scenario has no agents")
        shape = self.x.shape
        _check(shape[1] > self.current_index, "x", f"needs more than {self.current_index} frames")
        for name in AGENT_ARRAYS:
            arr = getattr(self, name)
            _check(arr.shape == shape and arr.dtype == np.float32, name, f"must be {shape} float32")
            _check(bool(np.all(np.isfinite(arr[self.valid]))), name, "non-finite value on a valid frame")
        _check(self.valid.shape == shape and self.valid.dtype == np.bool_, "valid", f"must be {shape} bool")
        _check(bool(np.all(np.abs(self.yaw[self.valid]) <= np.pi + 1e-5)), "yaw", "must be wrapped to [-pi, pi]")
        for name in ("length", "width", "height"):
            arr = getattr(self, name)
            _check(arr.shape == (n,) and arr.dtype == np.float32, name, f"must be [{n}] float32")
            _check(bool(np.all(np.isfinite(arr) & (arr > 0))), name, "must be finite and positive")
        _check(self.agent_type.shape == (n,), "agent_type", f"must be [{n}]")
        _check(bool(np.all(np.isin(self.agent_type, [t.value for t in AgentType]))), "agent_type", "unknown value")
        _check(self.track_id.shape == (n,), "track_id", f"must be [{n}]")
        _check(0 <= self.sdc < n, "sdc", "out of range")
        _check(bool(self.valid[self.sdc, self.current_index]), "sdc", "not valid at the current frame")
        _check(0 <= self.adversary < n and self.adversary != self.sdc, "adversary", "must be an agent other than sdc")
        _check(bool(self.valid[self.adversary, self.current_index]), "adversary", "not valid at the current frame")
        _check(self.agent_type[self.adversary] == AgentType.VEHICLE, "adversary", "must be a vehicle")
        _check(self.adversary_rule in ("objects_of_interest", "closest_to_sdc_path"), "adversary_rule", "unknown rule")
        self.road_map.validate()
        self.traffic_lights.validate(self.n_frames, self.road_map.n_features)
        return self
