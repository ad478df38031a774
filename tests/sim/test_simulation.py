"""The simulator on hand-built scenes whose crash frames follow from hand computation."""

import math

import numpy as np
import pytest

from catbench.geometry import boxes_overlap, make_boxes
from catbench.scenario.types import AgentType
from catbench.sim.compiler import CompilerConfig
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import AgentTracks, SimConfig, Simulation, interpolate_tracks
from catbench.testing import constant_track, handmade_scenario

SDC = constant_track(0.0, 0.0, 0.0, 10.0)  # east at 10 m/s
PARKED = constant_track(0.0, 60.0, 0.0, 0.0)  # out of the way


def run(sim, action=(0.0, 0.0), frames=90):
    """Step until the first crash or curb contact; (frame of the event or None, the events)."""
    for _ in range(frames):
        events = sim.step(*action)
        if events.crashed or events.curb:
            return sim.frame, events
    return None, None


def head_on():
    # Oncoming car from x = 80 m at 10 m/s: the 4.5 m boxes first penetrate when 80 - 20 t < 4.5, i.e. after
    # t = 3.775 s, first seen at substep 189 (t = 3.78 s), inside the decision step that ends at frame 38.
    return handmade_scenario([SDC, constant_track(80.0, 0.0, math.pi, 10.0)], sizes=[(4.5, 2.0), (4.5, 2.0)])


@pytest.mark.parametrize("ego_control", ["replay", "policy"])
@pytest.mark.parametrize("variant", ["free", "mocap_pairs"])
def test_head_on_crash(ego_control, variant):
    sim = Simulation(SimConfig(compiler=CompilerConfig(ego_variant=variant)), SceneCache())
    sim.reset(head_on(), ego_control=ego_control)
    frame, events = run(sim)
    assert frame == 38 and events.crashed == (1,)
    assert sim.is_vehicle(1)
    assert sim.spawn_overlaps == 0


def test_crash_frame_matches_the_separating_axis_check():
    scenario = head_on()
    boxes = make_boxes(scenario.x, scenario.y, scenario.yaw, scenario.length[:, None], scenario.width[:, None])
    first = int(np.flatnonzero(boxes_overlap(boxes[0], boxes[1]))[0])
    assert first == 38


def test_vru_crash_is_a_vru():
    # A pedestrian walks north at 1.2 m/s from (50, -6): it reaches the SDC's lane when the SDC does.
    ped = constant_track(50.0, -6.0, math.pi / 2, 1.2)
    scenario = handmade_scenario([SDC, PARKED, ped], sizes=[(4.5, 2.0), (4.5, 2.0), (0.6, 0.6)],
                                 types=[AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN])  # fmt: skip
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    frame, events = run(sim)
    assert events.crashed == (2,) and not sim.is_vehicle(2)
    assert 45 <= frame <= 50


def test_curb_contact():
    # Curbs 4 m either side of the lane centre; steering left puts the 2 m wide car into the left curb.
    edges = [np.array([[-50.0, 4.0], [200.0, 4.0]]), np.array([[-50.0, -4.0], [200.0, -4.0]])]
    scenario = handmade_scenario([SDC, PARKED], edges=edges)
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario)
    assert sim.scene.stats["curbs"] == 2
    assert run(sim, action=(0.0, 0.0))[0] is None  # straight ahead: never touches them
    sim.reset(scenario)
    frame, events = run(sim, action=(0.2, 0.0))
    assert events.curb and not events.crashed
    # The box's left front corner is at y > 3.95 (curb face at 4 - 0.05) when the contact is reported.
    corner_y = sim.ego.y + 2.25 * math.sin(sim.ego.yaw) + 1.0 * math.cos(sim.ego.yaw)
    assert corner_y > 3.95 and sim.side_distances()[0] < 4.0


def test_invalid_agents_never_collide():
    # An agent whose invalid frames put it on the SDC's path, and one that jumps across the path while invalid:
    # interpolating across the gap would sweep it through the SDC at frame ~40.
    ghost = constant_track(40.0, 0.0, 0.0, 0.0)
    jumper = np.concatenate([constant_track(40.0, -10.0, 0.0, 0.0)[:35], constant_track(40.0, 10.0, 0.0, 0.0)[35:]])
    valid_ghost = (np.arange(91) < 10) | (np.arange(91) > 60)
    valid_jumper = (np.arange(91) <= 33) | (np.arange(91) >= 46)
    scenario = handmade_scenario(
        [SDC, PARKED, ghost, jumper], valid=[np.ones(91, bool), np.ones(91, bool), valid_ghost, valid_jumper]
    )
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    assert run(sim) == (None, None)
    # Invalid frames may hold anything, NaN included.
    garbage = np.where(scenario.valid, scenario.x, np.nan).astype(np.float32)
    sim.reset(scenario.replace(x=garbage, yaw=np.where(scenario.valid, scenario.yaw, np.nan).astype(np.float32)))
    assert run(sim) == (None, None)
    assert np.all(np.isfinite(sim.lidar_scan()))


