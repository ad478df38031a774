"""The release-loop ablation's pre-registered reading (docs/training.md, "Pre-registered readings"): closed-loop −
replay here minus the same in a baseline sweep, per (seed, scene), with hand-worked values; Holm over the 4 tests."""

from __future__ import annotations

import pandas as pd
import pytest

import catbench.bench.table2.analysis as table2

# Crash of scenes a and b on the final (150k) evaluation, per side and pipeline (same for both seeds).
CRASH = {
    ("mine", "replay"): [1, 0],
    ("mine", "closed_loop"): [0, 0],
    ("base", "replay"): [1, 1],
    ("base", "closed_loop"): [1, 1],
}


def _fake_rows(run_dir, picked, final_step):
    side = run_dir.parent.parent.name
    pipeline = run_dir.name.rsplit("-s", 1)[0]
    assert picked == [final_step]  # the final evaluation alone, on both sides
    rows = [{"scenario_id": scene, "setting": setting, "crash": crash, "route_completion": 1.0 - 0.5 * crash,
             "step": final_step}
            for scene, crash in zip("ab", CRASH[side, pipeline], strict=True)
            for setting in ("log_replay", "safety_critical")]  # fmt: skip
    return pd.DataFrame(rows), 1


def _runs():
    return [{"pipeline": p, "seed": s, "evals": [{"step": t} for t in (130_000, 140_000, 150_000)]}
            for p in ("replay", "closed_loop") for s in (0, 1)]  # fmt: skip


def test_gap_is_the_difference_of_the_two_sweeps_contrasts(monkeypatch, tmp_path):
    monkeypatch.setattr(table2, "run_rows", _fake_rows)
    contrasts = {s: {"closed_loop-replay": {"crash_rate": {"p_value": p}}}
                 for s, p in (("log_replay", 0.01), ("safety_critical", 0.04))}  # fmt: skip
    versus = table2.versus_baseline(_runs(), tmp_path / "mine", _runs(), tmp_path / "base", 150_000, contrasts)
    for setting in ("log_replay", "safety_critical"):
        v = versus[setting]
        # Here closed − replay is -1 on a, 0 on b; in the baseline 0 and 0: the gap is -1/2.
        assert v["gap"]["difference"] == pytest.approx(-0.5)
        assert v["gap"]["n_pairs"] == 4 and v["gap"]["n_seeds"] == 2
        # replay: a 1 - 1, b 0 - 1 -> -1/2; closed-loop: -1 on both -> -1; route completion moves by -1/2 of that.
        assert v["pipelines"]["replay"]["crash_rate"]["difference"] == pytest.approx(-0.5)
        assert v["pipelines"]["closed_loop"]["crash_rate"]["difference"] == pytest.approx(-1.0)
        assert v["pipelines"]["closed_loop"]["route_completion"]["difference"] == pytest.approx(0.5)
    # Holm by hand over the 4 p-values: sorted p_(1) <= ... <= p_(4), adjusted = running max of (4 - i) p_(i).
    tests = versus["holm"]
    assert [(t["setting"], t["reading"]) for t in tests] == [
        ("log_replay", "contrast"), ("safety_critical", "contrast"), ("log_replay", "gap"), ("safety_critical", "gap")
    ]  # fmt: skip
    ps = sorted((t["p_value"], i) for i, t in enumerate(tests))
    running = 0.0
    for rank, (p, i) in enumerate(ps):
        running = max(running, min(1.0, (4 - rank) * p))
        assert tests[i]["p_holm"] == pytest.approx(running)
        assert tests[i]["decision"] == ("difference" if running < 0.05 else "not resolved")
    assert tests[0]["p_value"] == 0.01 and tests[1]["p_value"] == 0.04
    lines = table2.versus_markdown(versus, "the paper loop")
    assert lines[4].startswith("| log replay | -50.0 [") and "| -100.0 [" in lines[4]


def test_without_both_pipelines_on_both_sides_there_is_no_reading(monkeypatch, tmp_path):
    monkeypatch.setattr(table2, "run_rows", _fake_rows)
    replay_only = [r for r in _runs() if r["pipeline"] == "replay"]
    assert table2.versus_baseline(_runs(), tmp_path / "mine", replay_only, tmp_path / "base", 150_000, {}) is None
