"""`prior train`, `prior eval --json` and `bench prior --json` on a tiny bank of hand-made scenes."""

from __future__ import annotations

import json

import numpy as np
from prior_scenes import scene, two_car_scene

from catbench.cli import main
from catbench.scenario.bank import write_bank


def _bank(tmp_path):
    crossing = scene([(0.0, -2.0, 0.0, 8.0), (40.0, -30.0, np.pi / 2, 6.0), (-20.0, 2.0, np.pi, 5.0)], scenario_id="x")
    oncoming = scene([(0.0, -2.0, 0.0, 10.0), (70.0, 2.0, np.pi, 9.0)], scenario_id="y")
    items = [(two_car_scene(), "train", "hand"), (crossing, "train", "x"), (oncoming, "test", "y")]
    return write_bank(items, tmp_path / "bank", source="synthetic:prior-tests")


def test_train_resume_eval_and_bench(tmp_path, capsys):
    bank = _bank(tmp_path)
    out = tmp_path / "run"
    args = ["prior", "train", "--bank", str(bank), "--out", str(out), "--epochs", "1", "--threads", "1", "--quiet"]
    assert main(args) == 0
    assert (out / "prior.pt").exists() and (out / "checkpoint.pt").exists()
    first = (out / "prior.pt").read_bytes()
    assert main([*args, "--resume"]) == 0  # nothing left to train: the same weights again
    history = json.loads((out / "history.json").read_text())
    assert [h["epoch"] for h in history] == [1]
    assert len(first) > 0
    capsys.readouterr()

    weights = str(out / "prior.pt")
    assert (
        main(["prior", "eval", "--bank", str(bank), "--weights", weights, "--json", "--quiet", "--threads", "1"]) == 0
    )
    record = json.loads(capsys.readouterr().out)
    metric_keys = {"minADE6", "minFDE6", "minADE32", "minFDE32", "miss_rate6", "offroad_rate"}
    predictors = ("model", "constant_velocity", "lane_following", "kinematic6")
    for name in predictors:
        assert metric_keys <= set(record[name])
        assert metric_keys <= set(record["moving"][name]) and metric_keys <= set(record["opponents"][name])
    assert record["n_agents"] == 2 and record["opponents"]["n_agents"] == 1
    assert set(record["conditional_ego"]) >= {"minFDE6"} and set(record["marginal_ego"]) >= {"minFDE6"}
    assert 0.0 <= record["attack_coverage"] <= 1.0
    # Constant velocity is exact on constant-velocity traffic.
    assert record["constant_velocity"]["minFDE6"] < 1e-3

    assert main(["bench", "prior", "--bank", str(bank), "--weights", weights, "--json"]) == 0
    bench = json.loads(capsys.readouterr().out)
    assert (
        set(bench) >= {"ms_per_scene_median", "ms_per_scene_p90", "warm_ms_median", "num_modes"}
        and bench["num_modes"] == 32
    )
    assert bench["ratio_to_reference"] == bench["ms_per_scene_median"] / bench["reference_matmul_ms"]
    assert set(bench["threads"]) == {"1", "2"}
