"""A rerun of `train` never loses a run: the same command resumes (after Ctrl-C, after a finished run), other
settings are refused naming --resume / --fresh, and only --fresh removes the earlier run's files."""

from __future__ import annotations

import json

import pytest
import torch
from stable_baselines3.common.save_util import load_from_zip_file

import catbench.train.td3 as td3
from catbench.cli import main


def _args(bank, out, steps: int = 40) -> list[str]:
    return ["train", "--bank", str(bank.path), "--steps", str(steps), "--warmup", "10", "--checkpoint-every", "20",
            "--out", str(out), "--no-progress"]  # fmt: skip


def _files(out) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _actor(path) -> dict[str, torch.Tensor]:
    _, params, _ = load_from_zip_file(path, load_data=False, device="cpu")
    return {k: v for k, v in params["policy"].items() if k.startswith("actor.")}


def test_the_same_command_after_ctrl_c_resumes_the_run(synthetic_bank, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    checkpoint = td3._Trainer.checkpoint

    def interrupted(self) -> None:
        checkpoint(self)
        raise KeyboardInterrupt

    monkeypatch.setattr(td3._Trainer, "checkpoint", interrupted)
    assert main(_args(synthetic_bank, out)) == 130
    assert "rerun the same command to resume" in capsys.readouterr().err
    assert (out / "checkpoints" / "step_000000020.zip").is_file() and not (out / "policy.zip").exists()
    monkeypatch.setattr(td3._Trainer, "checkpoint", checkpoint)

    assert main(_args(synthetic_bank, out)) == 0
    assert "holds this run: resuming it" in capsys.readouterr().err
    meta = json.loads((out / "metadata.json").read_text())
    assert (meta["steps"], meta["resumed_from"]) == (40, [20])
    assert "--resume" not in meta["command"]  # the command as typed, which resumes again
    steps = [int(line.split(",")[0]) for line in (out / "episodes.csv").read_text().splitlines()[1:]]
    assert steps and steps == sorted(steps) and steps[0] <= 20  # the episodes before the interruption are kept


def test_the_same_command_after_a_finished_run_deletes_nothing(synthetic_bank, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_args(synthetic_bank, out)) == 0
    before = _files(out)
    actor = _actor(out / "policy.zip")
    assert main(_args(synthetic_bank, out)) == 0
    after = _files(out)
    assert before.keys() == after.keys()
    assert all(before[name] == after[name] for name in before if name.startswith("checkpoints/"))
    assert before["episodes.csv"] == after["episodes.csv"]
    assert all(torch.equal(actor[k], v) for k, v in _actor(out / "policy.zip").items())


def test_other_settings_are_refused_naming_both_flags_and_fresh_starts_over(synthetic_bank, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_args(synthetic_bank, out)) == 0
    before = _files(out)
    capsys.readouterr()
    assert main([*_args(synthetic_bank, out, steps=60), "--seed", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "seed 0 (now 1)" in err and "steps_requested 40 (now 60)" in err
    assert "--resume" in err and "--fresh" in err and "Traceback" not in err
    assert _files(out) == before

    assert main([*_args(synthetic_bank, out, steps=60), "--seed", "1", "--fresh"]) == 0
    assert "--fresh: removed the earlier run" in capsys.readouterr().err
    meta = json.loads((out / "metadata.json").read_text())
    assert (meta["seed"], meta["steps"], meta["resumed_from"]) == (1, 60, [])
    assert sorted(p.name for p in (out / "checkpoints").iterdir())[0].startswith("step_000000060")


def test_run_files_without_a_checkpoint_are_refused(synthetic_bank, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "policy.zip").write_bytes(b"an earlier policy")
    assert main(_args(synthetic_bank, out)) == 2
    err = capsys.readouterr().err
    assert "policy.zip" in err and "no checkpoint to resume" in err and "--fresh" in err
    assert (out / "policy.zip").read_bytes() == b"an earlier policy"


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_an_unwritable_out_is_one_line_before_training(where, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = str(blocker / "run") if where == "under_a_file" else "/proc/no-such-process/run"
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--steps", "10", "--out", out])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "argument --out: cannot write" in err and out in err
    assert "Traceback" not in err
