"""`--device` for the TD3 update: checked before any work, recorded in the run, batches on the model's device."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from catbench.cli import main
from catbench.env import CATDriveEnv
from catbench.errors import CatbenchError
from catbench.train.config import default_config
from catbench.train.td3 import make_model, resolve_device, train

TINY = dict(net_arch=(16, 16), batch_size=8)


def test_device_names_are_checked_against_the_machine(monkeypatch):
    assert resolve_device("cpu") == "cpu"
    with pytest.raises(CatbenchError, match="expected cpu, cuda or cuda:N"):
        resolve_device("gpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(CatbenchError, match="device: cuda requested"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("cuda:0") == "cuda:0"
    with pytest.raises(CatbenchError, match="sees 1 GPU"):
        resolve_device("cuda:1")


def test_train_refuses_an_unusable_device_before_any_work(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    args = ["train", "--steps", "10", "--out", str(tmp_path / "run"), "--device", "cuda"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "device: cuda requested" in err and "Traceback" not in err
    assert not any((tmp_path / "run").glob("*"))  # --out may be checked writable, nothing is written in it


def test_lean_batches_live_on_the_model_device_and_the_run_records_it(synthetic_bank, tmp_path):
    config = replace(default_config().for_steps(60, learning_starts=20), **TINY)
    model = make_model(CATDriveEnv(synthetic_bank), config, seed=0, device="cpu")
    obs = np.zeros((1, *model.observation_space.shape), np.float32)
    for _ in range(10):
        model.replay_buffer.add(obs, obs, np.zeros((1, 2), np.float32), np.zeros(1), np.zeros(1), [{}])
    assert all(t.device == model.device for t in model._sample(4))
    result = train(synthetic_bank, 60, 0, tmp_path / "run", config=config, checkpoint_every=0, device="cpu")
    assert result.metadata["device"] == "cpu"
