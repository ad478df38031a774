"""CAT-VRU and the rule-based VRU on a hand-built crossing: the pedestrian's crossing candidate is chosen, crashes
the replay ego through a MuJoCo contact, and plans outside the kinematic envelope are infeasible."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary import get_generator
from catbench.adversary.cat_vru import CATVRUGenerator, reachable_vrus
from catbench.adversary.envelope import ENVELOPES, feasible_mask, peaks
from catbench.adversary.rule_vru import RuleVRUGenerator, crossing_positions
from catbench.constants import DT, N_FUTURE
from catbench.env import CATDriveEnv
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank, write_bank
from catbench.scenario.types import AgentType
from catbench.testing import PED_START, CrossingPedPrior, constant_track, handmade_scenario, vru_crossing_scenario

T = np.arange(1, N_FUTURE + 1) * DT
"""Seconds after frame 10 of frames 11..90."""

PedPrior = CrossingPedPrior
crossing_scene = vru_crossing_scenario


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("vru") / "bank"
    write_bank([(crossing_scene(), "test", "handmade")], out, source="handmade")
    return Bank(out)


def test_the_crossing_candidate_is_chosen_and_crashes_the_replay_ego(bank):
    scenario = bank.load("ped_crossing")
    plan = CATVRUGenerator(prior=PedPrior(), n_ego=1).generate(scenario, None, np.random.default_rng(0))
    assert plan.opponent == 2 and plan.candidate == 2 and not plan.extra["fallback"]
    assert plan.extra["vru_type"] == "pedestrian" and plan.score > 0
    env = CATDriveEnv(bank, split="test", ego_control="replay")
    env.reset(options={"scenario_id": "ped_crossing", "traffic": plan.to_traffic(scenario)})
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
    # The MuJoCo contact of the ego with the pedestrian's box decides it: a VRU crash, not a vehicle crash.
    assert info["crash_vru"] and not info["crash_vehicle"] and info["crashed_agents"] == (2,)
    # Ego front at 10 t + 2.25, pedestrian near side at 8 - 2 t' - 0.3 (t' = t - 1 s): they meet around frame 49.
    assert 45 <= info["first_crash_frame"] <= 51


def test_the_rule_vru_meets_the_ego_inside_the_envelope(bank):
    scenario = bank.load("ped_crossing")
    plan = RuleVRUGenerator().generate(scenario, None, np.random.default_rng(0))
    assert plan.opponent == 2 and plan.extra["feasible_found"]
    assert feasible_mask(scenario, 2, plan.xy())
    k = plan.extra["meet_frame"] - 10
    ego_xy = np.array([scenario.x[0, 10 + k], scenario.y[0, 10 + k]])
    assert np.hypot(*(plan.xy()[k - 1] - ego_xy)) < 1e-3
    assert plan.extra["crossing_speed"] <= ENVELOPES["pedestrian"].speed


def test_a_vru_plan_outside_the_envelope_is_infeasible():
    scenario = crossing_scene()
    x0, y0 = PED_START
    walk = np.stack([np.full(N_FUTURE, x0), y0 - 1.5 * np.minimum(T, 5.0)], -1)
    sprint = np.stack([np.full(N_FUTURE, x0), y0 - 6.0 * T], -1)  # 6 m/s: no pedestrian of the logs runs that fast
    assert feasible_mask(scenario, 2, walk) and not feasible_mask(scenario, 2, sprint)
    assert peaks(scenario, 2, sprint)[0] == pytest.approx(6.0, abs=0.05)
    # A vehicle has no VRU envelope.
    with pytest.raises(ValueError, match="not a pedestrian or cyclist"):
        feasible_mask(scenario, 1, walk)


def test_crossing_positions_meet_the_target_at_frame_k():
    xy, vc = crossing_positions(np.zeros(2), 1.0, np.array([0.0, -8.0]), 40, DT)
    assert np.allclose(xy[39], [0.0, -8.0]) and vc == pytest.approx((8.0 - 0.5) / 3.5)


def test_reachability_and_registration():
    scenario = crossing_scene()
    from catbench.adversary.buffer import EgoRollouts, logged_ego_rollout

    log = logged_ego_rollout(scenario)
    rollouts = EgoRollouts(log.xyyaw[None], log.valid[None], np.array([np.nan]))
    assert reachable_vrus(scenario, rollouts) == [2]
    far = handmade_scenario([constant_track(0.0, 0.0, 0.0, 10.0), constant_track(-30.0, 40.0, 0.0, 0.0),
                             constant_track(60.0, 200.0, 0.0, 0.0)],
                            types=[AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN])  # fmt: skip
    with pytest.raises(CatbenchError, match="no pedestrian or cyclist"):
        CATVRUGenerator(prior=PedPrior()).generate(far, None, np.random.default_rng(0))
    assert get_generator("rule_vru").name == "rule_vru"
    assert get_generator("cat_vru", prior=PedPrior(), n_ego=5).config.n_ego == 5
