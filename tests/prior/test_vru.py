"""The VRU prior: targets, the per-type dispatch, the weights file round trip, the evaluation's figures by hand, and
the kinematic envelope's calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from catbench.adversary.envelope import joint_quantile, measure_envelopes
from catbench.constants import DT, N_FUTURE
from catbench.prior.model import PriorNet
from catbench.prior.predictor import Request, TrafficPrior
from catbench.prior.vru import (
    VRUPrior,
    default_vru_weights_path,
    is_vru_target,
    load_default_vru_prior,
    vru_prior_config,
)
from catbench.prior.vru_eval import agent_errors
from catbench.prior.vru_train import holdout
from catbench.scenario.types import AgentType
from catbench.testing import constant_track, handmade_scenario

T = np.arange(1, N_FUTURE + 1) * DT


def scene():
    """Ego, a parked car, a pedestrian walking +y at 1.2 m/s, a cyclist riding +x at 5 m/s."""
    tracks = [constant_track(0.0, 0.0, 0.0, 10.0), constant_track(0.0, 30.0, 0.0, 0.0),
              constant_track(20.0, 5.0, math.pi / 2, 1.2), constant_track(-10.0, -5.0, 0.0, 5.0)]  # fmt: skip
    types = [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST]
    return handmade_scenario(tracks, sizes=[(4.5, 2.0), (4.5, 2.0), (0.6, 0.6), (1.8, 0.6)], types=types)


def small_prior(seed: int) -> TrafficPrior:
    torch.manual_seed(seed)
    return TrafficPrior(PriorNet(vru_prior_config()))


def test_targets_are_vrus_with_a_future():
    s = scene()
    assert [a for a in range(s.n_agents) if is_vru_target(s, a)] == [2, 3]
    assert is_vru_target(s, 2, (AgentType.PEDESTRIAN,)) and not is_vru_target(s, 3, (AgentType.PEDESTRIAN,))


def test_per_type_dispatch_and_round_trip(tmp_path):
    s = scene()
    ped, cyc = small_prior(0), small_prior(1)
    prior = VRUPrior({"pedestrian": ped, "cyclist": cyc}, "per_type", {"note": "test"}).validate()
    both = prior.forecast_batch([Request(s, 3), Request(s, 2)], 8)
    assert np.array_equal(both[0].trajectories, cyc.forecast_batch([Request(s, 3)], 8)[0].trajectories)
    assert np.array_equal(both[1].trajectories, ped.forecast_batch([Request(s, 2)], 8)[0].trajectories)
    again = VRUPrior.load(prior.save(tmp_path / "vru.pt"))
    assert again.variant == "per_type" and again.meta["note"] == "test"
    assert np.array_equal(again.predict(s, 3, 8)[0], prior.predict(s, 3, 8)[0])
    joint = VRUPrior({"pedestrian": ped, "cyclist": ped}, "joint", {})
    loaded = VRUPrior.load(joint.save(tmp_path / "joint.pt"))
    assert loaded.models["pedestrian"] is loaded.models["cyclist"]
    with pytest.raises(ValueError, match="not a pedestrian or cyclist"):
        prior.predict(s, 1)
    with pytest.raises(ValueError, match="format"):
        torch.save({"format": "other"}, tmp_path / "bad.pt")
        VRUPrior.load(tmp_path / "bad.pt")


def test_errors_by_hand():
    gt = np.stack([T, np.zeros(N_FUTURE)], -1)
    pred = np.stack([gt + [0.0, 3.0], gt + [0.0, 1.0], gt + [0.0, 0.5]] + [gt + [0.0, 9.0]] * 5)
    e = agent_errors(pred, gt, np.ones(N_FUTURE, bool), 8)
    assert e["min_ade_6"] == pytest.approx(0.5) and e["min_fde_6"] == pytest.approx(0.5)
    assert e["miss_rate_6"] == 0.0 and e["coverage_8"] == 1.0
    far = agent_errors(pred + [0.0, 2.0], gt, np.ones(N_FUTURE, bool), 8)
    assert far["min_fde_6"] == pytest.approx(2.5) and far["miss_rate_6"] == 1.0


def test_holdout_is_every_fifth_scene():
    fit, val = holdout([str(i) for i in range(12)])
    assert val == ["4", "9"] and len(fit) == 10 and not set(fit) & set(val)


def test_envelope_calibration():
    values = np.stack([np.arange(1, 101), np.arange(1, 101)[::-1], np.ones(100)], -1).astype(float)
    bounds, q = joint_quantile(values, 0.95)
    assert np.mean(np.all(values <= bounds, axis=1)) >= 0.95 and q >= 0.95
    rec = measure_envelopes([scene()])
    assert rec["pedestrian"]["n"] == 1 and rec["cyclist"]["n"] == 1
    assert rec["pedestrian"]["envelope"]["speed"] == pytest.approx(1.2, abs=0.01)
    assert rec["cyclist"]["envelope"]["speed"] == pytest.approx(5.0, abs=0.01)


@pytest.mark.skipif(not default_vru_weights_path().exists(), reason="no shipped VRU prior")
def test_shipped_vru_prior_is_small_and_loads():
    assert default_vru_weights_path().stat().st_size < 5 * 2**20
    prior = load_default_vru_prior()
    traj, probs = prior.predict(scene(), 2, 32)
    assert traj.shape == (32, N_FUTURE, 3) and probs.sum() == pytest.approx(1.0)


@pytest.mark.skipif(not default_vru_weights_path().exists(), reason="no shipped VRU prior")
def test_cli_eval_and_envelope(tmp_path, capsys):
    import json

    from catbench.cli import main
    from catbench.scenario.bank import write_bank

    bank = str(write_bank([(scene(), "test", "h")], tmp_path / "bank", source="hand"))
    assert main(["prior", "eval", "--prior", "vru", "--bank", bank, "--split", "test", "--json", "--quiet"]) == 0
    record = json.loads(capsys.readouterr().out)
    for t in ("pedestrian", "cyclist"):
        assert record[t]["n"] == 1 and {"min_ade_6", "min_fde_6", "cv_min_fde_6", "coverage_32"} <= set(record[t])
        # A walker at constant velocity: constant velocity is exact.
        assert record[t]["cv_min_fde_6"] == pytest.approx(0.0, abs=1e-3)
        assert {"model", "constant_velocity", "vehicle_prior"} <= set(record[t])
    assert main(["prior", "envelope", "--bank", bank, "--split", "test", "--json", "--quiet"]) == 0
    env = json.loads(capsys.readouterr().out)
    assert env["pedestrian"]["envelope"]["speed"] == pytest.approx(1.2, abs=0.01)
    assert main(["prior", "eval", "--prior", "vru", "--bank", bank, "--holdout", "--quiet"]) == 2
    assert "--holdout" in capsys.readouterr().err
