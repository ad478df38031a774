"""The adversarial pipelines: the p(t) schedule, the ego buffers fed from training episodes (with their
clip-aware action log-likelihood), the open-loop cache, the release's loop options, and the lean TD3 update."""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.utils import set_random_seed

from catbench.adversary.buffer import MIN_ROLLOUT_FRAMES
from catbench.adversary.loop import AttackLoop
from catbench.constants import CURRENT_INDEX
from catbench.env import CATDriveEnv
from catbench.train.callbacks import EgoBufferCallback
from catbench.train.config import LOOP_PRESETS, default_config
from catbench.train.pipelines import (
    AdversarialProvider,
    PipelineContext,
    adversarial_probability,
    get_pipeline,
    open_loop_cache_path,
    pipeline_names,
)
from catbench.train.td3 import ArrivalBonus, make_model, train

TINY = dict(net_arch=(16, 16), batch_size=16)


def test_all_four_pipelines_are_registered():
    assert {"replay", "rule", "open_loop", "closed_loop"} <= set(pipeline_names())
    assert get_pipeline("closed_loop").resolve_options(None) == {"ego_weighting": "uniform"}
    with pytest.raises(Exception, match="unknown option"):
        get_pipeline("closed_loop").resolve_options({"n_ego": 3})


def test_schedule_ramps_to_point_nine_at_half_the_run():
    # p(t) = 1 - max(1 - (2t/T)(1 - 0.1), 0.1) (cat_notes.md), by hand at a few points of T = 1000.
    assert adversarial_probability(0, 1000) == 0.0
    assert adversarial_probability(250, 1000) == pytest.approx(0.45)
    assert adversarial_probability(500, 1000) == pytest.approx(0.9)
    assert adversarial_probability(1000, 1000) == pytest.approx(0.9)


def test_provider_draws_adversarial_episodes_from_the_env_rng(synthetic_bank):
    context = PipelineContext(bank=synthetic_bank, seed=0, total_steps=1000)
    calls = []
    provider = AdversarialProvider(context, lambda scenario, rng: calls.append(1) or "traffic")
    rng = np.random.default_rng(7)
    assert all(provider(None, rng) is None for _ in range(50)) and not calls  # t = 0: p = 0
    context.progress.num_timesteps = 250
    drawn = [provider(None, rng) is not None for _ in range(4000)]
    assert abs(np.mean(drawn) - 0.45) < 0.03
    again = AdversarialProvider(context, lambda scenario, rng: "traffic")
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert [provider(None, rng_a) for _ in range(30)] == [again(None, rng_b) for _ in range(30)]


def test_the_training_loop_seeds_with_the_log_then_keeps_driven_rollouts(synthetic_bank, tmp_path):
    scenario = synthetic_bank.load(synthetic_bank.ids("train")[0])
    closed_loop = get_pipeline("closed_loop")
    context = PipelineContext(bank=synthetic_bank, seed=0, total_steps=100, options=closed_loop.resolve_options(None))
    closed_loop.make_traffic_provider(context)
    loop, (callback,) = context.state["ego_buffer"], context.callbacks
    assert isinstance(loop, AttackLoop) and isinstance(callback, EgoBufferCallback) and callback.loop is loop
    traj = np.zeros((CURRENT_INDEX + 1 + MIN_ROLLOUT_FRAMES, 3), np.float32)
    loop.observe(scenario.scenario_id, traj, -3.5)  # a scene first met at an episode end is seeded first
    rollouts = loop.buffer.rollouts(scenario.scenario_id)
    assert len(rollouts) == 5  # four log copies left, the driven rollout last
    assert np.isnan(rollouts.log_likelihood[:4]).all() and rollouts.log_likelihood[4] == -3.5
    loop.observe(scenario.scenario_id, traj[:-1], -1.0)  # 9 future frames: dropped
    assert loop.buffer.count(scenario.scenario_id) == 5
    assert loop.buffer.rollouts(scenario.scenario_id).log_likelihood[-1] == -3.5
    loop.save(tmp_path / "b.npz")
    other = AttackLoop(loop.generator, 5, log_copies=5)
    other.load(tmp_path / "b.npz")
    np.testing.assert_array_equal(other.buffer.rollouts(scenario.scenario_id).log_likelihood[-1], -3.5)
    other.start(scenario)  # a restored scene is not seeded again
    assert other.buffer.count(scenario.scenario_id) == 5


