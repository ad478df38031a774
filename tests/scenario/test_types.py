"""Scenario datatypes: `validate()` names each broken field of a hand-made scenario; map helpers; angle wrapping."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.scenario.types import (
    LANE_TYPES,
    ROAD_EDGE_TYPES,
    AgentType,
    LaneState,
    MapFeatureType,
    RoadMap,
    Scenario,
    ScenarioError,
    TrafficLights,
    wrap_angle,
)

T = 91


def make_map() -> RoadMap:
    """Lane 0 (3 points) -> lane 1 (2 points), a road edge (3 points), a crosswalk (4 points), a stop sign."""
    points = np.array(
        [
            [0, 0],
            [10, 0],
            [20, 0],
            [20, 0],
            [30, 0],
            [0, -2],
            [10, -2],
            [20, -3],
            [5, 1],
            [7, 1],
            [7, 3],
            [5, 3],
            [9, 2],
        ],
        np.float32,
    )
    lane_width = np.full((13, 2), np.nan, np.float32)
    lane_width[:5] = 1.75
    empty = np.zeros(0, np.int64)
    t = MapFeatureType
    return RoadMap(
        points=points,
        feature_start=np.array([0, 3, 5, 8, 12, 13], np.int64),
        feature_type=np.array(
            [t.LANE_SURFACE_STREET, t.LANE_FREEWAY, t.ROAD_EDGE_BOUNDARY, t.CROSSWALK, t.STOP_SIGN], np.int16
        ),
        feature_id=np.array(["l0", "l1", "e0", "c0", "s0"]),
        lane_width=lane_width,
        speed_limit=np.array([11.0, 20.0, np.nan, np.nan, np.nan], np.float32),
        entry_start=np.array([0, 0, 1, 1, 1, 1], np.int64),
        entry_index=np.array([0], np.int64),
        exit_start=np.array([0, 1, 1, 1, 1, 1], np.int64),
        exit_index=np.array([1], np.int64),
        left_start=np.zeros(6, np.int64),
        left_index=empty,
        right_start=np.zeros(6, np.int64),
        right_index=empty,
    )


def make_scenario() -> Scenario:
    """Three agents: the SDC along lane 0, an adversary behind it, a pedestrian valid from frame 20."""
    t = np.arange(T, dtype=np.float32)
    x = np.stack([t * 0.5 - 5.0, t * 0.6 - 15.0, np.full(T, 8.0, np.float32)])
    y = np.stack([np.zeros(T), np.zeros(T), np.linspace(-4, 4, T)]).astype(np.float32)
    valid = np.ones((3, T), bool)
    valid[2, :20] = False
    x[2, :20] = 0.0
    y[2, :20] = 0.0
    return Scenario(
        scenario_id="hand-made",
        source_scene_id="hand-made",
        source="test:hand-made",
        dt=0.1,
        current_index=10,
        offset=np.array([1.0e4, -2.0e3]),
        x=x,
        y=y,
        yaw=np.where(valid, np.float32([[0.0], [0.0], [np.pi / 2]]), 0.0).astype(np.float32),
        vx=np.where(valid, np.float32([[5.0], [6.0], [0.0]]), 0.0).astype(np.float32),
        vy=np.where(valid, np.float32([[0.0], [0.0], [0.9]]), 0.0).astype(np.float32),
        valid=valid,
        length=np.float32([4.5, 4.8, 0.5]),
        width=np.float32([1.9, 2.0, 0.5]),
        height=np.float32([1.5, 1.6, 1.8]),
        agent_type=np.array([AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN], np.int8),
        track_id=np.array(["1", "2", "3"]),
        sdc=0,
        adversary=1,
        adversary_rule="objects_of_interest",
        road_map=make_map(),
        traffic_lights=TrafficLights(
            lane=np.array([0], np.int64),
            stop_point=np.float32([[20.0, 0.0]]),
            state=np.full((1, T), LaneState.GO, np.int8),
        ),
    )


def test_hand_made_scenario_is_valid():
    s = make_scenario()
    assert s.validate() is s
    assert s.n_agents == 3 and s.n_frames == T


def set_at(name: str, index: tuple, value: float):
    def change(s: Scenario) -> dict:
        arr = getattr(s, name).copy()
        arr[index] = value
        return {name: arr}

    return change


def map_change(**fields):
    def change(s: Scenario) -> dict:
        values = {k: (v(s.road_map) if callable(v) else v) for k, v in fields.items()}
        return {"road_map": RoadMap(**{**s.road_map.__dict__, **values})}

    return change


def lights_change(**fields):
    def change(s: Scenario) -> dict:
        return {"traffic_lights": TrafficLights(**{**s.traffic_lights.__dict__, **fields})}

    return change


BROKEN = {
    "empty id": (lambda s: {"scenario_id": ""}, "scenario_id"),
    "dt 0.2": (lambda s: {"dt": 0.2}, "dt"),
    "current index 5": (lambda s: {"current_index": 5}, "current_index"),
    "offset float32": (lambda s: {"offset": s.offset.astype(np.float32)}, "offset"),
    "offset nan": (set_at("offset", (0,), np.nan), "offset"),
    "no agents": (
        lambda s: {n: getattr(s, n)[:0] for n in ("x", "y", "yaw", "vx", "vy", "valid")},
        "x",
    ),
    "too few frames": (lambda s: {n: getattr(s, n)[:, :10] for n in ("x", "y", "yaw", "vx", "vy", "valid")}, "x"),
    "x float64": (lambda s: {"x": s.x.astype(np.float64)}, "x"),
    "vy wrong shape": (lambda s: {"vy": s.vy[:, :-1]}, "vy"),
    "y nan on valid frame": (set_at("y", (1, 50), np.nan), "y"),
    "vx inf on valid frame": (set_at("vx", (0, 3), np.inf), "vx"),
    "valid not bool": (lambda s: {"valid": s.valid.astype(np.int8)}, "valid"),
    "yaw not wrapped": (set_at("yaw", (0, 30), 4.0), "yaw"),
    "length zero": (set_at("length", (1,), 0.0), "length"),
    "width negative": (set_at("width", (2,), -1.0), "width"),
    "height nan": (set_at("height", (0,), np.nan), "height"),
    "length float64": (lambda s: {"length": s.length.astype(np.float64)}, "length"),
    "agent type 7": (set_at("agent_type", (2,), 7), "agent_type"),
    "track_id short": (lambda s: {"track_id": s.track_id[:2]}, "track_id"),
    "sdc out of range": (lambda s: {"sdc": 3}, "sdc"),
    "sdc not valid now": (lambda s: {"sdc": 2, "adversary": 1}, "sdc"),
    "adversary is sdc": (lambda s: {"adversary": 0}, "adversary"),
    "adversary not valid now": (lambda s: {"adversary": 2}, "adversary"),
    "adversary a static object": (set_at("agent_type", (1,), AgentType.OTHER), "adversary"),
    "adversary rule": (lambda s: {"adversary_rule": "random"}, "adversary_rule"),
    "map points float64": (map_change(points=lambda m: m.points.astype(np.float64)), "map.points"),
    "map point nan": (
        map_change(points=lambda m: np.where(np.arange(13)[:, None] == 4, np.nan, m.points)),
        "map.points",
    ),
    "feature_start short": (map_change(feature_start=lambda m: m.feature_start[:-1]), "map.feature_start"),
    "feature_start end": (
        map_change(feature_start=lambda m: m.feature_start - [0, 0, 0, 0, 0, 1]),
        "map.feature_start",
    ),
    "feature without point": (map_change(feature_start=np.array([0, 3, 3, 8, 12, 13])), "map.feature_start"),
    "feature_id short": (map_change(feature_id=lambda m: m.feature_id[:4]), "map.feature_id"),
    "feature type 99": (
        map_change(feature_type=lambda m: np.where(np.arange(5) == 2, 99, m.feature_type)),
        "map.feature_type",
    ),
    "lane width shape": (map_change(lane_width=lambda m: m.lane_width[:, :1]), "map.lane_width"),
    "speed limit shape": (map_change(speed_limit=lambda m: m.speed_limit[:3]), "map.speed_limit"),
    "exit link out of range": (map_change(exit_index=np.array([5])), "map.exit_start/exit_index"),
    "entry csr broken": (map_change(entry_start=np.array([0, 0, 2, 1, 1, 1])), "map.entry_start/entry_index"),
    "light stop point shape": (lights_change(stop_point=np.float32([[20.0, 0.0, 1.0]])), "traffic_lights.stop_point"),
    "light stop point nan": (lights_change(stop_point=np.float32([[np.nan, 0.0]])), "traffic_lights.stop_point"),
    "light states frames": (lights_change(state=np.zeros((1, 90), np.int8)), "traffic_lights.state"),
    "light lane out of range": (lights_change(lane=np.array([5])), "traffic_lights.lane"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_validate_names_the_broken_field(case):
    change, field = BROKEN[case]
    s = make_scenario()
    broken = s.replace(**change(s))
    with pytest.raises(ScenarioError) as err:
        broken.validate()
    assert str(err.value).startswith(f"{field}: "), str(err.value)


def test_values_on_invalid_frames_are_not_checked():
    """NaN / inf on frames where an agent is invalid pass; the same values on a valid frame name the field."""
    s = make_scenario()
    yaw = s.yaw.copy()
    yaw[2, 5] = np.nan  # the pedestrian is invalid before frame 20
    ok = s.replace(yaw=yaw, x=np.where(s.valid, s.x, np.inf).astype(np.float32))
    assert ok.validate() is ok
    yaw[2, 25] = np.nan
    with pytest.raises(ScenarioError, match=r"^yaw: "):
        s.replace(yaw=yaw).validate()
    x = s.x.copy()
    x[0, 3] = np.inf
    with pytest.raises(ScenarioError, match=r"^x: "):
        s.replace(x=x).validate()


def test_traffic_light_without_lane_in_map():
    s = make_scenario()
    s.replace(traffic_lights=TrafficLights(np.array([-1]), np.float32([[1, 2]]), np.zeros((1, T), np.int8))).validate()


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle(np.array([0.0, np.pi, -np.pi, 1.5 * np.pi, 15.7, -7.0])),
        [
            0.0,
            -np.pi,
            -np.pi,
            -0.5 * np.pi,
            15.7 - 4 * np.pi,
            -7.0 + 2 * np.pi,
        ],
    )
    # a difference across the +-pi seam is small, as it must be for heading changes
    np.testing.assert_allclose(wrap_angle(np.float64(-3.1) - np.float64(3.1)), 2 * np.pi - 6.2)


def test_road_map_helpers():
    m = make_map()
    assert m.n_features == 5
    np.testing.assert_array_equal(m.polyline(1), [[20, 0], [30, 0]])
    assert list(m.links("exit", 0)) == [1] and list(m.links("entry", 1)) == [0] and len(m.links("left", 0)) == 0
    assert list(m.features_of(LANE_TYPES)) == [0, 1]
    edges = m.segments(ROAD_EDGE_TYPES)
    np.testing.assert_array_equal(edges, [[[0, -2], [10, -2]], [[10, -2], [20, -3]]])
    assert edges.dtype == np.float32
    assert m.segments(np.array([MapFeatureType.ROAD_LINE_UNKNOWN], np.int16)).shape == (0, 2, 2)


def test_map_feature_type_families():
    assert MapFeatureType.LANE_BIKE_LANE.is_lane and not MapFeatureType.CROSSWALK.is_lane
    assert MapFeatureType.ROAD_LINE_SOLID_DOUBLE_YELLOW.is_road_line
    assert MapFeatureType.ROAD_EDGE_MEDIAN.is_road_edge and not MapFeatureType.STOP_SIGN.is_road_edge
