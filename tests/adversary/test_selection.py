"""Self-collision discard, removal of the fewest moving blockers, and the fallback, on a hand-built scene."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.cat import CATGenerator
from catbench.adversary.collision import moving_vehicles
from catbench.adversary.plan import logged_plan
from catbench.errors import CatbenchError
from catbench.scenario.types import AgentType

T = np.arange(91) * 0.1


def crossing(x: float, t_cross: float) -> dict:
    """A car driving north along x at 20 m/s, crossing y = 0 at t_cross."""
    return {"x": x, "y": 20.0 * (T - t_cross)}


def build(scene):
    tracks = [
        {"x": 10.0 * (T - 1.0), "y": 0.0},  # 0 ego: x = 0 at frame 10, 10 m/s east
        {"x": 20.0, "y": 30.0, "yaw": 0.0},  # 1 opponent, waiting off the road
        crossing(30.0, 1.5),  # 2 moving: through (30, 0) at frame 25
        {"x": 50.0, "y": 0.0, "yaw": 0.0},  # 3 parked on (50, 0)
        crossing(70.0, 2.0),  # 4 moving: through (70, 0) at frame 30
        crossing(70.0, 3.0),  # 5 moving: through (70, 0) at frame 40
        {"x": 80.0, "y": 2.9, "yaw": 0.0},  # 6 parked, grazing (80, 0) by 0.1 m: label noise
        {"x": 90.0, "y": 0.0, "yaw": 0.0, "type": AgentType.PEDESTRIAN, "length": 0.5, "width": 0.5},  # 7
    ]
    return scene(tracks)


def stationary(points: list[tuple[float, float]]) -> np.ndarray:
    return np.stack([np.tile(np.array(p, float), (80, 1)) for p in points])


def run(scenario, prior):
    """CAT on the candidates as given: they teleport to fixed points, which the kinematic tracker would not follow."""
    buf = EgoRolloutBuffer()
    buf.seed_with_log(scenario)
    cat = CATGenerator(prior=prior, clamp_modes=False, kinematic_tracking=False)
    return cat.generate(scenario, buf, np.random.default_rng(0))


def test_moving_vs_parked(scene):
    np.testing.assert_array_equal(moving_vehicles(build(scene)), [1, 0, 1, 0, 1, 1, 0, 0])


def test_candidate_hitting_others_first_is_discarded(scene, fixed_prior):
    s = build(scene)
    # 0: hits car 2 before the ego; 1: inside parked car 3; 2: hits cars 4 and 5 first; 3: nowhere near the ego;
    # 4: meets the ego at ~7.6 s with only the 0.1 m graze of car 6 -> the one usable candidate.
    cands = stationary([(30, 0), (50, 0), (70, 0), (20, 30), (80, 0)])
    plan = run(s, fixed_prior(cands, [0.3, 0.3, 0.2, 0.1, 0.1]))
    assert plan.candidate == 4 and plan.removed == ()
    assert plan.extra["n_discarded"] == 3 and not plan.extra["fallback"]
    assert plan.score > 0


def test_fewest_moving_blockers_removed_when_all_are_discarded(scene, fixed_prior):
    s = build(scene)
    # Candidate 2 scores highest but needs two removals; candidate 1 is blocked by a parked car (never removed).
    cands = stationary([(30, 0), (50, 0), (70, 0), (20, 30)])
    plan = run(s, fixed_prior(cands, [0.05, 0.05, 0.85, 0.05]))
    assert plan.candidate == 0 and plan.removed == (2,)
    plan.validate(s)
    traffic = plan.to_traffic(s)
    assert traffic.remove == (2,) and [f.agent for f in traffic.futures] == [1] and traffic.adversarial
    tracks = traffic.apply(s)
    assert not tracks.valid[2].any()
    np.testing.assert_array_equal(tracks.x[1, 11:], plan.x)
    np.testing.assert_array_equal(tracks.x[1, :11], s.x[1, :11])


def test_fallback_takes_the_closest_clear_candidate(scene, fixed_prior):
    s = build(scene)
    # Candidate 0 meets the ego but sits in a parked car; candidate 1 (10 m from the ego's end, the closest)
    # stands on a pedestrian; neither is usable, so the fallback takes the closest candidate that hits no one.
    cands = stationary([(50, 0), (90, 0), (20, 12), (20, 30)])
    plan = run(s, fixed_prior(cands, [0.4, 0.4, 0.1, 0.1]))
    assert plan.extra["fallback"] and plan.candidate == 2 and plan.removed == () and plan.score == 0.0


def test_a_static_object_is_never_the_opponent(scene):
    tracks = [{"x": 10.0 * (T - 1.0), "y": 0.0}, {"x": 20.0, "y": 3.5, "yaw": 0.0}]
    cone = {"x": 30.0, "y": -2.0, "yaw": 0.0, "type": AgentType.OTHER, "length": 0.4, "width": 0.4}
    scenario = scene([*tracks, cone])
    logged_plan(scenario).validate(scenario)  # the vehicle is a valid opponent
    with pytest.raises(CatbenchError, match="plan.opponent: 2 is a static object"):
        logged_plan(scenario, opponent=2).validate(scenario)
    with pytest.raises(CatbenchError, match="adversary: must be a vehicle"):
        scene([*tracks, cone], adversary=2)
