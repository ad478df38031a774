"""`leaderboard reverify` decides the status from the project's own re-run, whatever the file claims: each forgery
of issue 29 is refused or shown as self-reported / partly verified, never verified (synthetic entries, so that the
test needs no data; `.ci/run` re-verifies the WOMD entries themselves)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from catbench.leaderboard import aggregate
from catbench.leaderboard.board import default_root
from catbench.leaderboard.common import AggregateCheck, VerifyReport
from catbench.leaderboard.reverify import _status, audit_sample, catch_probability, reverify

ROOT = default_root()


@pytest.fixture(scope="module")
def synthetic():
    from catbench.scenario.default import synthetic_bank

    return [synthetic_bank(quiet=True).bank]


def _root(tmp_path: Path, entries: dict[str, dict]) -> Path:
    """A leaderboard folder holding each entry renamed `name` (a file is named after its method)."""
    for name, data in entries.items():
        track = data["track"]
        (tmp_path / "submissions" / track).mkdir(parents=True, exist_ok=True)
        renamed = {**data, "method": {**data["method"], "name": name}}
        (tmp_path / "submissions" / track / f"{name}.json").write_text(json.dumps(renamed))
    return tmp_path


def _entry(name: str) -> dict:
    return json.loads(next((ROOT / "submissions").glob(f"*/{name}.json")).read_text())


def _self_reported(data: dict) -> dict:
    """The entry as a submitter could write it: any claim of verification removed or kept makes no difference."""
    return {**data, "status": "self-reported", "verification": None}


def _flip_policy_crash(data: dict) -> dict:
    """Flip the crash of the last scene's log-replay row (a crash is no success) and recompute every aggregate."""
    episodes = [dict(e) for e in data["episodes"]]
    i = max(k for k, e in enumerate(episodes) if e["setting"] == "log_replay")
    episodes[i]["crash"] = not episodes[i]["crash"]
    episodes[i]["is_success"] = bool(episodes[i]["is_success"] and not episodes[i]["crash"])
    return {**data, "episodes": episodes, "metrics": aggregate.policy_metrics(aggregate.frame(episodes))}


def test_the_audit_draw_and_its_odds():
    ids = [f"s{i}" for i in range(98)]
    a = audit_sample(ids, 0.25, np.random.default_rng(1))
    assert len(a) == 24 and a == sorted(a, key=ids.index) and a != audit_sample(ids, 0.25, np.random.default_rng(2))
    # 1 - C(93, 24) / C(98, 24) for 5 forged scenes: by hand, 1 - prod_{k=0..4} (74 - k) / (98 - k).
    assert catch_probability(98, 24, 5) == pytest.approx(1 - math.prod((74 - k) / (98 - k) for k in range(5)))
    assert catch_probability(98, 98, 1) == 1.0 and catch_probability(98, 24, 0) == 0.0


def test_a_seed_without_its_policy_file_is_never_plain_verified():
    same = VerifyReport(Path("x"), 10, 10, seeds=[0, 3])
    assert _status(same, 5) == "partly verified (2 of 5 seeds)" and _status(same, 2) == "verified"
    off = VerifyReport(Path("x"), 10, 9, seeds=[0])
    assert _status(off, 1) == "DISAGREES"  # one differing episode is enough: the kernels are pinned
    outside = VerifyReport(Path("x"), 10, 10, [], [AggregateCheck("crash_rate (log_replay)", 0.5, 0.9, (0.2, 0.8))])
    assert _status(outside, 1) == "DISAGREES"
    slow = VerifyReport(Path("x"), 10, 10, [], [AggregateCheck("generation time per call (s)", 0.1, 9.0, (0, 1))])
    assert _status(slow, 1) == "verified"  # a wall time is reported, not an outcome


def test_forged_rows_are_caught_whatever_the_file_claims(synthetic, tmp_path):
    genuine = _entry("synthetic-replay")
    forged = _flip_policy_crash(genuine)
    promoted = {**forged, "status": genuine["status"], "verification": genuine["verification"]}  # a copied record
    root = _root(tmp_path, {"genuine": _self_reported(genuine), "forged": _self_reported(forged),
                            "promoted": promoted})  # fmt: skip
    results = {r.path.stem: r for r in reverify(root, synthetic, None, 0, progress=lambda _: None)}
    assert results["genuine"].status == "verified"  # self-reported in the file, verified by the re-run
    assert results["forged"].status == "DISAGREES" and results["forged"].n_identical == results["forged"].n_episodes - 1
    assert results["promoted"].status in ("DISAGREES", "INVALID")  # its copied record no longer matches either


def test_forged_generator_rows_outside_the_first_scenes_are_caught(synthetic, tmp_path):
    data = _entry("synthetic-raw")
    episodes = [dict(e) for e in data["episodes"]]
    last = max(k for k, e in enumerate(episodes) if e["agent"] == "idm" and e["attack_success"])
    episodes[last].update(attack_success=False, adversary_crash=False, first_crash_frame=-1, crashed_with="")
    metrics = aggregate.generator_metrics(aggregate.frame(episodes), list(data["metrics"]["agents"]),
                                          data["metrics"].get("realism"))
    root = _root(tmp_path, {"forged": _self_reported({**data, "episodes": episodes, "metrics": metrics})})
    (result,) = reverify(root, synthetic, None, 0, progress=lambda _: None)
    assert result.status == "DISAGREES" and result.n_identical == result.n_episodes - 1


def test_an_edited_description_or_unknown_generator_is_invalid(synthetic, tmp_path):
    data = _entry("synthetic-raw")
    named = {**data, "method": {**data["method"], "parameters": {**data["method"]["parameters"],
                                                                "generator": "os:system"}}}  # fmt: skip
    root = _root(tmp_path, {"named": named})
    (result,) = reverify(root, synthetic, None, 0, progress=lambda _: None)
    assert result.status == "INVALID" and result.problems
    shutil.rmtree(root / "submissions")


def test_the_board_shows_the_projects_status_only_for_the_file_it_re_ran(tmp_path):
    from catbench.leaderboard.reverify import EntryResult, shown_status, status_record, write_status

    entry = tmp_path / "submissions" / "policy" / "a.json"
    entry.parent.mkdir(parents=True)
    entry.write_text('{"x": 1}')
    assert shown_status(tmp_path, "a", entry) == "self-reported"  # no status.json: nothing re-ran it
    write_status(tmp_path, status_record([EntryResult(entry, "a", "verified", [0], 1, 8, 16, 16)], 0, None))
    assert shown_status(tmp_path, "a", entry) == "verified"
    entry.write_text('{"x": 2}')  # edited after the re-run (a new description, a promoted status, ...)
    assert shown_status(tmp_path, "a", entry) == "self-reported"
    assert shown_status(tmp_path, "b", entry) == "self-reported"
