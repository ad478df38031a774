"""`python -m catbench calibrate`: thresholds the bank's own logged opponents pass, with their rates per split."""

from __future__ import annotations

import json

import pytest

from catbench.adversary.plausibility import Thresholds, measure_logs, rates
from catbench.cli import main


def test_calibrate_prints_thresholds_that_the_calibration_split_passes(synthetic_bank, capsys):
    assert main(["calibrate", "--bank", str(synthetic_bank.path), "--split", "train", "--target", "0.9"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["calibration_split"] == "train" and out["bank_sha256"] == synthetic_bank.sha256
    thresholds = Thresholds(**out["thresholds"])
    for split in ("train", "test"):
        records, skipped = measure_logs(synthetic_bank.scenarios(split))
        assert out["logs"][split] == {**rates(records, thresholds), "skipped_short": skipped}
        assert out["logs"][split]["n"] + skipped == len(synthetic_bank.ids(split))
    assert out["joint_pass_rate"] >= 0.9 and out["logs"]["train"]["feasible_rate"] == out["joint_pass_rate"]


@pytest.mark.parametrize("target", ["0", "1.5", "x"])
def test_calibrate_refuses_a_target_outside_0_1(synthetic_bank, target, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["calibrate", "--bank", str(synthetic_bank.path), "--target", target])
    assert exit_info.value.code == 2 and "--target" in capsys.readouterr().err
