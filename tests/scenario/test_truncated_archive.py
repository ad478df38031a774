"""A source that holds less than it should is an error, not a smaller bank: an archive that ends early, and a
CAT-500-named source missing files (which the "auto" rule would otherwise split by hash without a word). With
`allow_partial` / `--allow-partial` it is used, with warnings that say what is missing and which split rule holds."""

from __future__ import annotations

import numpy as np
import pytest
from scenarionet_records import dumps, make_record, write_folder, write_tar

from catbench.cli import main
from catbench.scenario.bank import Bank
from catbench.scenario.importer import import_scenes
from catbench.scenario.types import ScenarioError

WOMD_HEAD_BYTES = 5_000_000


def _files(n: int) -> dict[str, bytes]:
    """CAT-named scene pickles with incompressible padding, so that half an .xz archive holds whole members."""
    rng = np.random.default_rng(0)
    files = {}
    for i in range(n):
        record = make_record(f"scene-{i}")
        record["metadata"]["padding"] = rng.bytes(20_000)
        files[f"raw_scenes_500/{i}.pkl"] = dumps(record)
    return files


@pytest.fixture
def truncated(tmp_path):
    whole = write_tar(tmp_path / "whole.tar.xz", _files(6), mode="w:xz").read_bytes()
    path = tmp_path / "raw_scenes_500.tar.xz"
    path.write_bytes(whole[: len(whole) // 2])
    return path


def test_an_archive_that_ends_early_is_an_error_naming_it_and_the_last_member(truncated, tmp_path):
    with pytest.raises(ScenarioError) as err:
        import_scenes(truncated, tmp_path / "bank", progress=False)
    message = str(err.value)
    assert str(truncated) in message and "archive unreadable after member raw_scenes_500/1.pkl" in message
    assert "--allow-partial" in message
    assert not (tmp_path / "bank").exists()


def test_allow_partial_imports_what_was_read_and_says_which_split_rule(truncated, tmp_path):
    bank = Bank(import_scenes(truncated, tmp_path / "bank", progress=False, allow_partial=True))
    assert len(bank) == 2 and bank.manifest["split_rule"] == "hash"
    notes = bank.manifest["partial"]
    assert any("after member raw_scenes_500/1.pkl" in n for n in notes)
    assert any("2 of the 500 CAT files" in n and "split rule hash used, not cat500" in n for n in notes)


def test_an_incomplete_cat500_folder_never_falls_back_to_hash_silently(tmp_path):
    source = write_folder(tmp_path / "raw_scenes_500", {k.split("/")[1]: v for k, v in _files(3).items()})
    with pytest.raises(ScenarioError, match="3 of the 500 CAT files .* split rule hash used, not cat500"):
        import_scenes(source, tmp_path / "bank", progress=False)
    other = write_folder(tmp_path / "mine", {k.split("/")[1]: v for k, v in _files(3).items()})
    assert Bank(import_scenes(other, tmp_path / "b2", progress=False)).manifest.get("partial") is None


def test_commands_refuse_a_truncated_bank_unless_allowed(truncated, capsys):
    assert main(["rollout", "--bank", str(truncated), "--agent", "replay", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(truncated) in err and "after member raw_scenes_500/1.pkl" in err
    assert main(["rollout", "--bank", str(truncated), "--agent", "replay", "--quiet", "--allow-partial"]) == 0
    out, err = capsys.readouterr()
    assert "imported-partial bank" in out
    assert "warning: " in err and "split rule hash used, not cat500" in err
    # The partial import is cached apart: without the flag the source is still refused.
    assert main(["rollout", "--bank", str(truncated), "--agent", "replay", "--quiet"]) == 2


@pytest.mark.womd
def test_the_head_of_the_womd_archive_is_refused_unless_allowed(womd_source, tmp_path, capsys):
    if womd_source.is_dir():
        pytest.skip("the WOMD scenes are a folder here, not the .tar.xz archive")
    head = tmp_path / womd_source.name
    with open(womd_source, "rb") as whole:
        head.write_bytes(whole.read(WOMD_HEAD_BYTES))
    assert main(["rollout", "--bank", str(head), "--agent", "replay", "--limit", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(head) in err and "archive unreadable after member raw_scenes_500/" in err
    args = ["rollout", "--bank", str(head), "--agent", "replay", "--limit", "1", "--quiet", "--allow-partial"]
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert "womd-partial bank" in out and "split rule hash used, not cat500" in err
