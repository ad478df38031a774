"""The generation benchmark on the synthetic bank: contract, determinism across workers, resume, and the
definitions (raw + replay never crashes; CAT (N=5) runs five rounds from a growing buffer)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from catbench.bench.generation import (
    RESULTS,
    WALL_TIME_COLUMNS,
    GenerationConfig,
    load_records,
    run_generation,
)
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError


class HeadingForEgoPrior:
    """A deterministic stand-in for the traffic prior (the harness, not the prior, is under test).

    Candidate 0 keeps the opponent's frame-10 velocity; candidate k >= 1 runs straight from the opponent's frame-10
    position to the ego's logged position at frame 10 + 10 k, reaches it then, and follows the ego's log after.
    Probabilities fall with k. Conditional requests (M2I) get the ego's logged future.
    """

    def predict(self, scenario, agent_index, num_modes=32):
        s, a, now = scenario, agent_index, CURRENT_INDEX
        t = np.arange(1, N_FUTURE + 1) * s.dt
        start = np.array([s.x[a, now], s.y[a, now]], np.float64)
        cands = [start + np.outer(t, [s.vx[a, now], s.vy[a, now]])]
        ego = np.stack([s.x[s.sdc, now + 1 :], s.y[s.sdc, now + 1 :]], axis=1).astype(np.float64)
        for k in range(1, 8):
            meet = 10 * k - 1
            path = ego.copy()
            frac = (np.arange(meet + 1) + 1) / (meet + 1)
            path[: meet + 1] = start + frac[:, None] * (ego[meet] - start)
            cands.append(path)
        traj = np.concatenate([np.stack(cands), np.zeros((len(cands), N_FUTURE, 1))], axis=-1)
        probs = 0.5 ** np.arange(len(cands))
        return traj[:num_modes], (probs / probs.sum())[:num_modes]


FAST = dict(agents=("replay", "idm"), generator_options={"cat1": {"prior": HeadingForEgoPrior()},
                                                          "cat5": {"prior": HeadingForEgoPrior()}})  # fmt: skip

CONTRACT_METHOD_KEYS = {"gen_time_s", "feasible_rate", "offroad_rate", "vehicles_removed_mean", "agents"}
CONTRACT_AGENT_KEYS = {"attack_success_rate", "attack_success_ci95", "adversary_crash_rate", "n"}


def without_wall_time(summary: dict) -> dict:
    out = json.loads(json.dumps(summary))
    out.pop("provenance")
    for m in out["methods"].values():
        for key in ("gen_time_s", "gen_time_per_scene_s", "gen_cpu_s"):
            m.pop(key)
    return out


def csv_without_wall_time(path) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in WALL_TIME_COLUMNS} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def main_run(synthetic_bank, tmp_path_factory):
    """raw, rule, cat1 and cat5 against replay and IDM on the synthetic test scenes, in this process."""
    config = GenerationConfig(methods=("raw", "rule", "cat1", "cat5"), seed=3, workers=1, plots=True, **FAST)
    out = tmp_path_factory.mktemp("gen") / "w1"
    return config, run_generation(synthetic_bank, out, config, progress=False)


def test_summary_has_the_contract_keys(main_run, synthetic_bank):
    config, result = main_run
    summary = json.loads((result.out / "summary.json").read_text())
    assert {"bank_sha256", "split", "n_scenes", "seed", "logs", "methods"} <= set(summary)
    assert summary["bank_sha256"] == synthetic_bank.sha256
    assert summary["split"] == "test" and summary["seed"] == 3
    assert summary["n_scenes"] == len(synthetic_bank.ids("test"))
    assert {"feasible_rate", "offroad_rate"} <= set(summary["logs"])
    assert list(summary["methods"]) == list(config.methods)
    for method in summary["methods"].values():
        assert CONTRACT_METHOD_KEYS <= set(method)
        assert set(method["gen_time_s"]) >= {"mean", "std", "median"}
        assert list(method["agents"]) == ["replay", "idm"]
        for agent in method["agents"].values():
            assert CONTRACT_AGENT_KEYS <= set(agent)
            assert agent["n"] == summary["n_scenes"]
            lo, hi = agent["attack_success_ci95"]
            assert 0.0 <= lo <= agent["attack_success_rate"] <= hi <= 1.0
            assert agent["adversary_crash_rate"] <= agent["attack_success_rate"]
    prov = summary["provenance"]
    assert prov["catbench_version"] and prov["methods"]["cat5"]["options"]["n_ego"] == 5
    assert prov["methods"]["cat5"]["rounds"] == 5
    lines = (result.out / "table.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| "))
    table = lines[start : next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))]
    # Table 1 proper (the Realism table follows it).
    assert [line.split(" | ")[0] for line in table if line.startswith("| ")][1:] == [
        "| Logs",
        "| Raw data",
        "| Rule-based",
        "| CAT (N=1)",
        "| CAT (N=5)",
    ]


def test_episode_rows_follow_the_protocol(main_run, synthetic_bank):
    _, result = main_run
    rows = result.rows
    n_scenes = len(synthetic_bank.ids("test"))
    for method, rounds in (("raw", 1), ("rule", 1), ("cat1", 1), ("cat5", 5)):
        mine = [r for r in rows if r["method"] == method]
        assert len(mine) == n_scenes * 2 * rounds
        assert sum(r["final"] for r in mine) == n_scenes * 2
    for r in rows:
        # Success is a crash from frame 11 on; the opponent crash is a subset of it.
        assert r["attack_success"] == (r["first_crash_frame"] >= CURRENT_INDEX + 1)
        assert not r["adversary_crash"] or r["attack_success"]
        if r["method"] == "cat5":
            # Round k generates from the first rollout plus the k - 1 earlier rounds' (minus dropped ones).
            assert 1 <= r["n_buffered"] <= min(r["round"], 5)
            assert r["final"] == (r["round"] == 5)
        elif r["method"] != "raw":
            assert r["n_buffered"] == 1 and r["round"] == 1
    # The buffer holds the first rollout (the raw episode) and every earlier round's rollout with >= 10 future
    # frames (shorter ones are dropped), at most 5.
    raw = [r for r in rows if r["method"] == "raw"]
    kept = {(r["scenario_id"], r["agent"]): int(r["frames"] - CURRENT_INDEX >= 10) for r in raw}
    for (sid, agent), first in kept.items():
        rounds = sorted((r for r in rows if r["method"] == "cat5" and (r["scenario_id"], r["agent"]) == (sid, agent)),
                        key=lambda r: r["round"])  # fmt: skip
        expected = first
        for r in rounds:
            assert r["n_buffered"] == min(expected, 5)
            expected += int(r["frames"] - CURRENT_INDEX >= 10)
    plots = sorted(p for p in (result.out / "plots").glob("*.png") if p.name != "realism.png")  # one per scene
    assert len(plots) == n_scenes and plots[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_raw_against_replay_never_crashes(main_run):
    _, result = main_run
    raw = result.summary["methods"]["raw"]["agents"]["replay"]
    assert raw["attack_success_rate"] == 0.0 and raw["n"] > 0


def test_same_table_with_one_and_two_workers(main_run, synthetic_bank, tmp_path):
    config, result = main_run
    two = run_generation(
        synthetic_bank, tmp_path / "w2", GenerationConfig(**{**config.__dict__, "workers": 2, "plots": False}),
        progress=False,
    )  # fmt: skip
    assert without_wall_time(two.summary) == without_wall_time(result.summary)
    assert csv_without_wall_time(two.out / "episodes.csv") == csv_without_wall_time(result.out / "episodes.csv")


def test_resume_skips_done_work(synthetic_bank, tmp_path):
    out = tmp_path / "resume"
    config = GenerationConfig(methods=("raw", "rule"), seed=1, limit=1, **FAST)
    first: list = []
    run_generation(synthetic_bank, out, config, progress=False, on_task=first.append)
    assert len(first) == 2  # one scene x two agents
    # A torn write (an interrupted append) is cut, not parsed, and the units before it stay done.
    with open(out / RESULTS, "ab") as fh:
        fh.write(b'{"scene_id": "synth')
    again: list = []
    full = GenerationConfig(methods=("raw", "rule"), seed=1, **FAST)
    result = run_generation(synthetic_bank, out, full, progress=False, on_task=again.append)
    done_before = {(t[1], t[2]) for t in first}
    assert not done_before & {(t[1], t[2]) for t in again}
    assert len(again) == 2 * (len(synthetic_bank.ids("test")) - 1)
    records = load_records(out / RESULTS)
    keys = [(r["scene_id"], r["method"], r["agent"]) for r in records]
    assert len(keys) == len(set(keys)) == 2 * 2 * len(synthetic_bank.ids("test"))
    # Nothing left to do: a third run runs no task and gives the same figures.
    third: list = []
    again_result = run_generation(synthetic_bank, out, full, progress=False, on_task=third.append)
    assert third == []
    assert without_wall_time(again_result.summary) == without_wall_time(result.summary)


def test_a_folder_holds_one_seed(synthetic_bank, tmp_path):
    config = GenerationConfig(methods=("raw",), agents=("replay",), seed=0, limit=1)
    run_generation(synthetic_bank, tmp_path, config, progress=False)
    with pytest.raises(CatbenchError, match="seed"):
        run_generation(synthetic_bank, tmp_path, GenerationConfig(**{**config.__dict__, "seed": 1}), progress=False)


def test_unknown_names_fail_clearly(synthetic_bank, tmp_path):
    with pytest.raises(ValueError, match="unknown agent.*nobody"):
        run_generation(synthetic_bank, tmp_path, GenerationConfig(agents=("nobody",), methods=("raw",)))
    with pytest.raises(ValueError, match="unknown method.*cat7"):
        run_generation(synthetic_bank, tmp_path, GenerationConfig(agents=("replay",), methods=("cat7",)))


def test_run_prints_the_bank_then_the_table(synthetic_bank, capsys):
    from catbench.cli import main

    argv = ["run", "--bank", str(synthetic_bank.path), "--agents", "replay,idm", "--methods", "rule", "--quiet"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    # raw always runs: its episodes are the logged-traffic rollouts printed before the table.
    assert text.index("bank: synthetic bank") < text.index("rollouts (test split") < text.index("| Raw data")
    assert "| Rule-based |" in text and f"replay: {len(synthetic_bank.ids('test'))} episodes" in text
    # Then the small Table 2: the shipped policies, each in both settings.
    assert text.index("| Raw data") < text.index("| pretrained | log replay |") < text.index("| pretrained | safety")
    assert text.index("| pretrained | safety") < text.index("| closed_loop | log replay |")
    assert "not evaluated" not in text


def test_env_changes_reach_the_episodes(synthetic_bank, tmp_path):
    base = GenerationConfig(methods=("raw",), agents=("replay",), seed=0)
    default = run_generation(synthetic_bank, tmp_path / "a", base, progress=False).rows
    longer = GenerationConfig(**{**base.__dict__, "drive": {"terminate_on_arrival": False}})
    rows = run_generation(synthetic_bank, tmp_path / "b", longer, progress=False).rows
    # The replay ego arrives before frame 90 and stops there by default; without the arrival end it runs on.
    assert all(r["frames"] < 90 for r in default if r["is_success"])
    assert all(r["frames"] == 90 for r in rows)
    with pytest.raises(CatbenchError, match="drive"):
        run_generation(synthetic_bank, tmp_path / "a", longer, progress=False)


def test_a_shipped_policy_without_weights_is_a_note(synthetic_bank, monkeypatch, tmp_path):
    from catbench.cli.cmd_run import shipped_policies_table

    monkeypatch.setenv("CATBENCH_CLOSED_LOOP", str(tmp_path / "none.zip"))
    notes: list[str] = []
    table = shipped_policies_table(synthetic_bank, 0, 1, notes)
    assert "| pretrained | log replay |" in table and "closed_loop" not in table
    assert len(notes) == 1 and notes[0].startswith("policy 'closed_loop' not evaluated") and "none.zip" in notes[0]
