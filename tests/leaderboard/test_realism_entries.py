"""The generator track's realism and fault figures: submitted from a real (small) generation run, recomputed by
`validate` where the episodes determine them (a forged one refused at its JSON path), consistency-checked and
re-run where they need the train split's reference, covered by the verification digest, shown on the board; an
entry made before them still validates and digests as it did."""

from __future__ import annotations

import copy
import json
import subprocess
import typing
from pathlib import Path

import pytest

from catbench.bench.generation import GenerationConfig, run_generation
from catbench.leaderboard import aggregate
from catbench.leaderboard.checks import check_file
from catbench.leaderboard.schema import REALISM_FIELDS, SUBMISSION, ContactType, dump
from catbench.leaderboard.submit import generator_submissions

AGENTS = ("replay", "idm")


@pytest.fixture(scope="module")
def run_dir(synthetic_bank, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lb-realism") / "gen"
    config = GenerationConfig(agents=AGENTS, methods=("rule",), seed=1, workers=1)
    run_generation(synthetic_bank, out, config, progress=False)
    return out


@pytest.fixture(scope="module")
def entry(run_dir) -> dict:
    return json.loads(dump(generator_submissions(run_dir, "test-rule", {})[0]))


def problems_of(data: dict, tmp_path: Path, banks) -> list[str]:
    path = tmp_path / "entry.json"
    path.write_text(json.dumps(data))
    return [str(p) for p in check_file(path, banks)[1]]


def _without_realism(data: dict) -> dict:
    data = copy.deepcopy(data)
    del data["metrics"]["realism"]
    for e in data["episodes"]:
        for name in REALISM_FIELDS:
            del e[name]
    return data


def test_the_schema_names_the_benchmarks_fields():
    from catbench.bench.realism import CONTACT_TYPES, REALISM_COLUMNS

    assert REALISM_FIELDS == REALISM_COLUMNS and typing.get_args(ContactType) == CONTACT_TYPES


def test_fault_shares_and_rates_by_hand():
    rows = [
        dict(agent="idm", adversary_crash=True, contact="side", ego_at_fault=True, avoidable=False,
             adv_other_crash=False, adv_other_crash_played=False, wrong_way=False, red_light=0),
        dict(agent="idm", adversary_crash=True, contact="rear_end_by_adversary", ego_at_fault=False, avoidable=True,
             adv_other_crash=True, adv_other_crash_played=False, wrong_way=False, red_light=1),
        dict(agent="idm", adversary_crash=False, contact="", ego_at_fault=False, avoidable=False,
             adv_other_crash=True, adv_other_crash_played=True, wrong_way=True, red_light=-1),
        dict(agent="replay", adversary_crash=False, contact="", ego_at_fault=False, avoidable=False,
             adv_other_crash=False, adv_other_crash_played=False, wrong_way=False, red_light=-1),
    ]  # fmt: skip
    given = {"score": 0.5, "likelihood": {}, "w1": {}}
    figures = {"horizon": given, "played": given, "agents": {"idm": {"score": 0.25}}}
    r = aggregate.realism_metrics(aggregate.frame(rows), ["replay", "idm"], figures)
    idm, replay = r["agents"]["idm"], r["agents"]["replay"]
    # Two of the three IDM attacks hit the opponent: a side hit (ego at fault) and a rear-end by the adversary
    # (not at fault, avoidable): 1 of 2 each. Wilson 95 % for 1 of 2: [0.0945, 0.9055] (test_validate).
    assert idm["n_contacts"] == 2 and idm["contacts"] == {"rear_end_by_adversary": 1, "side": 1}
    assert idm["ego_at_fault_share"] == 0.5 and idm["avoidable_share"] == 0.5
    assert idm["ego_at_fault_ci95"] == pytest.approx([0.0945, 0.9055], abs=1e-4)
    # Crashes with other traffic in 2 of 3: p = 2/3, n = 3, z^2 = 3.8415: centre (0.6667 + 0.6402) / 2.2805
    # = 0.5731, half 1.96 / 2.2805 * sqrt(0.2222/3 + 3.8415/36) = 0.3654.
    assert idm["adv_other_crash_rate"] == pytest.approx(2 / 3)
    assert idm["adv_other_crash_ci95"] == pytest.approx([0.2077, 0.9385], abs=1e-4)
    assert idm["wrong_way_rate"] == pytest.approx(1 / 3)
    assert idm["red_light_rate"] == 0.5  # of the two episodes with signal states
    assert idm["score"] == 0.25 and r["horizon"] == given  # the reference figures are carried over
    assert replay == {"score": None, "adv_other_crash_rate": 0.0, "adv_other_crash_ci95": [0.0, pytest.approx(0.7935,
                      abs=1e-4)], "wrong_way_rate": 0.0, "red_light_rate": None, "n_contacts": 0, "contacts": {},
                      "ego_at_fault_share": None, "ego_at_fault_ci95": None, "avoidable_share": None,
                      "avoidable_ci95": None}  # fmt: skip


def test_a_fresh_entry_carries_realism_that_matches_the_run(entry, run_dir, synthetic_bank, tmp_path):
    assert problems_of(entry, tmp_path, [synthetic_bank]) == []
    ours = entry["metrics"]["realism"]
    theirs = json.loads((run_dir / "summary.json").read_text())["methods"]["rule"]["realism"]
    assert ours["horizon"]["score"] == theirs["horizon"]["score"] and ours["played"]["w1"] == theirs["played"]["w1"]
    for agent in AGENTS:
        for key in ("score", "n_contacts", "contacts", "ego_at_fault_share", "avoidable_share"):
            assert ours["agents"][agent][key] == theirs["agents"][agent][key]
    assert all(set(REALISM_FIELDS) <= set(e) for e in entry["episodes"])


def test_submit_refuses_a_summary_that_disagrees_on_fault(run_dir, tmp_path):
    import shutil

    from catbench.errors import CatbenchError

    copy_dir = tmp_path / "gen"
    shutil.copytree(run_dir, copy_dir)
    summary = json.loads((copy_dir / "summary.json").read_text())
    summary["methods"]["rule"]["realism"]["agents"]["idm"]["n_contacts"] += 1
    (copy_dir / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(CatbenchError, match="disagree on idm's fault shares"):
        generator_submissions(copy_dir, "test-rule", {})


def _row(data: dict, **match) -> dict:
    return next(e for e in data["episodes"] if all(e[k] == v for k, v in match.items()))


def _shift_score(d: dict) -> None:
    h = d["metrics"]["realism"]["horizon"]
    h["score"] = h["score"] / 2


FORGED = {
    "recomputed rate": (lambda d: d["metrics"]["realism"]["agents"]["idm"].update(adv_other_crash_rate=0.999),
                        "$.metrics.realism.agents.idm.adv_other_crash_rate: 0.999 disagrees with its episodes"),
    "recomputed share": (lambda d: d["metrics"]["realism"]["agents"]["idm"].update(n_contacts=99),
                         "$.metrics.realism.agents.idm.n_contacts: 99 disagrees with its episodes"),
    "score": (_shift_score, "$.metrics.realism.horizon.score: "),
    "feature set": (lambda d: d["metrics"]["realism"]["played"]["w1"].pop("jerk"), "$.metrics.realism.played.w1: "),
    "contact without a hit": (lambda d: _row(d, adversary_crash=False).update(contact="side"),
                              "].contact: 'side' although adversary_crash is false"),
    "unknown contact": (lambda d: d["episodes"][0].update(contact="bump"), "$.episodes[0].contact: Input should be"),
    "red light": (lambda d: d["episodes"][0].update(red_light=2), "$.episodes[0].red_light: Input should be"),
    "played without horizon": (lambda d: _row(d, adv_other_crash=False).update(adv_other_crash_played=True),
                               "].adv_other_crash_played: true although adv_other_crash"),
    "some episodes": (lambda d: [d["episodes"][0].pop(f) for f in REALISM_FIELDS],
                      "episodes hold every realism field: an entry has them on every episode or on none"),
    "part of a row": (lambda d: d["episodes"][0].pop("avoidable"), "$.episodes[0]: holds some realism fields but "
                      "not avoidable"),
    "figures without rows": (lambda d: d.update(episodes=_without_realism(d)["episodes"]),
                             "$.metrics.realism: set, but the episodes hold no realism fields"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(FORGED))
def test_a_forged_realism_figure_is_refused_at_its_path(case, entry, synthetic_bank, tmp_path):
    how, expected = FORGED[case]
    data = copy.deepcopy(entry)
    how(data)
    problems = problems_of(data, tmp_path, [synthetic_bank])
    assert any(expected in p for p in problems), problems


def test_the_score_must_be_its_weighted_likelihoods(entry, synthetic_bank, tmp_path):
    data = copy.deepcopy(entry)
    _shift_score(data)
    want = entry["metrics"]["realism"]["horizon"]["score"]
    assert problems_of(data, tmp_path, [synthetic_bank]) == [
        f"$.metrics.realism.horizon.score: {want / 2!r} is not the weighted mean of its likelihoods ({want!r})"
    ]


def test_an_entry_without_realism_validates_and_dumps_as_before(entry, synthetic_bank, tmp_path):
    from catbench.leaderboard.digest import canonical_content

    old = _without_realism(entry)
    assert problems_of(old, tmp_path, [synthetic_bank]) == []
    sub = SUBMISSION.validate_json(json.dumps(old))
    assert json.loads(dump(sub)) == old  # no "realism": null added, so an older entry's digest is unchanged
    assert "realism" not in canonical_content(sub) and "contact" not in canonical_content(sub)
    rows = [e for e in old["episodes"] if e["agent"] == "idm"]
    assert "realism" not in aggregate.generator_metrics(aggregate.frame(rows), ["idm"])


def test_the_verification_digest_covers_realism(entry, synthetic_bank, tmp_path):
    from catbench.leaderboard.digest import digest, pinned_weights

    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    sub = SUBMISSION.validate_json(json.dumps(entry))
    n = len(entry["episodes"])
    scope = {"date_utc": "2026-01-01T00:00:00Z", "machine": "test", "git_sha": head, "dirty": False,
             "weights_sha256": pinned_weights(sub), "scenes": entry["benchmark"]["n_scenarios"], "seeds": [1],
             "n_episodes": n, "n_identical": n}  # fmt: skip
    data = {**copy.deepcopy(entry), "status": "verified", "verification": {"digest": digest(sub, scope), **scope}}
    assert problems_of(data, tmp_path, [synthetic_bank]) == []
    data["metrics"]["realism"]["horizon"]["w1"]["speed"] += 0.5  # no check but the digest can see it
    assert problems_of(data, tmp_path, [synthetic_bank]) == [
        "$.verification.digest: does not match the entry's content (changed after it was verified?); re-run "
        "`leaderboard verify --write`"
    ]


def test_verify_recomputes_the_reference_figures(entry, synthetic_bank):
    from catbench.leaderboard.verify import verify_generator

    data = copy.deepcopy(entry)
    data["metrics"]["realism"]["horizon"]["w1"]["speed"] += 0.5
    sub = SUBMISSION.validate_json(json.dumps(data))
    report = verify_generator(sub, synthetic_bank, None, 1)
    outside = [a.name for a in report.aggregates if not a.inside]
    assert report.n_identical == report.n_episodes and outside == ["realism horizon w1 speed"]
    assert not report.agrees and not report.skipped
    partial = verify_generator(sub, synthetic_bank, 1, 1)  # pooled over one scene: not comparable
    n = entry["benchmark"]["n_scenarios"]
    assert partial.agrees and partial.skipped == ["realism scores, likelihoods and W1: pooled over the split, "
                                                  f"compared only by a re-run of all {n} scenes"]  # fmt: skip


def test_the_board_shows_the_realism_columns(entry):
    from catbench.leaderboard.board import REALISM_COLUMNS, generator_frame, render_markdown
    from catbench.leaderboard.page import render_page

    new = SUBMISSION.validate_json(json.dumps(entry))
    old = SUBMISSION.validate_json(json.dumps({**_without_realism(entry), "method": {**entry["method"],
                                                                                    "name": "test-old"}}))  # fmt: skip
    frame = generator_frame([new, old], {}).set_index("Generator")
    realism, idm = new.metrics.realism, new.metrics.realism.agents["idm"]
    row = frame.loc["[test-rule](submissions/generator/test-rule.json)"]
    assert row["Realism score"] == f"{realism.horizon.score:.3f}"
    assert row["W1 speed (m/s)"] == f"{realism.horizon.w1['speed']:.2f}"

    def cell(rate, ci) -> str:
        return "–" if rate is None else f"{100 * rate:.1f} % [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"

    assert row["Adv.–other crash vs IDM"] == cell(idm.adv_other_crash_rate, idm.adv_other_crash_ci95)
    assert row["Ego at fault vs IDM"] == cell(idm.ego_at_fault_share, idm.ego_at_fault_ci95)
    assert row["Avoidable vs IDM"] == cell(idm.avoidable_share, idm.avoidable_ci95)
    assert list(frame.loc["[test-old](submissions/generator/test-old.json)", list(REALISM_COLUMNS)]) == ["–"] * 7
    sections = [("Generator track", "text", [("bank", frame.reset_index())])]
    assert "| Realism score | W1 speed (m/s) |" in render_markdown(sections)
    assert '<th tabindex="0">Ego at fault vs IDM</th>' in render_page("lead", "intro", sections)
