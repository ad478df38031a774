"""Hand-made scenes for the prior's tests: a straight two-lane road along +x with road edges, and chosen agents."""

from __future__ import annotations

import numpy as np

from catbench import testing
from catbench.constants import CURRENT_INDEX, DT, N_FRAMES
from catbench.scenario.types import MapFeatureType, RoadMap, Scenario

ROAD_HALF_WIDTH = 4.0
"""Edges at y = +-4 m; lanes centred at y = -2 (eastbound, +x) and y = +2 (westbound, -x)."""


def road_map(x0: float = -150.0, x1: float = 250.0, spacing: float = 0.5) -> RoadMap:
    xs = np.arange(x0, x1 + 1e-6, spacing, dtype=np.float64)
    east = np.stack([xs, np.full_like(xs, -2.0)], -1)
    west = np.stack([xs[::-1], np.full_like(xs, 2.0)], -1)
    # Road on the left of each edge's direction (the WOMD convention): south edge eastwards, north edge westwards.
    south = np.stack([xs, np.full_like(xs, -ROAD_HALF_WIDTH)], -1)
    north = np.stack([xs[::-1], np.full_like(xs, ROAD_HALF_WIDTH)], -1)
    lane, edge = MapFeatureType.LANE_SURFACE_STREET, MapFeatureType.ROAD_EDGE_BOUNDARY
    return testing.road_map(
        [(lane, east), (lane, west), (edge, south), (edge, north)],
        half_width=[2.0, 2.0, np.nan, np.nan],
        speed_limit=[15.0, 15.0, np.nan, np.nan],
    )


def scene(
    starts: list[tuple[float, float, float, float]],
    yaw_rates: list[float] | None = None,
    valid: np.ndarray | None = None,
    scenario_id: str = "hand",
) -> Scenario:
    """Agents moving at constant speed and yaw rate; `starts` holds (x, y, yaw, speed) at frame 10 per agent.

    Agent 0 is the SDC, agent 1 the adversary. All agents are 4.5 x 2 m vehicles, valid everywhere unless `valid`.
    """
    n = len(starts)
    rates = yaw_rates or [0.0] * n
    t = (np.arange(N_FRAMES) - CURRENT_INDEX) * DT
    x, y, yaw, vx, vy = (np.zeros((n, N_FRAMES), np.float32) for _ in range(5))
    for i, ((x0, y0, h0, v), w) in enumerate(zip(starts, rates, strict=True)):
        h = h0 + w * t
        if abs(w) < 1e-9:
            px, py = x0 + v * t * np.cos(h0), y0 + v * t * np.sin(h0)
        else:
            px = x0 + v / w * (np.sin(h) - np.sin(h0))
            py = y0 - v / w * (np.cos(h) - np.cos(h0))
        x[i], y[i] = px, py
        yaw[i] = (h + np.pi) % (2 * np.pi) - np.pi
        vx[i], vy[i] = v * np.cos(h), v * np.sin(h)
    ok = np.ones((n, N_FRAMES), bool) if valid is None else valid
    return Scenario(
        scenario_id=scenario_id,
        source_scene_id=scenario_id,
        source="synthetic:test",
        dt=DT,
        current_index=CURRENT_INDEX,
        offset=np.zeros(2, np.float64),
        x=x,
        y=y,
        yaw=yaw,
        vx=vx,
        vy=vy,
        valid=ok,
        length=np.full(n, 4.5, np.float32),
        width=np.full(n, 2.0, np.float32),
        height=np.full(n, 1.5, np.float32),
        agent_type=np.zeros(n, np.int8),
        track_id=np.array([f"a{i}" for i in range(n)]),
        sdc=0,
        adversary=1,
        adversary_rule="objects_of_interest",
        road_map=road_map(),
        traffic_lights=testing.no_lights(),
    ).validate()


def two_car_scene() -> Scenario:
    """The SDC eastbound at 10 m/s at the origin; the adversary westbound at 8 m/s, 60 m ahead; a parked car."""
    return scene([(0.0, -2.0, 0.0, 10.0), (60.0, 2.0, np.pi, 8.0), (20.0, -2.0, 0.0, 0.0)])
