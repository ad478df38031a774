"""The agent registry, the replay agent on synthetic scenes, and the IDM on every synthetic layout."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.agents import Agent, agent_names, get_agent, register_agent
from catbench.agents import registry as agent_registry
from catbench.agents.idm import IDMAgent
from catbench.agents.replay import ReplayAgent
from catbench.bench.rollout import rollout
from catbench.env import CATDriveEnv


def test_registry():
    assert {"replay", "idm", "pretrained"} <= set(agent_names())
    assert isinstance(get_agent("replay"), ReplayAgent) and isinstance(get_agent("idm"), IDMAgent)
    assert get_agent("replay").ego_control == "replay" and get_agent("idm").ego_control == "policy"
    with pytest.raises(ValueError, match="unknown agent 'nope'"):
        get_agent("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_agent("idm", IDMAgent)


def test_register_a_new_agent():
    class Still(Agent):
        name = "still-test"

        def act(self, observation, env):
            return np.array([0.0, -1.0], np.float32)

    register_agent("still-test", Still)
    try:
        assert isinstance(get_agent("still-test"), Still) and "still-test" in agent_names()
    finally:
        agent_registry.unregister_agent("still-test")  # the entry does not outlive the test
    assert "still-test" not in agent_names()


def test_agents_check_the_ego_control(synthetic_bank):
    policy_env = CATDriveEnv(synthetic_bank, split="test")
    replay_env = CATDriveEnv(synthetic_bank, split="test", ego_control="replay")
    policy_env.reset(seed=0)
    replay_env.reset(seed=0)
    with pytest.raises(ValueError, match="ego_control='replay'"):
        ReplayAgent().reset(policy_env)
    with pytest.raises(ValueError, match="ego_control='policy'"):
        IDMAgent().reset(replay_env)


def test_replay_arrives_without_events(synthetic_bank):
    result = rollout("replay", synthetic_bank, split=None)
    assert len(result.rows) == len(synthetic_bank)
    for row in result.rows:
        assert not (row.crashed or row.out_of_road) and row.spawn_overlaps == 0, row
        assert row.is_success and row.route_completion >= 0.95, row
    assert result.summary["crash_rate"] == 0.0 and result.summary["success_rate"] == 1.0


def test_idm_stays_on_every_synthetic_layout(synthetic_bank):
    result = rollout("idm", synthetic_bank, split=None)
    layouts = {row.scenario_id.rsplit("-", 1)[-1] for row in result.rows}
    assert layouts == {"straight", "curve", "intersection", "t_junction", "merge"}
    for row in result.rows:
        assert not row.out_of_road, row
        assert row.route_completion > 0.3, row  # it drives on, even if slower than the log


def test_no_test_agent_outlives_its_test():
    assert "still-test" not in agent_names()
