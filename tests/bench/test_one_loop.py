"""CAT's loop is one code path: `rollout`, `eval` and `bench generation` drive the same episodes for the same agent,
scene and seed; `rollout` with CAT gives generation's `cat1` rows; the benchmark and training plan alike; and the
docs/api.md example runs and shows the attack."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

from catbench.adversary import get_generator
from catbench.adversary.loop import generation_attack
from catbench.agents import get_agent
from catbench.bench.evaluate import evaluate
from catbench.bench.generation import GenerationConfig, run_generation
from catbench.bench.rollout import rollout
from catbench.bench.runner import attack_rounds, run_episode
from catbench.env import CATDriveEnv
from catbench.episode import ROW_COLUMNS
from catbench.train.pipelines import PipelineContext, get_pipeline
from catbench.train.td3 import make_model

SEED = 4
AGENTS = ("replay", "idm", "pretrained")


@pytest.fixture(scope="module")
def generation(synthetic_bank, tmp_path_factory):
    """raw and cat1 (the shipped prior) for three agents on the synthetic test scenes."""
    config = GenerationConfig(methods=("raw", "cat1"), agents=AGENTS, seed=SEED, workers=1)
    return run_generation(synthetic_bank, tmp_path_factory.mktemp("gen"), config, progress=False).rows


def generation_rows(rows, agent: str, method: str) -> list[dict]:
    mine = sorted((r for r in rows if r["agent"] == agent and r["method"] == method), key=lambda r: r["scene_index"])
    return [{k: r[k] for k in ROW_COLUMNS} for r in mine]


@pytest.mark.parametrize("agent", AGENTS)
def test_rollout_eval_and_raw_drive_the_same_episode(synthetic_bank, generation, agent):
    rolled = [r.as_record() for r in rollout(agent, synthetic_bank, "test", seed=SEED).rows]
    evaluated = evaluate(get_agent(agent), synthetic_bank, "test", seed=SEED)
    logged = [{k: e[k] for k in ROW_COLUMNS} for e in evaluated.episodes if e["setting"] == "log_replay"]
    assert len(rolled) == len(synthetic_bank.ids("test"))
    assert rolled == logged == generation_rows(generation, agent, "raw")


@pytest.mark.parametrize("agent", ("replay", "idm"))
def test_rollout_with_cat_gives_generations_cat1_rows(synthetic_bank, generation, agent):
    result = rollout(agent, synthetic_bank, "test", seed=SEED, traffic_provider=get_generator("cat", n_ego=1))
    expected = generation_rows(generation, agent, "cat1")
    assert not result.skipped and [r.as_record() for r in result.rows] == expected
    assert expected != generation_rows(generation, agent, "raw")  # the attack changed episodes


def test_rollout_calls_a_plain_traffic_provider(synthetic_bank):
    ids = synthetic_bank.ids("test")[:1]
    calls = []

    def remove_nothing(scenario, rng):
        calls.append((scenario.scenario_id, rng.random()))
        return None

    plain = rollout("idm", synthetic_bank, scenario_ids=ids, seed=SEED, traffic_provider=remove_nothing)
    again = rollout("idm", synthetic_bank, scenario_ids=ids, seed=SEED, traffic_provider=remove_nothing)
    assert plain.rows == again.rows == rollout("idm", synthetic_bank, scenario_ids=ids, seed=SEED).rows
    assert [c[0] for c in calls] == ids * 2 and calls[0][1] == calls[1][1]  # called once per scene, seeded


def test_the_benchmark_and_training_paths_make_the_same_plan(synthetic_bank):
    """cat5's fifth round attacks the scene's logged-traffic rollout and four rounds' rollouts; a closed-loop
    training run that has finished those five episodes of the scene (its five log copies pushed out) attacks the
    same buffer, through the pipeline's provider and SB3 callback: the plan is the same."""
    agent, env = get_agent("idm"), CATDriveEnv(synthetic_bank, split=None)
    closed_loop = get_pipeline("closed_loop")
    for sid in synthetic_bank.ids("test"):
        scenario = synthetic_bank.load(sid)
        attack = generation_attack(SEED, sid, agent.name, "cat5", 5)
        log = run_episode(env, agent, sid, attack.seeds.log(), None)
        rounds = list(attack_rounds(env, agent, scenario, get_generator("cat", n_ego=5), attack, log))
        if rounds[-1].n_buffered == 5:
            break
    else:
        pytest.fail("no scene keeps all five rollouts of cat5")
    context = PipelineContext(bank=synthetic_bank, seed=0, total_steps=10, options=closed_loop.resolve_options(None))
    provider = closed_loop.make_traffic_provider(context)
    (callback,) = context.callbacks
    callback.init_callback(make_model(env, closed_loop_config(), seed=0))
    for episode in [log, *(r.episode for r in rounds[:-1])]:  # what SB3 hands the callback at each episode end
        callback.update_locals({"dones": np.array([True]), "infos": [dict(episode.info)], "actions": np.zeros((1, 2))})
        callback.on_step()
    context.progress.num_timesteps = 10  # p(t) = 0.9; the rng's first draw, 0.64, makes the episode adversarial
    trained = provider(scenario, np.random.default_rng(0))
    benchmark = rounds[-1].traffic
    assert trained is not None and benchmark is not None and trained.remove == benchmark.remove
    for a, b in zip(trained.futures, benchmark.futures, strict=True):
        assert a.agent == b.agent
        for name in ("frames", "x", "y", "yaw", "valid"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def closed_loop_config():
    from dataclasses import replace

    from catbench.train.config import default_config

    return replace(default_config().for_steps(10), net_arch=(8, 8), batch_size=4)


def test_the_api_example_runs_and_the_attack_raises_the_crash_rate():
    text = (Path(__file__).resolve().parents[2] / "docs" / "api.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", text, re.S)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "docs/api.md", "exec"), {"__name__": "api_example"})
    rates = dict(re.findall(r"^(\w+): crash rate (\d+% -> \d+%)$", out.getvalue(), re.M))
    assert set(rates) == {"replay", "idm"}, out.getvalue()
    logged, attacked = (int(v.rstrip("%")) for v in rates["replay"].split(" -> "))
    assert attacked > logged, out.getvalue()
