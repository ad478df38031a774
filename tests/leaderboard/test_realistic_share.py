"""The generator track's realistic share: submitted from a real (small) generation run's per-plan verdicts,
recomputed by `validate` from the episodes (a forged share or verdict refused at its JSON path), shown on the
board; an entry without verdicts validates as before."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from catbench.bench.generation import GenerationConfig, run_generation
from catbench.leaderboard import aggregate
from catbench.leaderboard.checks import check_file
from catbench.leaderboard.schema import dump
from catbench.leaderboard.submit import generator_submissions


@pytest.fixture(scope="module")
def entry(synthetic_bank, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("lb-realistic") / "gen"
    run_generation(synthetic_bank, out, GenerationConfig(agents=("replay", "idm"), methods=("rule",), seed=1,
                                                         workers=1), progress=False)  # fmt: skip
    return json.loads(dump(generator_submissions(out, "test-rule", {})[0]))


def problems_of(data: dict, tmp_path: Path, banks) -> list[str]:
    path = tmp_path / "entry.json"
    path.write_text(json.dumps(data))
    return [str(p) for p in check_file(path, banks)[1]]


def test_share_by_hand():
    rows = [{"agent": "idm", "attack_success": True, "adversary_crash": True, "route_completion": 1.0,
             "feasible": True, "offroad": False, "n_removed": 0, "gen_time_s": 1.0, "rounds": 1,
             "realistic": r} for r in (True, True, False, True)]  # fmt: skip
    share = aggregate.generator_metrics(aggregate.frame(rows), ["idm"])["realistic_share"]
    # 3 of 4: Wilson 95 % [0.3006, 0.9544].
    assert share["share"] == 0.75 and (share["k"], share["n"]) == (3, 4)
    assert share["ci95"] == pytest.approx([0.3006, 0.9544], abs=1e-4)
    rows[0]["realistic"] = None
    assert "realistic_share" not in aggregate.generator_metrics(aggregate.frame(rows), ["idm"])


def test_entry_carries_and_validate_recomputes_the_share(entry, synthetic_bank, tmp_path):
    share = entry["metrics"]["realistic_share"]
    flags = [e["realistic"] for e in entry["episodes"]]
    assert share["n"] == len(flags) and share["k"] == sum(flags)
    assert problems_of(entry, tmp_path, [synthetic_bank]) == []
    forged = copy.deepcopy(entry)
    forged["metrics"]["realistic_share"]["share"] = 1.0 if share["share"] < 1.0 else 0.0
    assert any(p.startswith("$.metrics.realistic_share.share:") for p in problems_of(forged, tmp_path,
                                                                                     [synthetic_bank]))  # fmt: skip
    flipped = copy.deepcopy(entry)
    flipped["episodes"][0]["realistic"] = not flipped["episodes"][0]["realistic"]
    assert any("realistic_share" in p for p in problems_of(flipped, tmp_path, [synthetic_bank]))


def test_an_entry_without_verdicts_validates(entry, synthetic_bank, tmp_path):
    old = copy.deepcopy(entry)
    del old["metrics"]["realistic_share"]
    for e in old["episodes"]:
        del e["realistic"]
    assert problems_of(old, tmp_path, [synthetic_bank]) == []


def test_board_shows_the_share(entry):
    from catbench.leaderboard.board import generator_frame
    from catbench.leaderboard.schema import GeneratorSubmission

    frame = generator_frame([GeneratorSubmission.model_validate_json(json.dumps(entry))], {})
    share = entry["metrics"]["realistic_share"]
    assert frame["Realistic plans"].iloc[0].startswith(f"{100 * share['share']:.1f}")
