"""Lane routing of the prior's modes, on hand-made maps with hand-worked routes and costs."""

from __future__ import annotations

import numpy as np
import pytest
from prior_scenes import two_car_scene

from catbench.prior.features import to_scene
from catbench.prior.predictor import Request, load_default_prior
from catbench.prior.routing import (
    EdgeClearance,
    LaneGraph,
    RoutingConfig,
    arc_profile,
    route_modes,
    shortest_routes,
    walk,
)
from catbench.scenario.types import MapFeatureType, RoadMap
from catbench.testing import road_map

LANE = MapFeatureType.LANE_SURFACE_STREET
EDGE = MapFeatureType.ROAD_EDGE_BOUNDARY


def corner_map() -> RoadMap:
    """Lane 0 east along y = 0 from x = 0 to 50, then lane 1 (its exit) north along x = 50 to y = 60; the corner's
    inner kerb runs 3 m inside both: along y = 3 from x = 0 to 47, then along x = 47 up to y = 60."""
    east = np.array([[0.0, 0.0], [25.0, 0.0], [50.0, 0.0]])
    north = np.array([[50.0, 0.0], [50.0, 30.0], [50.0, 60.0]])
    kerb = np.array([[47.0, 60.0], [47.0, 3.0], [0.0, 3.0]])  # road on its left: south and east of it
    return road_map([(LANE, east), (LANE, north), (EDGE, kerb)], exits={0: [1]})


def diagonal_mode(end: np.ndarray, frames: int = 80) -> np.ndarray:
    """[frames, 2] constant-speed straight positions from (0, 0) to `end` (frame 1 to `frames`)."""
    return np.linspace(0.0, 1.0, frames + 1)[1:, None] * np.asarray(end, np.float64)[None]


def test_a_corner_cutting_mode_is_laid_along_the_lanes_with_its_timing():
    rm = corner_map()
    graph, edges = LaneGraph.build(rm), EdgeClearance(rm.segments(np.array([EDGE.value])), 0.5)
    cut = diagonal_mode([50.0, 40.0])  # y = 0.8 x: across the kerb at (3.75, 3)
    clear = diagonal_mode([40.0, 0.0])  # stays on lane 0, 3 m from the kerb: never within 1 + 0.3 m
    out, routed = route_modes(graph, edges, np.zeros(2), 0.0, np.stack([cut, clear]), 2.0, RoutingConfig())
    assert routed.tolist() == [True, False]
    np.testing.assert_array_equal(out[1], clear)
    # The routed path is (0, 0) -> (50, 0) -> (50, 40): 90 m, walked with the mode's own profile scaled by 90 / |cut|.
    travel = np.hypot(50.0, 40.0)
    s = np.arange(1, 81) / 80 * travel * (90.0 / travel)
    expected = np.where(s[:, None] <= 50.0, np.stack([s, 0 * s], -1), np.stack([0 * s + 50.0, s - 50.0], -1))
    np.testing.assert_allclose(out[0], expected, atol=1e-9)
    np.testing.assert_allclose(out[0][-1], [50.0, 40.0], atol=1e-9)  # the mode's own end point


def test_no_route_or_a_route_too_long_keeps_the_network_mode():
    rm = corner_map()
    graph, edges = LaneGraph.build(rm), EdgeClearance(rm.segments(np.array([EDGE.value])), 0.5)
    across = diagonal_mode([20.0, 40.0])  # over the kerb to a point no lane passes near (30 m from lane 1)
    out, routed = route_modes(graph, edges, np.zeros(2), 0.0, across[None], 2.0, RoutingConfig())
    assert not routed[0]
    np.testing.assert_array_equal(out[0], across)
    # Facing west, the car matches no lane (lanes must point within match_angle of its heading): nothing is routed.
    cut = diagonal_mode([50.0, 40.0])
    out, routed = route_modes(graph, edges, np.zeros(2), np.pi, cut[None], 2.0, RoutingConfig())
    assert not routed[0]


def test_lane_change_cost_by_hand():
    """Lane 0 along y = 0 (x 0..100), its neighbour lane 1 along y = 3.5. From (0, 0): join 4 m (the minimum), so
    arc 0 of lane 0 costs 4 + 0 - 4 = 0; the change starts halfway through what is driven of lane 0, at
    s = (4 + 100) / 2 = 52, and lands 6 x 3.5 = 21 m further on lane 1 (cost 52 + 21 + 3 x 3.5 = 83.5), so arc 0
    of lane 1 costs 83.5 - 73 = 10.5."""
    xs = np.linspace(0.0, 100.0, 5)
    rm = road_map([(LANE, np.stack([xs, 0 * xs], -1)), (LANE, np.stack([xs, 0 * xs + 3.5], -1))], neighbours={0: [1]})
    graph, cfg = LaneGraph.build(rm), RoutingConfig()
    routes = shortest_routes(graph, graph.match(np.zeros(2), 0.0, 1.0, cfg.match_angle), cfg, 500.0)
    assert routes.base[0] == pytest.approx(0.0) and routes.entry[0] == pytest.approx(4.0)
    assert routes.base[1] == pytest.approx(10.5) and routes.entry[1] == pytest.approx(73.0)
    assert routes.prev[1] == 0 and routes.switch[1] == pytest.approx(52.0)


def test_walk_and_arc_profile():
    path = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]])  # a repeated point is skipped
    expected = [[0, 0], [1.5, 2], [3, 4], [3, 7], [3, 10]]
    np.testing.assert_allclose(walk(path, np.array([0.0, 2.5, 5.0, 8.0, 99.0])), expected)
    np.testing.assert_allclose(arc_profile(np.zeros(2), np.array([[3.0, 4.0], [3.0, 10.0]])), [5.0, 11.0])


def test_routed_forecasts_keep_the_mixture_consistent():
    """Whatever routing changes, a forecast's trajectories are its Laplace locations, so the density is centred on
    the modes that are played."""
    s = two_car_scene()
    for f in load_default_prior().forecast_batch([Request(s, 0), Request(s, 1)]):
        np.testing.assert_allclose(f.trajectories[..., :2], to_scene(f.mean_local, f.origin, f.heading), atol=1e-9)
