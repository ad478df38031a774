"""The committed leaderboard: its schema file, its submissions (valid, reproducible), its rendered board, and
`load_episodes`' typed columns."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from catbench.bench import load_episodes
from catbench.leaderboard.board import default_root, render_board
from catbench.leaderboard.checks import check_file
from catbench.leaderboard.schema import schema_text
from catbench.leaderboard.verify import verify_file
from catbench.scenario.types import ScenarioError

ROOT = default_root()
SUBMISSIONS = sorted((ROOT / "submissions").glob("*/*.json"))


@pytest.fixture(scope="module")
def banks(request):
    """The built-in synthetic bank, and the WOMD bank when committed entries ran on it (the WOMD Table-1 entries)."""
    from catbench.scenario.default import synthetic_bank

    out = [synthetic_bank(quiet=True).bank]
    if any(p.name.startswith("womd-") for p in SUBMISSIONS):
        out.append(request.getfixturevalue("womd_bank"))
    return out


def test_schema_json_is_the_models_export():
    assert (ROOT / "schema.json").read_text() == schema_text()


def test_there_are_committed_submissions():
    assert {p.parent.name for p in SUBMISSIONS} >= {"generator"}


@pytest.mark.parametrize("path", SUBMISSIONS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_committed_submission_validates(path, banks):
    _, problems = check_file(path, banks)
    assert problems == []


@pytest.fixture(scope="module")
def synthetic():
    from catbench.scenario.default import synthetic_bank

    return [synthetic_bank(quiet=True).bank]


def test_render_reproduces_the_committed_board(synthetic, tmp_path):
    """Without the WOMD scenes too: their entries are checked in full but for their scene coverage."""
    banks = synthetic
    assert render_board(ROOT, banks, check=True) == []
    copy = tmp_path / "board"
    shutil.copytree(ROOT, copy)
    (copy / "README.md").unlink()
    render_board(copy, banks)
    assert (copy / "README.md").read_bytes() == (ROOT / "README.md").read_bytes()
    assert (copy / "index.html").read_bytes() == (ROOT / "index.html").read_bytes()
    page = (copy / "index.html").read_text()
    assert "<table>" in page and 'src="http' not in page and "<link" not in page  # no external assets
    assert '<meta name="viewport"' in page and '<a href="submissions/generator/synthetic-rule.json">' in page
    board = (copy / "README.md").read_text()
    assert "[synthetic-rule](submissions/generator/synthetic-rule.json)" in board
    assert "| 91 / 86 / 69 % |" in board  # the paper's Table-1 figures beside womd-cat5


def test_render_refuses_an_invalid_submission(synthetic, tmp_path):
    banks = synthetic
    copy = tmp_path / "board"
    shutil.copytree(ROOT, copy)
    path = sorted((copy / "submissions" / "generator").glob("*.json"))[0]
    data = json.loads(path.read_text())
    data["metrics"]["feasible_rate"] = 0.123
    path.write_text(json.dumps(data))
    with pytest.raises(ScenarioError, match=r"\$\.metrics\.feasible_rate"):
        render_board(copy, banks)


@pytest.mark.parametrize("name", ["synthetic-rule", "synthetic-cat5"])
def test_verify_reproduces_committed_episodes(name, banks):
    report = verify_file(ROOT / "submissions" / "generator" / f"{name}.json", banks, limit=2)
    assert report.n_episodes == 2 * 3  # two scenes, three reference agents
    assert report.n_identical == report.n_episodes, report.differing
    assert report.agrees


def test_verify_lists_a_differing_episode(banks, tmp_path):
    path = tmp_path / "synthetic-rule.json"
    data = json.loads((ROOT / "submissions" / "generator" / "synthetic-rule.json").read_text())
    data["episodes"][0]["crashed_with"] = "not-an-agent"  # an outcome no aggregate reads
    data["status"], data["verification"] = "self-reported", None
    path.write_text(json.dumps(data))
    report = verify_file(path, banks, limit=1)
    assert report.n_identical == report.n_episodes - 1
    assert len(report.differing) == 1 and "crashed_with 'not-an-agent'" in report.differing[0]
    assert not report.agrees  # 2 of 3 identical is under 99 %


def test_load_episodes_types_the_columns(tmp_path):
    src = tmp_path / "episodes.csv"
    src.write_text(
        "scenario_id,agent,method,round,final,attack_success,crashed_with,route_completion,opponent,extra\n"
        "s-1,idm,cat5,5,True,False,,0.5,0042,7\n"
        "s-2,replay,cat5,5,True,True,12;13,1,7,8\n"
    )
    frame = load_episodes(tmp_path)
    assert frame["final"].dtype == bool and frame["attack_success"].tolist() == [False, True]
    assert frame["round"].dtype == "int64" and frame["route_completion"].tolist() == [0.5, 1.0]
    assert frame["crashed_with"].tolist() == ["", "12;13"]  # empty stays a string, not NaN
    assert frame["opponent"].tolist() == ["0042", "7"]  # track ids keep their text
    assert frame["extra"].tolist() == [7, 8]  # an undeclared column keeps pandas' inference
    src.write_text("scenario_id,final\ns-1,maybe\n")
    with pytest.raises(ScenarioError, match="row 1, column 'final'"):
        load_episodes(src)
    with pytest.raises(ScenarioError, match="no episode table"):
        load_episodes(Path(tmp_path / "nowhere"))


def test_ranks_tie_where_intervals_overlap():
    from catbench.leaderboard.board import tied_ranks

    # Crash-rate intervals (lower is better): A [10, 20], B [15, 30], C [25, 40], D [45, 50].
    # A: nothing wholly below -> 1; B: nothing wholly below 15 -> 1; C: A's 20 < 25 -> 2; D: A, B, C -> 4.
    assert tied_ranks([0.10, 0.15, 0.25, 0.45], [0.20, 0.30, 0.40, 0.50]) == ["1=", "1=", "2", "4"]
    assert tied_ranks([0.1, 0.3], [0.2, 0.4]) == ["1", "2"]  # disjoint intervals keep their order
