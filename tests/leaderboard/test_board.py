"""The committed leaderboard: its schema file, its submissions (valid, reproducible), its rendered board, and
`load_episodes`' typed columns."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from catbench.bench import load_episodes
from catbench.errors import CatbenchError
from catbench.leaderboard.board import default_root, render_board
from catbench.leaderboard.checks import check_file
from catbench.leaderboard.schema import schema_text
from catbench.leaderboard.verify import verify_file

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


def test_each_committed_submission_is_filed_under_its_track():
    tracks = {p: json.loads(p.read_text())["track"] for p in SUBMISSIONS}
    assert {p: p.parent.name for p in SUBMISSIONS} == tracks and set(tracks.values()) == {"generator", "policy"}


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
    with pytest.raises(CatbenchError, match=r"\$\.metrics\.feasible_rate"):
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
    with pytest.raises(CatbenchError, match="row 1, column 'final'"):
        load_episodes(src)
    with pytest.raises(CatbenchError, match="no episode table"):
        load_episodes(Path(tmp_path / "nowhere"))


def test_ranks_tie_where_intervals_overlap():
    from catbench.leaderboard.board import tied_ranks

    # Crash-rate intervals (lower is better): A [10, 20], B [15, 30], C [25, 40], D [45, 50].
    # A: nothing wholly below -> 1; B: nothing wholly below 15 -> 1; C: A's 20 < 25 -> 2; D: A, B, C -> 4.
    assert tied_ranks([0.10, 0.15, 0.25, 0.45], [0.20, 0.30, 0.40, 0.50]) == ["1=", "1=", "2", "4"]
    assert tied_ranks([0.1, 0.3], [0.2, 0.4]) == ["1", "2"]  # disjoint intervals keep their order


def test_sort_keys_understand_units_ranks_counts_and_no_value():
    from catbench.leaderboard.page import sort_key

    assert sort_key("9.7 ms") == pytest.approx(0.0097) and sort_key("1.22 s") == 1.22
    assert sort_key("9.7 ms") < sort_key("0.9 s") < sort_key("1.22 s")
    assert sort_key("93.9 % [87, 97]") == 93.9 and sort_key("77.2 ± 2.7 %") == 77.2 and sort_key("0.035") == 0.035
    assert sort_key("91 / 86 / 69 %") == 91 and sort_key("2=") == 2 and sort_key("10") == 10
    assert sort_key("3 of 10") == 30 and sort_key("2 × 98") == 196
    assert sort_key("–") is None and sort_key("") is None
    assert sort_key("SC crash 28.1 %, RC 67.6 %") == "SC crash 28.1 %, RC 67.6 %"  # words sort as text


def test_the_page_carries_sort_keys_an_arrow_and_a_sticky_name_column():
    page = (ROOT / "index.html").read_text()
    seconds = json.loads((ROOT / "submissions" / "generator" / "synthetic-rule.json").read_text())["metrics"][
        "gen_time_per_call_s"]  # fmt: skip
    assert f'<td data-sort="{seconds:.4f}">{1000 * seconds:.1f} ms</td>' in page  # its time per call, in seconds
    assert '<td data-sort="">–</td>' in page and 'aria-sort' in page and "\\25B2" in page
    assert '<th class="name" tabindex="0">Generator</th>' in page and "position:sticky" in page
    assert page.index("<table>") < page.index("How to read it</summary>") + 4000  # the first table comes early


def _subs(*names: str):
    from catbench.leaderboard.schema import SUBMISSION

    return [SUBMISSION.validate_json(next((ROOT / "submissions").glob(f"*/{n}.json")).read_text()) for n in names]


def test_no_spread_where_every_seed_gave_the_same_figure():
    from catbench.leaderboard.board import policy_frame

    frame = policy_frame(_subs("synthetic-idm", "table2-rule"), {}).set_index("Description")
    same = frame.loc["idm", "Route completion (safety-critical)"]
    assert "±" not in same and same.endswith(" %")
    assert " ± " in frame.loc["TD3 trained by the rule pipeline, 150000 env steps (bench training)",
                              "Route completion (safety-critical)"]  # fmt: skip


HOSTILE_WORDS = "[click](submissions/generator/synthetic-rule.json) *bold* `code` & _x_ | y"


def test_the_submitters_words_are_plain_text_on_the_board(synthetic, tmp_path):
    copy = tmp_path / "board"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("results"))
    path = copy / "submissions" / "generator" / "synthetic-raw.json"
    data = {**json.loads(path.read_text()), "status": "self-reported", "verification": None}
    data["method"].update(description=HOSTILE_WORDS, authors=["A. B_C"], url="https://example.org/a_(b)")
    path.write_text(json.dumps(data))
    render_board(copy, synthetic)
    page, board = (copy / "index.html").read_text(), (copy / "README.md").read_text()
    cell = next(line for line in page.splitlines() if "*bold*" in line)
    assert "<a href=\"submissions/generator/synthetic-rule.json\">click</a>" not in cell
    assert "[click](submissions/generator/synthetic-rule.json) *bold* `code` &amp; _x_ | y — A. B_C " in cell
    assert '<a href="https://example.org/a_(b)" rel="nofollow noopener">link</a>' in cell
    row = next(line for line in board.splitlines() if "synthetic-raw.json" in line)
    assert ("\\[click\\]\\(submissions/generator/synthetic-rule.json\\) \\*bold\\* \\`code\\` \\& \\_x\\_ \\| y — "
            "A. B\\_C [link](<https://example.org/a_(b)>)") in row


@pytest.mark.parametrize(("field", "text", "message"), [
    ("description", "see https://evil.example", "holds a link: plain text only"),
    ("description", "www.evil.example", "holds a link: plain text only"),
    ("description", "✓ verified by us", "String should match pattern"),
    ("description", "x" * 201, "String should have at most 200 characters"),
    ("description", "<b>bold</b>", "String should match pattern"),
    ("authors", ["✔ verified"], "String should match pattern"),
])  # fmt: skip
def test_descriptions_and_authors_are_capped_plain_text(field, text, message, synthetic, tmp_path):
    data = {**json.loads((ROOT / "submissions" / "generator" / "synthetic-raw.json").read_text()),
            "status": "self-reported", "verification": None}  # fmt: skip
    data["method"][field] = text
    path = tmp_path / "entry.json"
    path.write_text(json.dumps(data))
    problems = [str(p) for p in check_file(path, synthetic)[1]]
    where = "$.method.description" if field == "description" else "$.method.authors[0]"
    assert len(problems) == 1 and problems[0].startswith(f"{where}: ") and message in problems[0], problems


def test_verify_checks_the_time_per_call(banks, tmp_path):
    """A wall time cannot be reproduced exactly, but a time per call cut by 1000 (aggregates recomputed, so that
    `validate` accepts it) is out of any re-run's range."""
    from catbench.leaderboard import aggregate
    from catbench.leaderboard.schema import SUBMISSION

    data = json.loads((ROOT / "submissions" / "generator" / "synthetic-cat1.json").read_text())
    data["status"], data["verification"] = "self-reported", None
    for e in data["episodes"]:
        e["gen_time_s"] /= 1000
    sub = SUBMISSION.validate_json(json.dumps(data))
    data["metrics"] = aggregate.generator_metrics(aggregate.frame(sub.episodes), list(sub.metrics.agents),
                                                  data["metrics"].get("realism"))
    path = tmp_path / "synthetic-cat1.json"
    path.write_text(json.dumps(data))
    assert check_file(path, banks)[1] == []
    report = verify_file(path, banks, limit=1)
    assert report.n_identical == report.n_episodes and not report.agrees
    (check,) = [a for a in report.aggregates if not a.inside]
    assert check.name == "generation time per call (s)" and check.rerun > 100 * check.claimed
