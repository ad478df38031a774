"""TD3 training: the paper's hyper-parameters reach SB3, tiny runs are repeatable for a seed, and --resume
continues from a checkpoint (weights, counters and replay buffer)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import load_from_zip_file

from catbench.cli import main
from catbench.env import CATDriveEnv
from catbench.train.config import TD3Config, default_config
from catbench.train.pipelines import Pipeline, PipelineContext, get_pipeline, pipeline_names, register_pipeline
from catbench.train.td3 import make_model, train

# cat_notes.md, "Training loop as released" (Fujimoto's reference TD3).
PAPER = {
    "net_arch": (256, 256), "learning_rate": 3e-4, "batch_size": 256, "gamma": 0.99, "tau": 0.005,
    "target_policy_noise": 0.2, "target_noise_clip": 0.5, "policy_delay": 2, "exploration_noise": 0.1,
    "learning_starts": 10_000, "buffer_size": 1_000_000, "train_freq": 1, "gradient_steps": 1,
}  # fmt: skip


def _actor(path) -> dict[str, torch.Tensor]:
    _, params, _ = load_from_zip_file(path, load_data=False, device="cpu")
    return {k: v for k, v in params["policy"].items() if k.startswith("actor.")}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_default_config_is_the_papers():
    config = default_config()
    config.validate()
    assert {k: getattr(config, k) for k in PAPER} == PAPER


def test_short_runs_scale_only_warmup_and_buffer():
    assert default_config().for_steps(300_000) == TD3Config(buffer_size=300_000)
    assert default_config().for_steps(5_000) == TD3Config(learning_starts=500, buffer_size=5_000)
    assert default_config().for_steps(2_000_000) == default_config()
    assert default_config().for_steps(300, learning_starts=100).learning_starts == 100


def test_sb3_model_gets_the_papers_values(synthetic_bank):
    model = make_model(CATDriveEnv(synthetic_bank), default_config(), seed=0)
    assert (model.learning_rate, model.batch_size, model.gamma, model.tau) == (3e-4, 256, 0.99, 0.005)
    assert (model.policy_delay, model.target_policy_noise, model.target_noise_clip) == (2, 0.2, 0.5)
    assert (model.learning_starts, model.buffer_size) == (10_000, 1_000_000)
    assert (model.train_freq.frequency, model.train_freq.unit.value, model.gradient_steps) == (1, "step", 1)
    np.testing.assert_array_equal(model.action_noise._sigma, [0.1, 0.1])
    widths = [m.out_features for m in model.actor.mu if isinstance(m, torch.nn.Linear)]
    assert widths == [256, 256, 2]
    assert len(model.critic.q_networks) == 2
    for q in model.critic.q_networks:
        assert [m.out_features for m in q if isinstance(m, torch.nn.Linear)] == [256, 256, 1]
    assert model.actor.optimizer.defaults["lr"] == model.critic.optimizer.defaults["lr"] == 3e-4
    assert type(model.actor.optimizer).__name__ == "Adam"


def test_pipelines_registry():
    assert "replay" in pipeline_names()
    with pytest.raises(ValueError, match="unknown pipeline"):
        get_pipeline("nope")


def test_tiny_run_is_repeatable(synthetic_bank, tmp_path, capsys):
    args = ["train", "--bank", str(synthetic_bank.path), "--steps", "300", "--warmup", "100", "--seed", "3"]
    for run in ("a", "b"):
        assert main([*args, "--out", str(tmp_path / run), "--no-progress", "--checkpoint-every", "0"]) == 0
    a, b = _actor(tmp_path / "a" / "policy.zip"), _actor(tmp_path / "b" / "policy.zip")
    assert _same(a, b)
    assert (tmp_path / "a" / "episodes.csv").read_text() == (tmp_path / "b" / "episodes.csv").read_text()
    meta = json.loads((tmp_path / "a" / "metadata.json").read_text())
    assert (meta["steps"], meta["seed"], meta["pipeline"]) == (300, 3, "replay")
    assert meta["td3"]["learning_starts"] == 100 and meta["td3"]["buffer_size"] == 300
    assert meta["bank"]["sha256"] == synthetic_bank.sha256
    bank = str(synthetic_bank.path)
    out = str(tmp_path / "a")
    expected = f"python -m catbench train --pipeline replay --bank {bank} --steps 300 --seed 3 --out {out} "
    assert meta["command"] == [*expected.split(), "--warmup", "100", "--checkpoint-every", "0", "--threads", "1"]
    assert {"command", "wall_s", "steps_per_s", "git_sha", "catbench_version"} <= meta.keys()
    # Learning happened: the weights moved away from the seed's initialisation.
    init = make_model(CATDriveEnv(synthetic_bank), default_config().for_steps(300, 100), seed=3)
    assert not _same(a, {f"actor.{k}": v for k, v in init.actor.state_dict().items()})


def test_resume_continues_from_the_checkpoint(synthetic_bank, tmp_path):
    # Small networks: the mechanics of resuming do not depend on their size.
    config = replace(default_config().for_steps(300, learning_starts=100), net_arch=(32, 32), batch_size=32)
    first = train(synthetic_bank, steps=200, seed=5, out=tmp_path / "run", config=config, checkpoint_every=100)
    ckpt = tmp_path / "run" / "checkpoints" / "step_000000200"
    assert first.steps == 200 and ckpt.with_suffix(".npz").is_file()
    assert not (tmp_path / "run" / "checkpoints" / "step_000000100.zip").exists()  # only the latest is kept
    with np.load(ckpt.with_suffix(".npz")) as saved:
        buffer_200 = saved["observations"].copy()
    assert buffer_200.shape[0] == 200
    actor_200 = _actor(ckpt.with_suffix(".zip"))
    shutil.copytree(tmp_path / "run", tmp_path / "copy")

    runs = []
    for name in ("run", "copy"):
        result = train(synthetic_bank, steps=300, seed=5, out=tmp_path / name, resume=True, checkpoint_every=0)
        assert result.steps == 300 and result.metadata["resumed_from"] == [200]
        # The checkpoint's own config carried over (buffer of 300, warm-up 100), not a fresh one for 300 steps.
        assert result.metadata["td3"] == {**config.to_dict(), "net_arch": [32, 32]}
        with np.load(tmp_path / name / "checkpoints" / "step_000000300.npz") as saved:
            np.testing.assert_array_equal(saved["observations"][:200], buffer_200)
            assert saved["observations"].shape[0] == 300
        runs.append(_actor(result.policy_path))
    assert _same(runs[0], runs[1])  # a resumed run is repeatable
    assert not _same(runs[0], actor_200)  # and it trained on


def test_a_pipeline_supplies_the_traffic_and_hears_every_episode(synthetic_bank, tmp_path):
    calls: dict[str, list] = {"provider": [], "episodes": []}

    class Hear(BaseCallback):  # a pipeline hears its episodes through an SB3 callback
        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    calls["episodes"].append((self.num_timesteps, info["scenario_id"]))
            return True

    def make_provider(context: PipelineContext):
        context.callbacks.append(Hear())

        def provider(scenario, rng):
            calls["provider"].append((context.progress.num_timesteps, scenario.scenario_id))
            return None  # logged traffic

        return provider

    if "_probe" not in pipeline_names():
        register_pipeline(Pipeline("_probe", make_provider, description="test probe"))
    config = default_config().for_steps(100, learning_starts=100)  # warm-up only: no updates, fast
    result = train(synthetic_bank, 100, seed=0, out=tmp_path, pipeline="_probe", config=config, checkpoint_every=0)
    assert result.metadata["pipeline"] == "_probe"
    assert calls["provider"] and calls["provider"][0][0] == 0  # the first reset, before any step
    assert len(calls["episodes"]) == result.metadata["episodes"] >= 1
    steps = [s for s, _ in calls["provider"]]
    assert steps == sorted(steps) and steps[-1] <= 100  # the live counter moves on


def test_time_limit_stops_cleanly_and_says_so(synthetic_bank, tmp_path):
    result = train(synthetic_bank, steps=1_000, seed=0, out=tmp_path, checkpoint_every=0, time_limit_s=0.0)
    assert result.steps == 0 and result.metadata["stopped_by_time_limit"] is True
    assert result.metadata["steps_requested"] == 1_000 and result.policy_path.is_file()
    assert (tmp_path / "checkpoints" / "step_000000000.json").is_file()  # resumable from where it stopped
