"""`leaderboard validate`: the schema and the consistency checks, each rejection naming its JSON path.

The submission under test comes from a real (small) generation run on the synthetic bank; each case breaks one
thing in a copy and expects the problem at the path the issue names."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from catbench.bench.generation import GenerationConfig, run_generation
from catbench.cli import main
from catbench.leaderboard import aggregate
from catbench.leaderboard.checks import check_file, json_path
from catbench.leaderboard.schema import dump
from catbench.leaderboard.submit import generator_submissions

AGENTS = ("replay", "idm")


@pytest.fixture(scope="module")
def run_dir(synthetic_bank, tmp_path_factory) -> Path:
    """raw and rule against replay and IDM on the whole synthetic test split (no prior needed)."""
    out = tmp_path_factory.mktemp("lb") / "gen"
    config = GenerationConfig(agents=AGENTS, methods=("raw", "rule"), seed=1, workers=1)
    run_generation(synthetic_bank, out, config, progress=False)
    return out


@pytest.fixture(scope="module")
def submission(run_dir) -> dict:
    subs = generator_submissions(run_dir, "test-{method}", {"authors": ["A. Tester"]})
    return json.loads(dump(next(s for s in subs if s.method.name == "test-rule")))


def problems_of(data: dict, tmp_path: Path, banks) -> list[str]:
    path = tmp_path / "entry.json"
    path.write_text(json.dumps(data))
    _, problems = check_file(path, banks)
    return [str(p) for p in problems]


def test_a_fresh_submission_is_valid_and_matches_the_run(submission, run_dir, synthetic_bank, tmp_path):
    assert problems_of(submission, tmp_path, [synthetic_bank]) == []
    summary = json.loads((run_dir / "summary.json").read_text())
    for agent in AGENTS:
        ours = submission["metrics"]["agents"][agent]
        theirs = summary["methods"]["rule"]["agents"][agent]
        assert ours["attack_success_rate"] == pytest.approx(theirs["attack_success_rate"])
        assert ours["n"] == theirs["n"] == len(synthetic_bank.ids("test"))
    assert submission["benchmark"]["bank_sha256"] == synthetic_bank.sha256
    assert submission["status"] == "self-reported"


def _break(data: dict, how) -> dict:
    data = copy.deepcopy(data)
    how(data)
    return data


def _flip_first_success(d: dict) -> None:
    d["episodes"][0]["attack_success"] = not d["episodes"][0]["attack_success"]
    d["episodes"][0]["adversary_crash"] = False


CASES = {
    "missing field": (lambda d: d.pop("created_utc"), "$.created_utc: Field required"),
    "wrong type": (lambda d: d["metrics"]["agents"]["idm"].update(n="8"), "$.metrics.agents.idm.n: Input should be"),
    "unknown track": (lambda d: d.update(track="driver"), "$.track: Input tag 'driver'"),
    "unknown field": (lambda d: d["method"].update(color="red"), "$.method.color: Extra inputs are not permitted"),
    "rate above 1": (lambda d: d["metrics"].update(feasible_rate=1.5), "$.metrics.feasible_rate: Input should be less"),
    "negative rate": (lambda d: d["metrics"].update(offroad_rate=-0.1), "$.metrics.offroad_rate: Input should be"),
    "aggregate": (_flip_first_success, "$.metrics.agents.replay.attack_success_rate: "),
    "duplicated scenario": (lambda d: d["episodes"].append(d["episodes"][0]), "].scenario_id: duplicated"),
    "missing scenario": (lambda d: d["episodes"].pop(), "$.episodes: scenario "),
    "other bank": (lambda d: d["benchmark"].update(bank_sha256="0" * 64), "$.benchmark.bank_sha256: 000000000000"),
    "verified without record": (lambda d: d.update(status="verified"), "$.verification: status 'verified'"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_validate_rejects_with_the_json_path(case, submission, synthetic_bank, tmp_path):
    how, expected = CASES[case]
    problems = problems_of(_break(submission, how), tmp_path, [synthetic_bank])
    assert any(expected in p for p in problems), problems


def test_an_aggregate_mismatch_says_both_values(submission, synthetic_bank, tmp_path):
    data = _break(submission, _flip_first_success)
    first = data["episodes"][0]
    n = len(synthetic_bank.ids("test"))
    claimed = submission["metrics"]["agents"][first["agent"]]["attack_success_rate"]
    recomputed = claimed + (1 / n if first["attack_success"] else -1 / n)
    problems = problems_of(data, tmp_path, [synthetic_bank])
    line = next(p for p in problems if p.startswith(f"$.metrics.agents.{first['agent']}.attack_success_rate"))
    assert f"{claimed!r}" in line and f"{recomputed:.6f}"[:6] in line


def test_generator_metrics_by_hand():
    rows = [
        dict(agent="idm", attack_success=True, adversary_crash=True, feasible=True, offroad=False, n_removed=1,
             route_completion=0.5, gen_time_s=0.3, rounds=5),
        dict(agent="idm", attack_success=False, adversary_crash=False, feasible=False, offroad=True, n_removed=0,
             route_completion=1.0, gen_time_s=0.2, rounds=5),
        dict(agent="replay", attack_success=True, adversary_crash=False, feasible=True, offroad=False, n_removed=0,
             route_completion=0.25, gen_time_s=0.1, rounds=5),
    ]  # fmt: skip
    m = aggregate.generator_metrics(aggregate.frame(rows), ["replay", "idm"])
    assert m["agents"]["idm"]["attack_success_rate"] == 0.5
    assert m["agents"]["replay"]["adversary_crash_rate"] == 0.0
    assert m["agents"]["idm"]["route_completion"] == 0.75
    assert m["feasible_rate"] == pytest.approx(2 / 3) and m["offroad_rate"] == pytest.approx(1 / 3)
    assert m["vehicles_removed_mean"] == pytest.approx(1 / 3)
    assert m["gen_time_per_call_s"] == pytest.approx(0.6 / 15)  # 0.6 s over 15 generate calls
    assert m["gen_time_per_scene_s"] == pytest.approx(0.2)
    # Wilson 95 % for 1 of 2 (z^2 = 3.8415): centre (0.5 + 3.8415/4) / 2.9207 = 0.5,
    # half 1.96 / 2.9207 * sqrt(0.25/2 + 3.8415/16) = 0.6711 * 0.6042 = 0.4055
    low, high = m["agents"]["idm"]["attack_success_ci95"]
    assert low == pytest.approx(0.0945, abs=1e-3) and high == pytest.approx(0.9055, abs=1e-3)


def test_json_paths():
    assert json_path(["metrics", "agents", "idm", "n"]) == "$.metrics.agents.idm.n"
    assert json_path(["episodes", 3, "seed"]) == "$.episodes[3].seed"
    assert json_path(["environment", "stable-baselines3"]) == "$.environment.stable-baselines3"
    assert json_path(["metrics", "per_seed", "0 1"]) == '$.metrics.per_seed["0 1"]'


def test_validate_cli_exit_codes(submission, synthetic_bank, tmp_path, capsys):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps(submission))
    bad.write_text(json.dumps(_break(submission, lambda d: d["metrics"].update(feasible_rate=2.0))))
    assert main(["leaderboard", "validate", str(good), "--bank", str(synthetic_bank.path)]) == 0
    assert main(["leaderboard", "validate", str(good), str(bad), "--bank", str(synthetic_bank.path)]) == 1
    out = capsys.readouterr().out
    assert f"{bad}: $.metrics.feasible_rate:" in out and f"{good}: ok" in out
    bad.write_text("{not json")
    assert main(["leaderboard", "validate", str(bad), "--bank", str(synthetic_bank.path)]) == 1
    assert "$: invalid JSON" in capsys.readouterr().out


def test_submit_needs_a_method_placeholder_for_several_methods(run_dir, tmp_path, capsys):
    assert main(["leaderboard", "submit", "--results", str(run_dir), "--name", "x", "--out", str(tmp_path)]) == 2
    assert "{method}" in capsys.readouterr().err
    assert main(["leaderboard", "submit", "--results", str(tmp_path), "--name", "x-{method}"]) == 2


def test_banks_keep_the_order_they_are_named_in(synthetic_bank):
    # `cross` runs on the first named bank: naming the default bank first must keep it first.
    from catbench.cli.cmd_leaderboard import resolve_banks
    from catbench.scenario.default import synthetic_bank as default_bank

    default, small = default_bank(quiet=True).bank.sha256, synthetic_bank.sha256
    assert [b.sha256 for b in resolve_banks([str(synthetic_bank.path)])] == [small, default]
    named = resolve_banks([str(default_bank(quiet=True).bank.path), str(synthetic_bank.path)])
    assert [b.sha256 for b in named] == [default, small]
