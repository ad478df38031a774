"""Hand-built scenes for the agent tests: `catbench.testing` scenarios, optionally with mapped lanes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from catbench.scenario.types import MapFeatureType, Scenario
from catbench.testing import constant_track, handmade_scenario, with_features

EDGES = [np.array([[-50.0, 4.0], [400.0, 4.0]]), np.array([[-50.0, -4.0], [400.0, -4.0]])]
"""A straight road 8 m wide along the x axis."""

FAR_AWAY = constant_track(500.0, 500.0, 0.0, 0.0)
"""A parked car out of everyone's way (a scenario needs an adversary)."""


def with_lanes(scenario: Scenario, lanes: Sequence[tuple[np.ndarray, float]]) -> Scenario:
    """`scenario` with lane centrelines `(points [K, 2], speed limit m/s or NaN)` added to its map."""
    features = [(MapFeatureType.LANE_SURFACE_STREET, p) for p, _ in lanes]
    road_map = with_features(scenario.road_map, features, [v for _, v in lanes])
    return scenario.replace(road_map=road_map).validate()


def circle_track(radius: float, speed: float, n_frames: int = 91) -> np.ndarray:
    """[T, 3] a box driving counter-clockwise on a circle of `radius` about (0, radius), from the origin along +x."""
    t = np.arange(n_frames) * 0.1
    phi = speed * t / radius
    return np.stack([radius * np.sin(phi), radius - radius * np.cos(phi), phi], axis=1)


def straight_scene(stopped_at: float | None = 60.0, speed: float = 10.0, scenario_id: str = "straight") -> Scenario:
    """The SDC logged at `speed` along +x on the straight road; a car stopped in its lane at x = `stopped_at`."""
    other = FAR_AWAY if stopped_at is None else constant_track(stopped_at, 0.0, 0.0, 0.0)
    return handmade_scenario([constant_track(0.0, 0.0, 0.0, speed), other], edges=EDGES, scenario_id=scenario_id)


def circle_scene(radius: float = 30.0, speed: float = 8.0) -> Scenario:
    return handmade_scenario([circle_track(radius, speed), FAR_AWAY], scenario_id="circle")
