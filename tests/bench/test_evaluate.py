"""`evaluate` and `python -m catbench eval`: both settings per scene, the paper's metrics with their intervals,
the speed comparison, and clear errors for bad policies."""

from __future__ import annotations

import json

import pytest

from catbench.agents import get_agent
from catbench.bench.evaluate import SETTINGS, completion_interval, evaluate
from catbench.bench.stats import wilson_interval
from catbench.cli import main


@pytest.fixture(scope="module")
def replay_eval(synthetic_bank):
    return evaluate(get_agent("replay"), synthetic_bank, "test", seed=0, limit=2)


def test_every_scene_runs_in_both_settings(replay_eval, synthetic_bank):
    ids = synthetic_bank.ids("test")[:2]
    settings = [(e["scenario_id"], e["setting"]) for e in replay_eval.episodes]
    assert settings == [(i, s) for i in ids for s in SETTINGS]
    log = [e for e in replay_eval.episodes if e["setting"] == "log_replay"]
    attacked = [e for e in replay_eval.episodes if e["setting"] == "safety_critical"]
    assert not any(e["crash"] for e in log)  # the SDC's own log never hits logged traffic
    assert all(e["opponent"] for e in attacked)
    # Replay follows the log: its speed is the logged SDC's over the same frames.
    assert all(e["speed_ratio"] == pytest.approx(1.0, abs=0.05) for e in log)


def test_summary_rates_carry_wilson_intervals(replay_eval):
    for setting in SETTINGS:
        episodes = [e for e in replay_eval.episodes if e["setting"] == setting]
        s = replay_eval.summary[setting]
        k = sum(e["crash"] for e in episodes)
        assert s["n"] == len(episodes) and s["crash_rate"]["value"] == k / len(episodes)
        assert s["crash_rate"]["ci95"] == list(wilson_interval(k, len(episodes)))


def test_completion_interval_by_hand():
    low, high = completion_interval([0.2, 0.4, 0.6])  # mean 0.4, s = 0.2: 0.4 +- 1.96 * 0.2 / sqrt(3)
    assert (low, high) == pytest.approx((0.4 - 0.226318, 0.4 + 0.226318), abs=1e-5)
    assert completion_interval([0.9, 1.0, 1.0, 1.0])[1] == 1.0


def test_eval_cli_is_deterministic_and_writes_its_files(synthetic_bank, tmp_path, capsys):
    args = ["eval", "--agent", "replay", "--bank", str(synthetic_bank.path), "--limit", "2", "--json", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "episodes.csv").read_text() == (tmp_path / "b" / "episodes.csv").read_text()
    assert set(first["settings"]) == set(SETTINGS) and first["bank_sha256"] == synthetic_bank.sha256
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["settings"] == first["settings"]


@pytest.mark.parametrize("content", [None, b"not a zip at all", b"PK\x03\x04broken"])
def test_eval_refuses_a_missing_or_corrupt_policy(tmp_path, capsys, content):
    policy = tmp_path / "policy.zip"
    if content is not None:
        policy.write_bytes(content)
    assert main(["eval", "--policy", str(policy), "--json"]) == 2
    assert "--policy" in capsys.readouterr().err


def test_eval_needs_a_policy_or_an_agent(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "--json"])
    assert exit_.value.code == 2
    assert main(["eval", "--agent", "nope"]) == 2
    assert "--agent" in capsys.readouterr().err


def test_attack_summary_by_hand():
    from catbench.bench.evaluate import attack_summary

    rows = [  # 3 landed attacks (2 crashes), 2 fall-backs (no crash)
        {"attack_landed": True, "fallback": False, "crash": True, "attacked_trajectory": "policy"},
        {"attack_landed": True, "fallback": False, "crash": True, "attacked_trajectory": "policy"},
        {"attack_landed": True, "fallback": False, "crash": False, "attacked_trajectory": "policy"},
        {"attack_landed": False, "fallback": True, "crash": False, "attacked_trajectory": "logged"},
        {"attack_landed": False, "fallback": True, "crash": False, "attacked_trajectory": "policy"},
    ]
    s = attack_summary(rows)
    assert s["attack_landed_rate"]["value"] == pytest.approx(3 / 5)
    assert s["attack_landed_rate"]["ci95"] == list(wilson_interval(3, 5))
    assert s["crash_rate_landed"]["value"] == pytest.approx(2 / 3) and s["crash_rate_landed"]["n"] == 3
    assert s["crash_rate_fallback"]["value"] == 0.0 and s["crash_rate_fallback"]["ci95"] == list(wilson_interval(0, 2))
    assert s["n_attacked_logged"] == 1


def test_safety_critical_rows_say_what_they_attacked(replay_eval):
    sc = [e for e in replay_eval.episodes if e["setting"] == "safety_critical"]
    s = replay_eval.summary["safety_critical"]
    assert all(e["attacked_trajectory"] == "policy" and e["sc_round"] == 1 for e in sc)
    assert all(e["attack_landed"] == (not e["fallback"]) for e in sc)
    log = {e["scenario_id"]: e["frames"] for e in replay_eval.episodes if e["setting"] == "log_replay"}
    assert all(e["attacked_frames"] == min(80, log[e["scenario_id"]] - 10) for e in sc)
    assert s["attack_landed_rate"]["value"] == pytest.approx(sum(e["attack_landed"] for e in sc) / len(sc))
    assert s["n_attacked_logged"] == 0 and "attack_landed_rate" not in replay_eval.summary["log_replay"]


def test_sc_rounds_attacks_n_times_and_one_round_is_the_default(synthetic_bank, replay_eval):
    two = evaluate(get_agent("replay"), synthetic_bank, "test", seed=0, limit=2, sc_rounds=2)
    assert [e for e in two.episodes if e["setting"] == "log_replay"] == [
        e for e in replay_eval.episodes if e["setting"] == "log_replay"
    ]
    assert all(e["sc_round"] == 2 for e in two.episodes if e["setting"] == "safety_critical")
    with pytest.raises(Exception, match="sc-rounds"):
        evaluate(get_agent("replay"), synthetic_bank, "test", limit=1, sc_rounds=0)


def test_eval_cli_prints_the_attack_landed_rate_and_refuses_bad_rounds(synthetic_bank, capsys):
    args = ["eval", "--agent", "replay", "--bank", str(synthetic_bank.path), "--limit", "1", "--quiet"]
    assert main([*args, "--json"]) == 0
    sc = json.loads(capsys.readouterr().out)["settings"]["safety_critical"]
    assert {"attack_landed_rate", "crash_rate_landed", "crash_rate_fallback"} <= set(sc)
    with pytest.raises(SystemExit) as err:
        main([*args, "--sc-rounds", "0"])
    assert err.value.code == 2 and "--sc-rounds" in capsys.readouterr().err
