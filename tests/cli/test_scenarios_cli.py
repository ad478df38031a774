"""`python -m catbench scenarios import|info|synth`: arguments, output contract, exit codes."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from catbench.cli import main
from catbench.constants import SCENARIOS_ENV_VAR
from catbench.scenario.bank import Bank


def _records():
    path = Path(__file__).resolve().parents[1] / "scenario" / "scenarionet_records.py"
    spec = importlib.util.spec_from_file_location("cli_scenarionet_records", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """Two good scenes (one of 20 s), one truncated file, and a duplicate, as a .tar.gz."""
    r = _records()
    good = r.dumps(r.make_record("a"))
    files = {
        "set/1.pkl": good,
        "set/2.pkl": r.dumps(r.make_record("long", n_frames=201)),
        "set/3.pkl": good[:100],
        "set/4.pkl": good,
    }
    return r.write_tar(tmp_path_factory.mktemp("cli") / "scenes.tar.gz", files)


def test_import_then_info_json(tmp_path, source, capsys):
    out = tmp_path / "bank"
    assert main(["scenarios", "import", "--src", str(source), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"bank {out.resolve()}: 3 scenarios" in text
    assert "skipped: 1, duplicate scene ids: 1" in text
    assert "skipped set/3.pkl: truncated pickle" in text
    assert "duplicate a: set/1.pkl, set/4.pkl (kept set/1.pkl)" in text

    assert main(["scenarios", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"n_scenarios", "splits", "skipped", "duplicates", "sha256"} <= set(info)
    assert info["n_scenarios"] == 3 and info["splits"]["train"] + info["splits"]["test"] == 3
    assert info["skipped"] == [{"file": "set/3.pkl", "reason": info["skipped"][0]["reason"]}]
    assert info["duplicates"] == [{"scene_id": "a", "files": ["set/1.pkl", "set/4.pkl"], "kept": "set/1.pkl"}]
    assert info["sha256"] == Bank(out).sha256

    assert main(["scenarios", "info", str(out)]) == 0
    assert "3 scenarios" in capsys.readouterr().out


def test_import_options(tmp_path, source, capsys):
    out = tmp_path / "bank"
    args = ["scenarios", "import", "--src", str(source), "--out", str(out), "--quiet", "--window-stride", "50"]
    assert main([*args, "--test-fraction", "1.0"]) == 0
    bank = Bank(out)
    assert sorted(bank.ids()) == ["a", "long@w0", "long@w100", "long@w50"]
    assert bank.ids("train") == [] and bank.manifest["window_stride"] == 50


def test_src_defaults_to_the_environment_variable(tmp_path, source, monkeypatch, capsys):
    monkeypatch.setenv(SCENARIOS_ENV_VAR, str(source))
    assert main(["scenarios", "import", "--out", str(tmp_path / "bank"), "--quiet"]) == 0
    assert len(Bank(tmp_path / "bank")) == 3


def test_errors_exit_2_with_a_message(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(SCENARIOS_ENV_VAR, raising=False)
    assert main(["scenarios", "import", "--out", str(tmp_path / "b")]) == 2
    assert "no scene source: pass --src PATH" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["scenarios", "import", "--src", str(empty), "--out", str(tmp_path / "b")]) == 2
    assert "no scene pickles" in capsys.readouterr().err
    assert main(["scenarios", "info", str(empty), "--json"]) == 2  # not a bank: a source to import, and empty
    assert "no scene pickles" in capsys.readouterr().err


@pytest.mark.parametrize("command", [[], ["import"], ["info"], ["synth"]])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["scenarios", *command, "--help"])
    assert exit_.value.code == 0
    assert "usage: python -m catbench scenarios" in capsys.readouterr().out


def test_help_through_python_m():
    done = subprocess.run(
        [sys.executable, "-m", "catbench", "scenarios", "import", "--help"], capture_output=True, text=True, check=True
    )
    assert "--window-stride" in done.stdout and "--test-fraction" in done.stdout


def test_synth_is_deterministic_per_seed(tmp_path, capsys):
    for name in ("a", "b"):
        assert main(["scenarios", "synth", "--out", str(tmp_path / name), "--n", "3", "--seed", "7"]) == 0
    assert "3 scenarios" in capsys.readouterr().out
    assert Bank(tmp_path / "a").sha256 == Bank(tmp_path / "b").sha256


def test_info_resolves_a_bank_like_every_command(tmp_path, source, monkeypatch, capsys):
    # The tarball is imported once into the cache, as --bank does elsewhere: two good scenes plus the duplicate's
    # first copy give 3 scenarios, the truncated file is skipped.
    monkeypatch.delenv(SCENARIOS_ENV_VAR, raising=False)
    assert main(["scenarios", "info", str(source), "--json"]) == 0
    from_tarball = json.loads(capsys.readouterr().out)
    assert from_tarball["n_scenarios"] == 3 and len(from_tarball["skipped"]) == 1
    assert main(["scenarios", "info", "--bank", str(source), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sha256"] == from_tarball["sha256"]
    monkeypatch.setenv(SCENARIOS_ENV_VAR, str(source))
    assert main(["scenarios", "info", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sha256"] == from_tarball["sha256"]
    assert main(["scenarios", "info", str(source), "--bank", str(source)]) == 2
    assert "not both" in capsys.readouterr().err


def test_run_names_each_skipped_file_and_why(tmp_path, source, capsys):
    out = tmp_path / "bank"
    assert main(["scenarios", "import", "--src", str(source), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    args = ["run", "--bank", str(out), "--split", "train", "--limit", "1", "--agents", "replay", "--methods", "raw",
            "--quiet", "--out", str(tmp_path / "run")]  # fmt: skip
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "skipped: 1, duplicate scene ids: 1" in text
    assert "    skipped set/3.pkl: truncated pickle" in text
