"""`python -m catbench rollout`, `bench sim` and `run`: output contracts on a tiny synthetic bank."""

from __future__ import annotations

import csv
import json

import pytest

from catbench import __version__
from catbench.cli import main

SUMMARY_KEYS = ["episodes", "route_completion", "crash_rate", "out_of_road_rate", "success_rate"]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_rollout_json_and_csv(synthetic_bank, tmp_path, capsys):
    out = tmp_path / "rows.csv"
    argv = ["rollout", "--bank", str(synthetic_bank.path), "--split", "test", "--agent", "replay", "--seed", "3"]
    record = _json(capsys, [*argv, "--json", "--limit", "2", "--out", str(out), "--quiet"])
    assert list(record)[:5] == SUMMARY_KEYS
    assert record["episodes"] == 2 and record["crash_rate"] == 0.0 and record["success_rate"] == 1.0
    assert record["agent"] == "replay" and record["split"] == "test" and record["seed"] == 3
    assert record["bank_kind"] == "synthetic" and record["bank_sha256"] == synthetic_bank.sha256
    assert record["catbench_version"] == __version__ and "git_sha" in record
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["scenario_id"] for r in rows] == synthetic_bank.ids("test")[:2]
    assert {
        "crash_vehicle",
        "crash_vru",
        "out_of_road",
        "first_crash_frame",
        "crashed_with",
        "route_completion",
    } <= set(rows[0])


def test_rollout_text_and_errors(synthetic_bank, capsys):
    assert main(["rollout", "--bank", str(synthetic_bank.path), "--agent", "idm", "--limit", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "idm: 1 episodes" in text and "crash rate" in text
    assert main(["rollout", "--bank", str(synthetic_bank.path), "--agent", "nope"]) == 2
    assert "unknown agent 'nope'" in capsys.readouterr().err
    for bad in (["--limit", "0"], ["--split", "val"]):  # usage errors, as argparse reports them
        with pytest.raises(SystemExit) as exit_:
            main(["rollout", "--bank", str(synthetic_bank.path), *bad])
        assert exit_.value.code == 2


def test_bench_sim_json(synthetic_bank, capsys):
    argv = ["bench", "sim", "--bank", str(synthetic_bank.path), "--json", "--limit", "1", "--steps", "10"]
    record = _json(capsys, argv)
    assert list(record)[:3] == ["env_steps_per_s", "bare_mujoco_steps_per_s", "ratio"]
    assert record["n_scenes"] == 1 and record["substeps"] == 5 and record["bank_kind"] == "synthetic"


def test_run_prints_bank_and_rollout_summaries(synthetic_bank, capsys):
    assert main(["run", "--bank", str(synthetic_bank.path), "--limit", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert text.index("bank: synthetic bank") < text.index("rollouts (test split")
    assert "replay: 1 episodes" in text and "idm: 1 episodes" in text
    # The small Table 2: both shipped policies, each in both settings of `eval`.
    assert text.index("Shipped policies in the two settings") > text.index("rollouts (test split")
    for policy in ("pretrained", "closed_loop"):
        assert f"| {policy} | log replay |" in text and f"| {policy} | safety critical |" in text