def test_episode_log_likelihood_is_the_clip_aware_gaussian(synthetic_bank):
    config = replace(default_config().for_steps(100, learning_starts=10), **TINY)
    model = make_model(CATDriveEnv(synthetic_bank), config, seed=0)
    callback = EgoBufferCallback(AttackLoop(None), likelihood=True)
    callback.init_callback(model)
    model.num_timesteps = 50
    model._last_obs = np.zeros((1, 83), np.float32)
    with torch.no_grad():
        mean = model.actor(torch.zeros(1, 83)).numpy()[0]
    callback.accumulate(mean)  # at the mean: 2 x (-log(0.1 sqrt(2 pi)))
    assert callback.take_log_likelihood() == pytest.approx(2 * (-math.log(0.1 * math.sqrt(2 * math.pi))), rel=1e-5)
    for _ in range(3):  # an episode's steps add up, and the next episode starts from zero
        callback.accumulate(mean)
    assert callback.take_log_likelihood() == pytest.approx(6 * (-math.log(0.1 * math.sqrt(2 * math.pi))), rel=1e-5)
    assert callback.take_log_likelihood() == 0.0
    model.actor.mu[-2].bias.data[:] = 50.0  # the mean saturates at +1: a clipped action has mass 1/2 per entry
    callback.accumulate(np.ones(2, np.float32))
    assert callback.take_log_likelihood() == pytest.approx(2 * math.log(0.5), rel=1e-4)
    model.num_timesteps = 5  # a warm-up step (uniform random action): unknown
    callback.accumulate(np.zeros(2, np.float32))
    assert math.isnan(callback.take_log_likelihood())


def test_closed_loop_run_checkpoints_and_restores_its_buffers(synthetic_bank, tmp_path):
    config = replace(default_config().for_steps(300, learning_starts=50), **TINY)
    result = train(synthetic_bank, 200, 1, tmp_path, pipeline="closed_loop", config=config, checkpoint_every=100,
                   stop_at=100)  # fmt: skip
    saved = tmp_path / "checkpoints" / "step_000000100.ego_buffer.npz"
    assert result.steps == 100 and saved.is_file()
    from catbench.adversary import EgoRolloutBuffer

    buffer = EgoRolloutBuffer.load(saved)
    lls = np.concatenate([buffer.rollouts(s).log_likelihood for s in buffer.scenario_ids()])
    assert buffer.scenario_ids() and np.isfinite(lls).any()  # driven rollouts after the warm-up carry theirs
    resumed = train(synthetic_bank, 200, 1, tmp_path, pipeline="closed_loop", config=config, checkpoint_every=100,
                    resume=True)  # fmt: skip
    assert resumed.steps == 200 and resumed.metadata["resumed_from"] == [100]
    assert (tmp_path / "checkpoints" / "step_000000200.ego_buffer.npz").is_file()
    assert resumed.metadata["pipeline_options"] == {"ego_weighting": "uniform"}


def test_open_loop_plans_are_cached_by_bank_and_prior(synthetic_bank, monkeypatch):
    import catbench.train.pipelines as pipelines

    context = PipelineContext(bank=synthetic_bank, seed=0, total_steps=100)
    provider = get_pipeline("open_loop").make_traffic_provider(context)
    from catbench.scenario.default import cache_dir

    assert len(list((cache_dir() / "open_loop").glob("*.npz"))) == 1  # computed once, cached on disk
    monkeypatch.setattr(pipelines, "compute_open_loop_plans", lambda *a: pytest.fail("recomputed"))
    again = get_pipeline("open_loop").make_traffic_provider(PipelineContext(bank=synthetic_bank, seed=1,
                                                                            total_steps=100))  # fmt: skip
    scenario = synthetic_bank.load(synthetic_bank.ids("train")[0])
    context.progress.num_timesteps = again.context.progress.num_timesteps = 100  # p = 0.9
    rng = np.random.default_rng(0)
    a = next(t for t in (provider(scenario, rng) for _ in range(20)) if t is not None)
    b = next(t for t in (again(scenario, rng) for _ in range(20)) if t is not None)
    np.testing.assert_array_equal(a.futures[0].x, b.futures[0].x)  # fixed: the same plan every time
    assert a.label == "open_loop" and a.adversarial
    path = open_loop_cache_path(synthetic_bank, "prior-sha", {"n_ego": 1})
    assert path != open_loop_cache_path(synthetic_bank, "other-prior", {"n_ego": 1})


