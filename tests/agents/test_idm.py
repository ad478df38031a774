"""The IDM agent: its acceleration law and pure-pursuit steering against hand-computed values, the speed-limit
lookup, and closed-loop behaviour on hand-built roads (a straight lane with a stopped car, a circle)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agent_scenes import circle_scene, straight_scene, with_lanes

from catbench.agents import get_agent
from catbench.agents.idm import IDMAgent, IDMConfig, idm_acceleration, pure_pursuit_steer, route_speed_limits, to_action
from catbench.env import CATDriveEnv
from catbench.scenario.bank import Bank, write_bank
from catbench.sim.dynamics import BicycleConfig
from catbench.sim.route import build_route

CFG = IDMConfig()


def test_metadrive_constants():
    # MetaDrive IDMPolicy: DISTANCE_WANTED 10, TIME_WANTED 1.5, DELTA 10, ACC_FACTOR 1, DEACC_FACTOR -5;
    # NORMAL_SPEED 30 km/h (IDMPolicy, the cap) and 40 km/h (TrajectoryIDMPolicy, where no limit is mapped).
    assert (CFG.desired_gap, CFG.time_headway, CFG.delta, CFG.max_accel, CFG.comfort_decel) == (10, 1.5, 10, 1, 5)
    assert CFG.default_speed == pytest.approx(40 / 3.6) and CFG.speed_cap == pytest.approx(30 / 3.6)
    assert CFG.corridor_margin == 0.5


def test_idm_free_road():
    assert idm_acceleration(5.0, 10.0) == pytest.approx(1.0 - 0.5**10)
    assert idm_acceleration(10.0, 10.0) == pytest.approx(0.0)
    assert idm_acceleration(0.0, 10.0) == pytest.approx(1.0)
    assert idm_acceleration(12.0, 10.0) == pytest.approx(1.0 - 1.2**10)  # far above v0: brakes hard
    assert idm_acceleration(0.0, 0.0) == 0.0 and idm_acceleration(1.0, 0.0) == -math.inf  # hold still
    assert idm_acceleration(5.0, 10.0, config=IDMConfig(max_accel=2.0)) == pytest.approx(2.0 * (1.0 - 0.5**10))


def test_idm_at_the_desired_gap():
    # v = 10 behind a leader at the same speed: s* = s0 + v T = 10 + 15 = 25 m. At that gap the interaction
    # term is exactly 1 and the acceleration is the free term minus 1.
    free = 1.0 - (10.0 / 20.0) ** 10
    assert idm_acceleration(10.0, 20.0, gap=25.0, closing_speed=0.0) == pytest.approx(free - 1.0)
    # Standing at the jam distance from a stopped car: equilibrium.
    assert idm_acceleration(0.0, 10.0, gap=10.0) == pytest.approx(0.0)
    assert idm_acceleration(0.0, 10.0, gap=20.0) == pytest.approx(1.0 - 0.25)


def test_idm_closing_in():
    # v = 10, leader at 5 m/s (closing at 5), gap 30: s* = 10 + 15 + 10 * 5 / (2 sqrt(1 * 5)).
    s_star = 25.0 + 50.0 / (2.0 * math.sqrt(5.0))
    expected = 1.0 - 0.5**10 - (s_star / 30.0) ** 2
    assert idm_acceleration(10.0, 20.0, gap=30.0, closing_speed=5.0) == pytest.approx(expected)
    assert expected < -0.45
    # A much faster leader never adds braking beyond the jam distance (Treiber's max(0, .)).
    assert idm_acceleration(10.0, 20.0, gap=40.0, closing_speed=-20.0) == pytest.approx(1.0 - 0.5**10 - 0.25**2)


def test_to_action_scaling():
    dyn = BicycleConfig()
    np.testing.assert_allclose(to_action(math.radians(20), 1.75, dyn), [0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(to_action(-math.radians(40), -4.0, dyn), [-1.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(to_action(1.0, -100.0, dyn), [1.0, -1.0])
    assert to_action(0.0, 0.0, dyn).dtype == np.float32


def test_pure_pursuit_straight():
    assert pure_pursuit_steer(0.0, 0.0, 0.0, 8.0, 0.0, 2.8) == pytest.approx(0.0)
    # 0.5 m left of the line, heading along it, target 8 m ahead on it: curvature 2 * (-0.5) / (8^2 + 0.5^2).
    k = 2.0 * -0.5 / (64.0 + 0.25)
    assert pure_pursuit_steer(0.0, 0.5, 0.0, 8.0, 0.0, 2.8) == pytest.approx(math.atan(2.8 * k))
    # Rotating the whole picture changes nothing.
    c, s = math.cos(1.0), math.sin(1.0)
    rot = pure_pursuit_steer(-0.5 * s, 0.5 * c, 1.0, 8.0 * c, 8.0 * s, 2.8)
    assert rot == pytest.approx(math.atan(2.8 * k))


@pytest.mark.parametrize("radius, lookahead", [(10.0, 4.0), (30.0, 8.0), (-50.0, 15.0)])
def test_pure_pursuit_on_a_circle(radius, lookahead):
    # Rear axle on a circle of radius |R| (left turn for R > 0), heading tangent; the target lies on the circle
    # `lookahead` further along: the pursuit arc is the circle itself, steer = atan(L / R).
    wheelbase = 2.8
    phi = lookahead / radius
    tx, ty = radius * math.sin(phi), radius * (1.0 - math.cos(phi))
    assert pure_pursuit_steer(0.0, 0.0, 0.0, tx, ty, wheelbase) == pytest.approx(math.atan(wheelbase / radius))


def test_route_speed_limits_follow_the_lane_under_the_route():
    scene = straight_scene(stopped_at=None)
    xs = np.arange(-50.0, 45.0, 5.0)  # up to x = 40; sparse lane polylines are resampled
    lanes = [
        (np.stack([xs, np.zeros_like(xs)], axis=1), 5.0),
        (np.array([[40.0, 0.0], [400.0, 0.0]]), 15.0),
        (np.array([[400.0, 0.3], [-50.0, 0.3]]), 25.0),  # the opposite direction: ignored
        (np.array([[-50.0, 3.5], [400.0, 3.5]]), float("nan")),
    ]
    scene = with_lanes(scene, lanes)
    route = build_route(scene)
    limits = route_speed_limits(scene.road_map, route, IDMConfig())
    x = route.points[:, 0]
    assert np.all(limits[x < 39.0] == pytest.approx(5.0)) and np.all(limits[x > 41.0] == pytest.approx(15.0))
    # No lane near: the default.
    far = with_lanes(straight_scene(stopped_at=None), [(np.array([[-50.0, 30.0], [400.0, 30.0]]), 5.0)])
    assert np.all(route_speed_limits(far.road_map, build_route(far), CFG) == pytest.approx(CFG.default_speed))


def _bank(tmp_path, scenes) -> Bank:
    return Bank(write_bank(((s, "test", "handmade") for s in scenes), tmp_path / "bank", source="handmade"))


def _drive(env, agent, scenario_id):
    obs, info = env.reset(seed=0, options={"scenario_id": scenario_id})
    agent.reset(env)
    decisions, lateral = [], []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, env))
        decisions.append(agent.decision)
        lateral.append(env.sim.projection.lateral)
        done = terminated or truncated
    return info, decisions, np.array(lateral)


def test_idm_stops_behind_a_stopped_car(tmp_path):
    scene = straight_scene(stopped_at=60.0)
    env = CATDriveEnv(_bank(tmp_path, [scene]), split="test")
    agent = get_agent("idm")
    info, decisions, lateral = _drive(env, agent, "straight")
    assert not (info["crash_vehicle"] or info["out_of_road"]) and info["frame"] == 90
    assert np.max(np.abs(lateral)) < 0.05  # a straight lane is followed exactly
    last = decisions[-1]
    assert last.leader == 1 and env.sim.ego.speed < 0.3
    # It comes to rest near the jam distance s0 = 10 m, bumper to bumper (a little inside it: with b = 5 m/s^2
    # the dynamic gap term is small, so the IDM approaches late and brakes hard).
    gap = 60.0 - 2.25 - (env.sim.ego.x + 2.25)
    assert gap == pytest.approx(last.gap, abs=0.1) and 5.0 < gap < 10.5
    # The first step sees the car 60 m ahead (centre distance > look distance + half lengths: free road first).
    assert decisions[0].leader == -1 and decisions[0].desired_speed == pytest.approx(CFG.speed_cap)


def test_idm_free_road_reaches_the_capped_speed_limit(tmp_path):
    lane = np.stack([np.arange(-50.0, 400.0, 0.5), np.zeros(900)], axis=1)
    scene = with_lanes(straight_scene(stopped_at=None, speed=5.0), [(lane, 20.0)])
    env = CATDriveEnv(_bank(tmp_path, [scene]), split="test")
    agent = IDMAgent(IDMConfig(speed_cap=math.inf))
    info, decisions, _ = _drive(env, agent, "straight")
    assert all(d.desired_speed == pytest.approx(20.0) and d.leader == -1 for d in decisions)
    # Free road from 5 m/s: a = 1 - (v / 20)^10, close to 1 m/s^2 until near 20 m/s.
    assert env.sim.speeds[10] == pytest.approx(6.0, abs=0.01)
    assert not info["out_of_road"] and not info["crash_vehicle"]


def test_pure_pursuit_holds_a_circular_route(tmp_path):
    radius, speed = 30.0, 8.0
    scene = circle_scene(radius, speed)
    env = CATDriveEnv(_bank(tmp_path, [scene]), split="test", config={"terminate_on_arrival": False})
    agent = IDMAgent(IDMConfig(speed_cap=speed, default_speed=speed))
    info, decisions, lateral = _drive(env, agent, "circle")
    wheelbase = env.sim.wheelbase
    steady = np.array([d.steer for d in decisions[30:70]])
    # The rear axle runs on the route circle: steer = atan(L / R); the box centre then sits L^2 / (8 R) outside.
    np.testing.assert_allclose(steady, math.atan(wheelbase / radius), rtol=0.02)
    assert np.max(np.abs(lateral[30:70])) < 0.1
    assert not info["out_of_road"]
