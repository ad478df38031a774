"""Maps from sources without road edges, lane links or widths (ScenarioNet's nuScenes converter writes lanes as a
centreline plus a polygon and nothing else): the importer derives them, lists every derivation, and leaves maps
that have their own alone. Scenes are hand-built (`catbench.testing`), so every expectation is worked out by hand."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from scenarionet_records import make_record

from catbench import testing as T
from catbench.cli import main
from catbench.geometry import point_segment_distance
from catbench.scenario.bank import Bank
from catbench.scenario.importer import import_scenes
from catbench.scenario.importer.derive import DERIVED_PREFIX
from catbench.scenario.importer.edges import DEFAULT_HALF_WIDTH, ROAD_MARGIN
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, MapFeatureType, Scenario

ACTIONS = [
    "width_from_lane_polygon",
    "lane_graph_from_geometry",
    "neighbours_from_geometry",
    "edges_from_lane_polygons",
]


def import_records(tmp_path, records: dict[str, dict]) -> Bank:
    src = tmp_path / "src"
    src.mkdir()
    for name, record in records.items():
        (src / name).write_bytes(pickle.dumps(record, protocol=4))
    return Bank(import_scenes(src, tmp_path / "bank", test_fraction=0.0, progress=False))


def road_scene(opposite: bool = True) -> dict:
    lanes = T.two_lane_road(opposite)
    car = T.path_track(lanes["north"], 8.0, 30.0)
    return T.lane_polygon_record(lanes, {"ego": T.path_track(lanes["east"], 8.0, 20.0), "car": car})


def lane_frame(scenario: Scenario, points: np.ndarray) -> np.ndarray:
    """Recentred points back in the lanes' own frame (`lane_polygon_record`'s default origin)."""
    return points.astype(np.float64) + scenario.offset - np.array([500.0, -200.0])


def edges_of(scenario: Scenario) -> list[np.ndarray]:
    road = scenario.road_map
    return [lane_frame(scenario, road.polyline(int(f))) for f in road.features_of(ROAD_EDGE_TYPES)]


def lanes_by_id(scenario: Scenario) -> dict[str, int]:
    road = scenario.road_map
    return {str(road.feature_id[f]): int(f) for f in road.features_of(LANE_TYPES)}


@pytest.fixture(scope="module")
def road_bank(tmp_path_factory) -> Bank:
    return import_records(tmp_path_factory.mktemp("road"), {"0.pkl": road_scene()})


def test_a_two_lane_road_of_polygons_gets_a_curb_on_each_outer_side_and_none_between(road_bank):
    (scenario,) = road_bank.scenarios()
    road = scenario.road_map
    edge_features = road.features_of(ROAD_EDGE_TYPES)
    assert all(str(road.feature_id[f]).startswith(DERIVED_PREFIX) for f in edge_features)
    assert set(road.feature_type[edge_features]) == {MapFeatureType.ROAD_EDGE_BOUNDARY}
    south, north = sorted(edges_of(scenario), key=lambda e: e[:, 1].mean())
    assert len(edges_of(scenario)) == 2
    # each runs along the polygons' outer side (ROAD_MARGIN beyond; rounded at the map's ends), the road on its
    # left: +x along y = -1.75 - m, -x along y = 5.25 + m
    inner = [(e[:, 0] > -58.0) & (e[:, 0] < 138.0) for e in (south, north)]
    assert np.abs(south[inner[0], 1] + 1.75 + ROAD_MARGIN).max() < 0.05 and np.all(np.diff(south[:, 0]) > 0)
    assert np.abs(north[inner[1], 1] - 5.25 - ROAD_MARGIN).max() < 0.05 and np.all(np.diff(north[:, 0]) < 0)
    # open at the two ends of the map (no curb across the road), nearly the road's whole 200 m otherwise
    for edge in (south, north):
        assert edge[:, 0].min() < -58.0 and edge[:, 0].max() > 138.0
        assert np.hypot(*np.diff(edge, axis=0).T).max() <= 0.5 + 1e-6  # WOMD's edge resolution
    assert len(road.edge_segments()) > 700


def test_lane_widths_are_measured_across_the_polygons(road_bank):
    (scenario,) = road_bank.scenarios()
    road = scenario.road_map
    for f in lanes_by_id(scenario).values():
        width = road.lane_width[road.feature_start[f] : road.feature_start[f + 1]]
        assert np.isfinite(width).mean() > 0.95
        assert np.allclose(width[np.isfinite(width)], T.LANE_HALF_WIDTH, atol=1e-3)


def test_every_derivation_is_listed_per_scenario_and_shown_by_info(road_bank, capsys):
    derived = road_bank.manifest["derived"]
    assert [d["action"] for d in derived] == ACTIONS
    assert all(d["scenario_id"] == "polygon-road" and d["file"] == "0.pkl" for d in derived)
    assert {d["field"] for d in derived} == {"lane_width", "entry_lanes/exit_lanes", "left_neighbor/right_neighbor",
                                             "road_edges"}  # fmt: skip
    assert "2 ROAD_EDGE_BOUNDARY edges" in derived[-1]["detail"]
    assert main(["scenarios", "info", str(road_bank.path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["derived"] == derived
    assert main(["scenarios", "info", str(road_bank.path)]) == 0
    text = capsys.readouterr().out
    assert "map derivations: 4 in 1 scenario" in text and "edges_from_lane_polygons 1" in text


def test_opposite_lanes_are_not_neighbours_and_parallel_ones_are(road_bank, tmp_path):
    (scenario,) = road_bank.scenarios()
    road = scenario.road_map
    assert all(len(road.links(k, f)) == 0 for k in road.LINKS for f in range(road.n_features))
    (same,) = import_records(tmp_path, {"0.pkl": road_scene(opposite=False)}).scenarios()
    lanes, road = lanes_by_id(same), same.road_map
    assert road.links("left", lanes["east"]).tolist() == [lanes["north"]]
    assert road.links("right", lanes["north"]).tolist() == [lanes["east"]]
    assert len(road.links("right", lanes["east"])) == 0 and len(road.links("exit", lanes["east"])) == 0
    # two curbs still, none between the lanes
    sides = sorted(float(e[:, 1].mean()) for e in edges_of(same))
    assert np.allclose(sides, [-1.75 - ROAD_MARGIN, 5.25 + ROAD_MARGIN], atol=0.05)


@pytest.fixture(scope="module")
def junction(tmp_path_factory) -> Scenario:
    lanes = T.t_junction_lanes()
    path = np.concatenate([lanes["n_in"][-40:], lanes["n_right"][1:], lanes["e_out"][1:]])
    tracks = {"ego": T.path_track(path, 6.0), "car": T.path_track(lanes["w_in"], 6.0)}
    record = T.lane_polygon_record(lanes, tracks, scene_id="t-junction")
    (scenario,) = import_records(tmp_path_factory.mktemp("t"), {"0.pkl": record}).scenarios()
    return scenario


def test_a_t_junctions_lanes_get_their_links(junction):
    lanes, road = lanes_by_id(junction), junction.road_map
    name = {f: lane for lane, f in lanes.items()}
    exits = {lane: sorted(name[int(e)] for e in road.links("exit", f)) for lane, f in lanes.items()}
    assert {k: v for k, v in exits.items() if v} == {k: sorted(v) for k, v in T.T_JUNCTION_EXITS.items()}
    for lane, f in lanes.items():
        entries = sorted(name[int(e)] for e in road.links("entry", f))
        assert entries == sorted(k for k, v in T.T_JUNCTION_EXITS.items() if lane in v)


def test_a_t_junctions_curbs_follow_the_roads_sides_and_leave_every_lane_on_the_road(junction):
    edges = edges_of(junction)
    assert len(edges) == 3  # the main road's north side; the two corners where the side road joins
    road = junction.road_map
    centre = np.concatenate([lane_frame(junction, road.polyline(f)) for f in lanes_by_id(junction).values()])
    segments = np.concatenate([np.stack([e[:-1], e[1:]], axis=1) for e in edges])
    distance = np.min(point_segment_distance(centre[:, None], segments[None, :, 0], segments[None, :, 1])[0], axis=1)
    assert distance.min() > T.LANE_HALF_WIDTH + ROAD_MARGIN - 0.15  # no curb cuts a lane, also not in the junction


def test_a_map_with_its_own_edges_links_and_widths_is_left_alone(tmp_path):
    bank = import_records(tmp_path, {"0.pkl": make_record()})
    assert bank.manifest["derived"] == [] and bank.info()["derived"] == []
    (scenario,) = bank.scenarios()
    assert not any(str(i).startswith(DERIVED_PREFIX) for i in scenario.road_map.feature_id)


def test_lanes_without_a_usable_polygon_are_buffered_by_the_default_half_width(tmp_path):
    record = road_scene()
    record["map_features"]["east"]["polygon"] = "not an outline"  # unusable: ignored, the lane is kept
    del record["map_features"]["north"]["polygon"]
    bank = import_records(tmp_path, {"0.pkl": record})
    (scenario,) = bank.scenarios()
    assert [d["action"] for d in bank.manifest["derived"]] == ACTIONS[1:3] + ["edges_from_lane_centrelines"]
    sides = sorted(float(np.median(e[:, 1])) for e in edges_of(scenario))
    assert np.allclose(sides, [-DEFAULT_HALF_WIDTH - ROAD_MARGIN, 3.5 + DEFAULT_HALF_WIDTH + ROAD_MARGIN], atol=0.05)