def test_interpolation_never_crosses_invalid_frames():
    x = np.array([[0.0, 1.0, 50.0, 3.0]], np.float32)
    valid = np.array([[True, True, False, True]])
    xs, ys, yaws, ok = interpolate_tracks(x, x * 0, np.array([[3.0, -3.0, 0.0, 0.0]], np.float32), valid, 5)
    assert ok[:, 0].tolist() == [True] * 6 + [False] * 9 + [True]
    np.testing.assert_allclose(xs[:6, 0], [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-6)
    assert xs[15, 0] == 3.0
    # Headings 3 and -3 rad are 0.28 rad apart across +-pi: the box turns the short way.
    assert np.all(np.abs(yaws[:6, 0]) >= 3.0 - 1e-6)


def test_heading_flip_does_not_sweep_the_box():
    # A 16 m bus beside the SDC whose logged heading flips by pi between two frames (label noise).
    bus = constant_track(20.0, 4.5, 0.0, 10.0)
    bus[40:, 2] = math.pi
    scenario = handmade_scenario([SDC, bus], sizes=[(4.5, 2.0), (16.0, 2.9)])
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    assert run(sim) == (None, None)


def spawner(overlap_until_stop=True):
    # An agent that becomes valid at frame 30 two metres ahead of the SDC (overlapping it), drives away at
    # 20 m/s for 1 s, then stops dead: the SDC runs into it about 0.8 s later.
    track = np.zeros((91, 3))
    x_sdc_30 = SDC[30, 0]
    t = np.arange(91) * 0.1 - 3.0
    track[:, 0] = np.where(t < 1.0, x_sdc_30 + 2.0 + 20.0 * t, x_sdc_30 + 22.0)
    return track, np.arange(91) >= 30


def test_spawn_overlap_is_not_a_crash_but_a_later_contact_is():
    track, valid = spawner()
    scenario = handmade_scenario([SDC, PARKED, track], valid=[np.ones(91, bool), np.ones(91, bool), valid])
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    frame, events = run(sim)
    assert sim.spawn_overlaps == 1
    # Gap after the stop: 22 - (10 m/s * t) from frame 40, so the boxes meet when 12 - 10 (t - 1) < 4.5.
    assert events.crashed == (2,) and frame == 48


def test_overlap_at_reset_is_a_spawn_overlap():
    scenario = handmade_scenario([SDC, constant_track(3.0, 0.5, 0.0, 10.0)])  # overlapping from frame 0 on
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    assert sim.spawn_overlaps == 1
    assert run(sim) == (None, None)


def test_traffic_tracks_override_and_model_reuse():
    scenario = head_on()
    cache = SceneCache()
    sim = Simulation(cache=cache)
    removed = AgentTracks(scenario.x, scenario.y, scenario.yaw, scenario.valid & (np.arange(2) != 1)[:, None])
    sim.reset(scenario, removed, ego_control="replay")
    assert run(sim) == (None, None)
    sim.reset(scenario, ego_control="replay")
    assert run(sim)[0] == 38
    assert cache.misses == 1 and cache.hits == 1  # one compiled model served both episodes


def test_agents_out_of_reach_are_left_out_but_seen_by_the_lidar():
    far = constant_track(30.0, 40.0, 0.0, 0.0)  # 40 m off the route: cannot be touched, but within lidar range
    scenario = handmade_scenario([SDC, PARKED, far])
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    assert 2 not in sim.scene.agents.tolist() and 1 in sim.scene.agents.tolist()  # the adversary always is
    sim.ego.x, sim.ego.y, sim.ego.yaw = 30.0, 0.0, math.pi / 2
    scan = sim.lidar_scan()
    assert scan[0] == pytest.approx(40.0 - 1.0)  # beam 0 looks north now; the box is 2 m wide
    assert np.all(scan[1:] > scan[0] - 1e-9)


def test_lidar_hand_cases():
    from catbench.sim.lidar import EdgeSensor, Lidar

    lidar = Lidar(72, 50.0)
    scan = lidar.scan(0.0, 0.0, 0.0, np.array([20.0]), np.array([0.0]), np.array([0.3]), np.array([[0.5, 0.5]]))
    assert scan[0] == pytest.approx(20.0 - 0.5 / math.cos(0.3), abs=1e-9)  # the near face is tilted by 0.3 rad
    assert scan[36] == 50.0
    inside = lidar.scan(0.0, 0.0, 0.0, np.array([0.5]), np.array([0.0]), np.array([0.0]), np.array([[2.0, 1.0]]))
    np.testing.assert_array_equal(inside, np.zeros(72))
    edges = EdgeSensor(np.array([[[-10.0, 3.0], [10.0, 3.0]], [[-10.0, -5.0], [10.0, -5.0]]]), 10.0)
    assert edges.distances(0.0, 0.0, 0.0) == pytest.approx((3.0, 5.0))
    assert edges.distances(0.0, 0.0, math.pi) == pytest.approx((5.0, 3.0))


@pytest.mark.parametrize("substeps", [5, 4])
def test_model_timestep_is_the_configured_substep(substeps):
    # 0.1 s decisions cut into `substeps` pieces: the model's clock runs at 0.1 / substeps s.
    sim = Simulation(SimConfig(substeps=substeps), SceneCache())
    sim.reset(head_on(), ego_control="replay")
    assert sim.model.opt.timestep == pytest.approx(0.1 / substeps)
