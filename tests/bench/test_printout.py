"""What `run` and `eval` print, read by a newcomer: rates in per cent with the intervals `eval --help` promises, the
reference workload in words, Table 1's Logs row and Removed column explained, the realism table's direction and
sample size, and a small-sample note for a WOMD run on part of the test split."""

from __future__ import annotations

import json

from catbench.bench.generation.table import WOMD_TEST_SCENES, realism_table, render_table, small_sample_note
from catbench.cli import main
from catbench.cli.cmd_rollout import format_summary


def test_eval_prints_per_cent_with_intervals_and_says_what_the_reference_is(synthetic_bank, capsys):
    args = ["eval", "--agent", "replay", "--bank", str(synthetic_bank.path), "--limit", "2", "--quiet"]
    assert main(args) == 0
    out = " ".join(capsys.readouterr().out.split())  # lines are wrapped at 120 columns
    assert "log_replay: 2 episodes, route completion " in out and "crash rate 0.0 % [0, 66]" in out
    assert "[low, high]: 95 % intervals" in out
    assert "a fixed chain of ten 256 x 256 matrix products took" in out


def test_rollout_lines_are_in_per_cent():
    summary = {"episodes": 3, "route_completion": 0.9583, "crash_rate": 1 / 3, "crash_vehicle_rate": 1 / 3,
               "crash_vru_rate": 0.0, "crash_object_rate": 0.0, "out_of_road_rate": 0.0,
               "success_rate": 2 / 3}  # fmt: skip
    line = format_summary("idm", summary)
    assert "route completion 95.8 %" in line and "crash rate 33.3 % (vehicle 33.3 %" in line
    assert "success 66.7 %" in line and "0.958" not in line


def _summary(kind: str, split: str, n: int) -> dict:
    return {"n_scenes": n, "split": split, "provenance": {"bank": {"kind": kind}}}


def test_a_womd_test_run_on_part_of_the_split_is_called_a_small_sample():
    note = small_sample_note(_summary("womd", "test", 10))
    assert note is not None and f"10 of the {WOMD_TEST_SCENES} WOMD test scenes" in note
    assert small_sample_note(_summary("womd", "test", WOMD_TEST_SCENES)) is None
    assert small_sample_note(_summary("synthetic", "test", 3)) is None  # the synthetic note says more
    assert small_sample_note(_summary("womd", "train", 10)) is None


def test_the_realism_table_says_which_way_is_better_and_what_it_rests_on():
    figures = {"score": 0.5, "w1": {"speed": 1.0, "accel": 2.0, "yaw_rate": 0.1},
               "rates": {"collision_other": 0.25, "wrong_way": 0.0, "red_light": None}}  # fmt: skip
    agents = {a: {"score": 0.5, "ego_at_fault_share": 0.5, "avoidable_share": 0.25} for a in ("replay", "idm")}
    summary = {"n_scenes": 3, "logs": {"n": 3}, "methods": {"cat1": {
        "label": "CAT (N=1)", "realism": {"horizon": figures, "agents": agents}, "agents": dict.fromkeys(agents)}}}
    text = " ".join(realism_table(summary))
    assert "a higher realism score" in text and "lower W1 distances" in text
    assert "rests on 6 judged plans (3 scenes x 2 agents), the Logs row on 3 logged opponents" in text


def test_table_1_explains_its_logs_row_and_removed_column(synthetic_bank, tmp_path, capsys):
    out = tmp_path / "gen"
    args = ["bench", "generation", "--bank", str(synthetic_bank.path), "--limit", "1", "--agents", "replay",
            "--methods", "raw", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    table = render_table(json.loads((out / "summary.json").read_text()))
    assert "The Logs row has no attack figures" in table
    assert "*Removed*: other vehicles a judged plan takes out of the scene" in table
    assert "Small sample" not in table  # a synthetic bank
