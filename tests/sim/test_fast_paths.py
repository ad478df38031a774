"""The simulator's fast paths give what the plain computations give, on hand-built scenes.

- one collision pass over a model with one slot per substep = one pass per substep on a one-slot model (every
  event, the contacts the renderer reads, bit for bit);
- the bicycle's substeps in one call = `advance` called once per substep;
- the lidar and the edge sensor = ray-by-ray and segment-by-segment loops in plain Python.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from catbench.scenario.types import AgentType
from catbench.sim.compiler import GEOM_EGO, GEOM_OTHER, GROUP_SLOT, CompilerConfig
from catbench.sim.dynamics import BicycleConfig, advance_substeps
from catbench.sim.lidar import EdgeSensor, Lidar
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import SimConfig, Simulation
from catbench.testing import constant_track, handmade_scenario

SDC = constant_track(0.0, 0.0, 0.0, 10.0)


def _scenes():
    """Head-on pair, two cars side by side meeting the ego in the same substep, a pedestrian, a car born on top of
    the ego, and curbs close enough to touch."""
    pair = [constant_track(60.0, 0.8, math.pi, 8.0), constant_track(60.0, -0.8, math.pi, 8.0)]
    ped = constant_track(50.0, -6.0, math.pi / 2, 1.2)
    born = np.zeros((91, 3))
    born[:, 0] = SDC[30, 0] + 2.0 + np.clip(np.arange(91) * 0.1 - 3.0, 0.0, 1.0) * 20.0
    edges = [np.array([[-50.0, 3.2], [200.0, 3.2]]), np.array([[-50.0, -3.2], [200.0, -3.2]])]
    yield handmade_scenario([SDC, constant_track(80.0, 0.0, math.pi, 10.0)])
    yield handmade_scenario([SDC, *pair], sizes=[(4.5, 2.0), (4.5, 1.6), (4.5, 1.6)])
    yield handmade_scenario([SDC, constant_track(0.0, 60.0, 0.0, 0.0), ped], sizes=[(4.5, 2.0), (4.5, 2.0), (0.6, 0.6)],
                            types=[AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN])  # fmt: skip
    yield handmade_scenario([SDC, constant_track(0.0, 60.0, 0.0, 0.0), born],
                            valid=[np.ones(91, bool), np.ones(91, bool), np.arange(91) >= 30])  # fmt: skip
    yield handmade_scenario([SDC, constant_track(30.0, 0.0, 0.0, 2.0)], edges=edges)


def _episode(sim: Simulation, scenario, ego_control: str, steer: float) -> list:
    """Every step's events and ego state, then the spawn overlaps and the last pass's visible contacts."""
    rng = np.random.default_rng(0)
    sim.reset(scenario, ego_control=ego_control)
    out = [sim.spawn_overlaps, sim.collide(0, sim.ego.x, sim.ego.y, sim.ego.yaw)]
    for _ in range(90):  # the throttle varies
        events = sim.step(steer, float(rng.uniform(-0.5, 1.0)))
        ego = sim.ego
        out.append((events, ego.x, ego.y, ego.yaw, ego.speed, ego.steer, ego.yaw_rate, sim.projection))
    out.append(sim.spawn_overlaps)
    data, geom_agent = sim.data, sim.scene.geom_agent
    visible = [(int(geom_agent[c.geom[0]]), int(geom_agent[c.geom[1]]), float(c.dist)) for c in data.contact]
    out.append([c for c in visible if GEOM_EGO in c[:2]])
    return out


@pytest.mark.parametrize("variant", ["free", "mocap_pairs"])
@pytest.mark.parametrize("ego_control", ["policy", "replay"])
def test_one_pass_over_slots_is_one_pass_per_substep(variant, ego_control):
    slotted = Simulation(SimConfig(compiler=CompilerConfig(ego_variant=variant)), SceneCache())
    one = Simulation(SimConfig(compiler=CompilerConfig(ego_variant=variant, batch_substeps=False)), SceneCache())
    crashes, curbs, spawns = set(), 0, 0
    for i, scenario in enumerate(_scenes()):
        steer = 0.02 if i == 4 else 0.0  # drifting into the curbs of the last scene
        a, b = _episode(slotted, scenario, ego_control, steer), _episode(one, scenario, ego_control, steer)
        assert slotted.scene.slots == 5 and one.scene.slots == 1
        assert a == b
        crashes |= {(i, step[0].crashed) for step in a[2:-2] if step[0].crashed}
        curbs += sum(step[0].curb for step in a[2:-2])
        spawns += a[-2]
    # The scenes crash (two cars in one substep too), touch the curbs and have a spawn overlap.
    assert (1, (1, 2)) in crashes and {i for i, _ in crashes} >= {0, 1, 2} and spawns > 0
    assert curbs > 0 or ego_control == "replay"


def test_hidden_slots_are_left_to_the_simulator():
    sim = Simulation(cache=SceneCache())
    sim.reset(next(_scenes()))
    scene, model = sim.scene, sim.model
    hidden = (scene.geom_slot >= 0) & (scene.geom_slot < scene.slots - 1)
    assert hidden.sum() == (scene.slots - 1) * (len(scene.agents) + 1)
    assert np.all(model.geom_group[hidden] == GROUP_SLOT) and np.all(scene.geom_agent[hidden] == GEOM_OTHER)
    assert (scene.geom_agent == GEOM_EGO).sum() == 1 and scene.geom_agent[scene.ego_geom] == GEOM_EGO


def test_substeps_in_one_call_are_single_substeps_repeated():
    cfg = BicycleConfig()
    for steer, accel, speed in [(0.3, 2.0, 5.0), (-0.6, -8.0, 1.0), (0.0, 3.5, 34.9), (1e-12, 0.0, 0.0)]:
        state = (1.5, -2.0, 3.1, speed)
        expected = []
        for _ in range(5):
            (x,), (y,), (yaw,), v, rate = advance_substeps(*state, steer, accel, 2.8, 0.02, cfg, 1)
            state = (x, y, yaw, v)
            expected.append((x, y, yaw))
        xs, ys, yaws, v1, rate1 = advance_substeps(1.5, -2.0, 3.1, speed, steer, accel, 2.8, 0.02, cfg, 5)
        assert list(zip(xs, ys, yaws, strict=True)) == expected and (v1, rate1) == (v, rate)


def _ray_box(ox, oy, dx, dy, bx, by, byaw, hl, hw) -> float:
    """Distance along the unit ray to a box (0 inside, inf on a miss), slab by slab in the box frame."""
    c, s = math.cos(byaw), math.sin(byaw)
    px, py = c * (ox - bx) + s * (oy - by), -s * (ox - bx) + c * (oy - by)
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    lo, hi = 0.0, math.inf
    for p, q, h in ((px, qx, hl), (py, qy, hw)):
        if abs(q) < 1e-300:
            if abs(p) > h:
                return math.inf
            continue
        t0, t1 = sorted(((-h - p) / q, (h - p) / q))
        lo, hi = max(lo, t0), min(hi, t1)
    return lo if lo <= hi else math.inf


def test_lidar_is_the_ray_by_ray_distance():
    rng = np.random.default_rng(1)
    lidar = Lidar(72, 50.0)
    for _ in range(20):
        n = int(rng.integers(1, 12))
        bx, by = rng.uniform(-40, 40, n), rng.uniform(-40, 40, n)
        byaw, half = rng.uniform(-math.pi, math.pi, n), rng.uniform(0.3, 3.0, (n, 2))
        ox, oy, yaw = float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi))
        scan = lidar.scan(ox, oy, yaw, bx, by, byaw.astype(np.float32), half)
        for j, angle in enumerate(np.arange(72) * (2 * math.pi / 72)):
            d = (math.cos(yaw + angle), math.sin(yaw + angle))
            hit = min(_ray_box(ox, oy, *d, bx[i], by[i], float(np.float32(byaw[i])), *half[i]) for i in range(n))
            assert scan[j] == pytest.approx(min(hit, 50.0), abs=1e-6)


def test_edge_sensor_is_the_segment_by_segment_distance():
    rng = np.random.default_rng(2)
    segments = rng.uniform(-15, 15, (40, 2, 2))
    segments[0, 1] = segments[0, 0]  # a degenerate segment
    sensor = EdgeSensor(segments, 10.0)
    for _ in range(50):
        x, y, yaw = (float(v) for v in rng.uniform(-10, 10, 3))
        best = {True: 10.0, False: 10.0}
        for a, b in segments.astype(np.float64):
            d = b - a
            t = min(max(-((a[0] - x) * d[0] + (a[1] - y) * d[1]) / max(d @ d, 1e-300), 0.0), 1.0) if d @ d else 0.0
            w = a + t * d - (x, y)
            lateral = w[1] * math.cos(yaw) - w[0] * math.sin(yaw)
            best[lateral > 0] = min(best[lateral > 0], math.hypot(*w))
        assert sensor.distances(x, y, yaw) == pytest.approx((best[True], best[False]), abs=1e-12)
