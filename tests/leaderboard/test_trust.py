"""Hostile and forged submission files: each is refused with the file and field named, never a traceback; and the
actor-only policy export that lets the Table-2 runs ship in the repository."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from catbench.cli import main
from catbench.leaderboard.board import _md_cell, default_root
from catbench.leaderboard.checks import check_file
from catbench.leaderboard.digest import digest
from catbench.leaderboard.schema import SUBMISSION, dump

ROOT = default_root()
VERIFIED = sorted(p for p in (ROOT / "submissions").glob("*/synthetic-*.json") if '"verified"' in p.read_text())


@pytest.fixture(scope="module")
def synthetic():
    from catbench.scenario.default import synthetic_bank

    return [synthetic_bank(quiet=True).bank]


def _entry(name: str) -> dict:
    return json.loads(next((ROOT / "submissions").glob(f"*/{name}.json")).read_text())


def _problems(data: dict | str, tmp_path: Path, banks) -> list[str]:
    path = tmp_path / "entry.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return [str(p) for p in check_file(path, banks)[1]]


def test_a_committed_verified_entry_validates_and_is_tied_to_its_content(synthetic, tmp_path):
    assert VERIFIED, "no synthetic entry is verified"
    data = json.loads(VERIFIED[0].read_text())
    assert _problems(data, tmp_path, synthetic) == []
    row = next(i for i, e in enumerate(data["episodes"]) if e.get("crashed_with"))
    data["episodes"][row]["crashed_with"] = "999999"  # no aggregate reads it: only the digest sees the edit
    assert any(p.startswith("$.verification.digest: does not match") for p in _problems(data, tmp_path, synthetic))


def test_a_forged_record_with_a_correct_digest_names_no_real_commit(synthetic, tmp_path):
    data = json.loads(VERIFIED[0].read_text())
    sub = SUBMISSION.validate_json(json.dumps({**data, "status": "self-reported", "verification": None}))
    scope = {"date_utc": "2026-01-01T00:00:00Z", "machine": "trust me", "git_sha": "0" * 40, "dirty": False,
             "weights_sha256": dict(sub.artifacts.weights_sha256), "scenes": 8, "seeds": [0], "n_episodes": 24,
             "n_identical": 24}  # fmt: skip
    data["verification"] = {"digest": digest(sub, scope), **scope}
    assert _problems(data, tmp_path, synthetic) == [f"$.verification.git_sha: {'0' * 40} is not a commit of this "
                                                    "repository"]  # fmt: skip


def test_episode_rows_must_agree_with_each_other(synthetic, tmp_path):
    data = _entry("synthetic-raw")
    data["status"], data["verification"] = "self-reported", None
    row = next(i for i, e in enumerate(data["episodes"]) if not e["attack_success"] and e["agent"] == "idm")
    data["episodes"][row].update(attack_success=True, first_crash_frame=-1, crashed_with="")
    sub = SUBMISSION.validate_json(json.dumps(data))  # aggregates recomputed, so only the row check can see it
    from catbench.leaderboard import aggregate

    data["metrics"] = aggregate.generator_metrics(aggregate.frame(sub.episodes), list(sub.metrics.agents),
                                                      data["metrics"].get("realism"))
    problems = _problems(data, tmp_path, synthetic)
    assert problems == [f"$.episodes[{row}].attack_success: True, but first_crash_frame is -1 (success: an ego crash "
                        "at frame >= 11)"]  # fmt: skip


@pytest.mark.parametrize(("path", "message"), [
    ("../../../../etc/passwd", "is not a path inside the repository"),
    ("/etc/passwd", "is not a path inside the repository"),
    ("assets/agents/nowhere/policy.zip", "does not exist in the repository"),
    ("assets/agents/pretrained/policy.zip", "has sha256 2a2f832aa989…"),
])  # fmt: skip
def test_policy_paths_stay_in_the_repository_and_exist(path, message, tmp_path):
    data = {**_entry("table2-closed_loop"), "status": "self-reported", "verification": None}  # edited: unverified
    data["method"]["parameters"]["policy_files"]["1"]["path"] = path
    problems = _problems(data, tmp_path, None)
    assert len(problems) == 1 and problems[0].startswith("$.method.parameters.policy_files.1.path: ")
    assert message in problems[0]


def test_an_agent_that_is_a_missing_file_is_a_problem_not_a_traceback(synthetic, tmp_path):
    data = _entry("synthetic-idm")
    data["method"]["parameters"]["agent"] = "missing.zip"
    assert any(p.startswith("$.method.parameters.agent: 'missing.zip' is not a registered agent")
               for p in _problems(data, tmp_path, synthetic))  # fmt: skip


@pytest.mark.parametrize("text", ["two\nlines", "<img src=x onerror=alert(1)>"])
def test_descriptions_are_one_line_of_plain_text(text, synthetic, tmp_path):
    data = _entry("synthetic-idm")
    data["method"]["description"] = text
    assert any(p.startswith("$.method.description: String should match") for p in _problems(data, tmp_path, None))
    assert _md_cell("a\nb | <i>") == "a b \\| &lt;i&gt;"


def test_nan_is_refused(tmp_path):
    text = json.dumps(_entry("synthetic-idm")).replace('"mean_speed_ratio": {"mean": ', '"mean_speed_ratio": '
                                                       '{"mean": NaN, "x": ', 1)  # fmt: skip
    assert any("$.metrics" in p for p in _problems(text, tmp_path, None))


@pytest.mark.parametrize(("content", "message"), [
    ("[" * 100_000, "nested too deeply"),
    (" " * 2_000_001, "over the 1 MB limit"),
    (None, "cannot read"),
])  # fmt: skip
def test_unreadable_input_exits_2_naming_the_file(content, message, tmp_path, capsys):
    path = tmp_path / "hostile.json"
    if content is not None:
        path.write_text(content)
    assert main(["leaderboard", "validate", str(path), "--max-mb", "1"]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}: " in err and message in err and "Traceback" not in err


def test_printed_problems_are_capped(tmp_path, capsys):
    data = _entry("synthetic-idm")
    for e in data["episodes"]:
        e["seed"] = 7
    path = tmp_path / "many.json"
    path.write_text(json.dumps(data))
    assert main(["leaderboard", "validate", str(path)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 51 and lines[-1].startswith(f"{path}: $: ... and ") and "more problems" in lines[-1]


def test_verify_names_the_seeds_it_cannot_rerun():
    from catbench.leaderboard.policy import _agents

    sub = SUBMISSION.validate_json(json.dumps(_entry("table2-closed_loop")))
    agents, skipped = _agents(sub)
    assert list(agents) == [0, 3, 4] and [s.split(":")[0] for s in skipped] == ["seed 1", "seed 2"]
    assert all("is not shipped" in s for s in skipped)


def test_submit_validates_and_refuses_to_overwrite(tmp_path, capsys):
    from catbench.cli.cmd_leaderboard import _write_checked
    from catbench.errors import CatbenchError

    sub = SUBMISSION.validate_json(json.dumps(_entry("table2-closed_loop")))
    banks = None
    (tmp_path / "table2-closed_loop.json").write_text(dump(sub))
    with pytest.raises(CatbenchError, match="exists .*--force"):
        _write_checked(sub, tmp_path, banks, force=False)
    assert _write_checked(sub, tmp_path, banks, force=True).read_text() == dump(sub)
    bad = sub.model_copy(update={"seeds": [0, 1, 2, 3, 4, 5]})
    with pytest.raises(CatbenchError, match=r"would not validate:\n.*policy_files: no entry for seed 5"):
        _write_checked(bad, tmp_path / "new", banks, force=False)
    assert not (tmp_path / "new").exists()


def test_the_actor_only_export_acts_identically(tmp_path):
    from catbench.agents.rl import TD3Agent, shipped_path

    out = tmp_path / "actor.zip"
    assert main(["leaderboard", "export-actor", "--policy", str(shipped_path("closed_loop")), "--out", str(out)]) == 0
    first = out.read_bytes()
    main(["leaderboard", "export-actor", "--policy", str(shipped_path("closed_loop")), "--out", str(out)])
    assert out.read_bytes() == first and len(first) < 400_000  # deterministic; about 0.33 MB at 256-256
    full, actor = TD3Agent(shipped_path("closed_loop")), TD3Agent(out)
    obs = np.random.default_rng(0).normal(size=(256, full.obs_dim)).astype(np.float32)
    assert np.array_equal(full.deterministic_actions(obs), actor.deterministic_actions(obs))
    assert main(["leaderboard", "export-actor", "--policy", str(tmp_path / "none.zip"), "--out", str(out)]) == 2


def test_shipped_table2_actors_match_their_records():
    import hashlib

    tables = ("table2", "table2_long", "table2_release")
    runs = sorted(r for t in tables for r in (ROOT / "results" / t).glob("runs/*/actor.json"))
    assert {r.parts[-4] for r in runs} >= {"table2", "table2_long"}
    for record in runs:
        meta = json.loads(record.read_text())
        assert hashlib.sha256((record.parent / "actor.zip").read_bytes()).hexdigest() == meta["actor_sha256"]
        summary = json.loads((record.parent / "eval" / "summary.json").read_text())
        assert summary["policy_sha256"] == meta["source_sha256"]


SEEN = {
    "description": lambda d: d["method"].update(description="The best generator"),
    "authors": lambda d: d["method"].update(authors=["Someone Else"]),
    "url": lambda d: d["method"].update(url="https://example.org"),
    "created_utc": lambda d: d.update(created_utc="2020-01-01T00:00:00Z"),
    "environment": lambda d: d["environment"].update(cpu="a faster CPU"),
    "machine": lambda d: d["verification"].update(machine="a faster CPU"),
    "date_utc": lambda d: d["verification"].update(date_utc="2020-01-01T00:00:00Z"),
    "n_identical": lambda d: d["verification"].update(n_identical=d["verification"]["n_identical"] - 1),
    "gen_time_s": lambda d: [e.update(gen_time_s=e["gen_time_s"] / 1000) for e in d["episodes"]],
}  # fmt: skip


@pytest.mark.parametrize("field", sorted(SEEN))
def test_the_digest_covers_everything_a_reader_sees(field, synthetic, tmp_path):
    data = _entry("synthetic-cat1")
    assert data["status"] == "verified" and _problems(data, tmp_path, synthetic) == []
    SEEN[field](data)
    if field == "gen_time_s":  # the aggregates recomputed, as a forger would: only the digest sees it
        from catbench.leaderboard import aggregate

        sub = SUBMISSION.validate_json(json.dumps({**data, "status": "self-reported", "verification": None}))
        data["metrics"] = aggregate.generator_metrics(aggregate.frame(sub.episodes), list(sub.metrics.agents),
                                                      data["metrics"].get("realism"))
    assert [p for p in _problems(data, tmp_path, synthetic) if not p.startswith("$.verification.digest")] == []
    assert any(p.startswith("$.verification.digest: does not match") for p in _problems(data, tmp_path, synthetic))
