"""The TD3 agent: the exploration density behind P^Ego (against hand-computed Gaussians, clipped tails
included), the actor rebuilt from an SB3 file (equal to SB3's own deterministic prediction), and the shipped
pretrained policy driving a synthetic scene."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from catbench.agents import agent_names, get_agent
from catbench.agents.rl import PRETRAINED_PATH, TD3Agent, action_log_densities, action_log_likelihood
from catbench.env import CATDriveEnv
from catbench.train.config import default_config
from catbench.train.td3 import train

SIGMA = 0.1


def _log_normal(x: float, mu: float) -> float:
    return math.log(math.exp(-0.5 * ((x - mu) / SIGMA) ** 2) / (SIGMA * math.sqrt(2 * math.pi)))


def _phi(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2))


def test_inside_actions_have_the_gaussian_density():
    # z = 0.5 and z = -1: log N = -z^2 / 2 - log(0.1 sqrt(2 pi)) = 1.258647 and 0.883647.
    got = action_log_likelihood(np.array([[0.3, -0.2]]), np.array([[0.25, -0.1]]))
    assert got == pytest.approx(1.258647 + 0.883647, abs=1e-5)
    assert got == pytest.approx(_log_normal(0.3, 0.25) + _log_normal(-0.2, -0.1), abs=1e-12)


def test_clipped_actions_carry_the_tail_mass():
    # a = +1 from mean 0.95: P(noise >= 0.05) = 1 - Phi(0.5) = 0.308538; a = -1 from -0.8: Phi(-2) = 0.022750.
    got = action_log_densities(np.array([[1.0, -1.0]]), np.array([[0.95, -0.8]]))
    assert got[0] == pytest.approx(math.log(0.3085375) + math.log(0.0227501), abs=1e-5)
    assert got[0] == pytest.approx(math.log(1 - _phi(0.5)) + math.log(_phi(-2.0)), abs=1e-12)
    # A mean at the bound sends half the noise into the clipped tail.
    assert action_log_likelihood(np.array([1.0, 0.0]), np.array([1.0, 0.0])) == pytest.approx(
        math.log(0.5) + _log_normal(0.0, 0.0), abs=1e-12
    )


def test_rollout_likelihood_sums_the_steps():
    rng = np.random.default_rng(0)
    means = rng.uniform(-1, 1, (90, 2))
    actions = np.clip(means + rng.normal(0, SIGMA, means.shape), -1, 1)
    per_step = action_log_densities(actions, means)
    assert per_step.shape == (90,)
    expected = 0.0
    for a, m in zip(actions.ravel(), means.ravel(), strict=True):
        if a == 1:
            expected += math.log(_phi((m - 1) / SIGMA))
        elif a == -1:
            expected += math.log(_phi((-1 - m) / SIGMA))
        else:
            expected += _log_normal(a, m)
    assert action_log_likelihood(actions, means) == pytest.approx(expected, rel=1e-10)
    # The likelihood peaks at the deterministic action.
    assert action_log_likelihood(means, means) > action_log_likelihood(actions, means)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="shape"):
        action_log_likelihood(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="outside"):
        action_log_likelihood(np.array([1.5, 0.0]), np.zeros(2))


def test_td3_agent_matches_sb3_prediction(synthetic_bank, tmp_path):
    from stable_baselines3 import TD3

    config = default_config().for_steps(120, learning_starts=100)
    result = train(synthetic_bank, steps=120, seed=1, out=tmp_path, config=config, checkpoint_every=0)
    agent = TD3Agent(result.policy_path)
    model = TD3.load(result.policy_path, device="cpu")  # our own file, written just above
    env = CATDriveEnv(synthetic_bank, split="test")
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(agent.deterministic_actions(obs), expected, atol=1e-6)
    assert (agent.obs_dim, agent.action_dim) == (env.observation_space.shape[0], 2)


def test_shipped_agents_are_registered():
    assert {"pretrained", "closed_loop"} <= set(agent_names())
    # Without importing catbench.agents.rl first: the registry itself must know the names.
    code = "from catbench.agents import agent_names; assert {'pretrained', 'closed_loop'} <= set(agent_names())"
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_shipped_agent_follows_its_variable(synthetic_bank, tmp_path, monkeypatch):
    config = default_config().for_steps(120, learning_starts=100)
    result = train(synthetic_bank, steps=120, seed=1, out=tmp_path, config=config, checkpoint_every=0)
    monkeypatch.setenv("CATBENCH_CLOSED_LOOP", str(tmp_path / "missing.zip"))
    with pytest.raises(FileNotFoundError, match="missing.zip"):
        get_agent("closed_loop")
    monkeypatch.setenv("CATBENCH_CLOSED_LOOP", str(result.policy_path))
    agent = get_agent("closed_loop")
    assert agent.name == "closed_loop" and agent.path == result.policy_path


@pytest.mark.skipif(not PRETRAINED_PATH.is_file(), reason="no shipped policy at assets/agents/pretrained/policy.zip")
def test_shipped_policy_drives_a_synthetic_scene(synthetic_bank):
    agent = get_agent("pretrained")
    env = CATDriveEnv(synthetic_bank, split="test")
    obs, info = env.reset(seed=0, options={"scenario_id": synthetic_bank.ids("test")[0]})
    agent.reset(env, 0)
    done, steps = False, 0
    while not done:
        action = agent.act(obs, env)
        assert action.shape == (2,) and np.all(np.abs(action) <= 1)
        obs, _, terminated, truncated, info = env.step(action)
        done, steps = terminated or truncated, steps + 1
    assert 1 <= steps <= 90 and 0.0 <= info["route_completion"] <= 1.0