def test_release_loop_options(synthetic_bank):
    release = LOOP_PRESETS["release"]
    assert (release.crash_ends_episode, release.arrival_bonus, release.timeouts_terminal) == (False, 10.0, True)
    assert LOOP_PRESETS["paper"].arrival_bonus == 0.0
    model = make_model(CATDriveEnv(synthetic_bank), replace(default_config(), **TINY), 0, timeouts_terminal=True)
    assert model.replay_buffer.handle_timeout_termination is False

    class Arrives(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (1,))
        action_space = gym.spaces.Box(-1, 1, (1,))

        def step(self, action):
            return np.zeros(1), 2.0, True, False, {"is_success": True}

    assert ArrivalBonus(Arrives(), 10.0).step(0)[1] == 12.0


def test_lean_update_does_sb3s_math(synthetic_bank):
    config = replace(default_config().for_steps(1000, learning_starts=0), net_arch=(32, 32), batch_size=64)
    env = CATDriveEnv(synthetic_bank)
    models = {u: make_model(env, config, seed=4, update=u) for u in ("sb3", "lean")}
    rng = np.random.default_rng(0)
    data = {k: rng.uniform(-1, 1, (500, 1, n)).astype(np.float32) for k, n in
            (("observations", 83), ("next_observations", 83), ("actions", 2))}  # fmt: skip
    for model in models.values():
        model.target_policy_noise = 1e-12  # the two draw their smoothing noise differently; the rest must agree
        for k, v in data.items():
            getattr(model.replay_buffer, k)[:500] = v
        model.replay_buffer.rewards[:500] = rng.normal(size=(500, 1)) if model is models["sb3"] else 0
        model.replay_buffer.pos = 500
    models["lean"].replay_buffer.rewards[:] = models["sb3"].replay_buffer.rewards
    for model in models.values():
        set_random_seed(0)  # SB3's buffer samples from numpy's global state, which SB3 seeds
        model.train(gradient_steps=4, batch_size=64)
    for (name, a), b in zip(models["sb3"].policy.state_dict().items(), models["lean"].policy.state_dict().values(),
                            strict=True):  # fmt: skip
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5, msg=name)
    assert models["lean"]._n_updates == 4


def test_lean_batches_are_sb3s_and_its_adam_stays_fused_after_a_restore(synthetic_bank, tmp_path):
    config = replace(default_config().for_steps(1000, learning_starts=0), **TINY)
    model = make_model(CATDriveEnv(synthetic_bank), config, seed=1, update="lean")
    buffer, rng = model.replay_buffer, np.random.default_rng(1)
    for name in ("observations", "next_observations", "actions", "rewards"):
        getattr(buffer, name)[:300] = rng.normal(size=getattr(buffer, name)[:300].shape)
    buffer.dones[:300] = rng.random((300, 1)) < 0.3
    buffer.timeouts[:300] = rng.random((300, 1)) < 0.5  # a time-out is not terminal: its done must read 0
    buffer.pos = 300
    set_random_seed(5)
    ours = model._sample(64)
    set_random_seed(5)
    theirs = buffer.sample(64)
    for a, b in zip(ours, (theirs.observations, theirs.actions, theirs.next_observations, theirs.rewards,
                           theirs.dones), strict=True):  # fmt: skip
        assert a.shape == b.shape and a.dtype == b.dtype
        torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert 0 < float(ours[4].sum()) < 64
    for group in model.critic.optimizer.param_groups:
        group["fused"] = None  # as an SB3-trained checkpoint stores it
    model.train(gradient_steps=2, batch_size=64)  # the update's caches (buffer views, layer lists) now exist
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        data = json.loads(archive.read("data"))
    assert not {"_buffer_views", "_lean_params"} & set(data)  # the replay buffer stays out of the policy file
    assert (tmp_path / "m.zip").stat().st_size < 2 * sum(p.numel() * 4 * 3 for p in model.policy.parameters()) + 10**5
    model.set_parameters(str(tmp_path / "m.zip"))
    assert all(g["fused"] for net in (model.actor, model.critic) for g in net.optimizer.param_groups)
