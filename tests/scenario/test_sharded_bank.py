"""The sharded bank format (catbench-bank/2) against the folder bank, and the executor's local behaviour."""

from __future__ import annotations

import json
import tarfile

import pytest
from scenarionet_records import dumps, make_record, write_folder

from catbench.errors import CatbenchError
from catbench.scenario.bank import BANK_FORMAT, SHARDED_FORMAT, Bank
from catbench.scenario.executor import Executor, Outcome, run_all, run_units
from catbench.scenario.importer import import_scenes
from catbench.scenario.io import scenario_to_arrays
from catbench.scenario.synth import build_synthetic_bank
from catbench.scenario.types import ScenarioError


@pytest.fixture(scope="module")
def banks(tmp_path_factory):
    root = tmp_path_factory.mktemp("sharded")
    folder = Bank(build_synthetic_bank(root / "folder", n=7, seed=3))
    sharded = Bank(build_synthetic_bank(root / "sharded", n=7, seed=3, shard_size=3))
    return folder, sharded


def test_shards_hold_the_folder_banks_bytes_and_read_back_bitwise_equal(banks):
    folder, sharded = banks
    assert (folder.manifest["format"], sharded.manifest["format"]) == (BANK_FORMAT, SHARDED_FORMAT)
    assert [s["n"] for s in sharded.manifest["shards"]] == [3, 3, 1]
    assert sharded.entries == folder.entries and sharded.sha256 == folder.sha256
    for sid in folder.ids():
        assert sharded._read(sharded.entry(sid))[0] == (folder.path / folder.entry(sid).file).read_bytes()
        a, b = scenario_to_arrays(folder.load(sid)), scenario_to_arrays(sharded.load(sid))
        assert a.keys() == b.keys()
        for name, value in a.items():  # every field, the map's and the lights' included: dtype, shape and bits
            assert (value.dtype, value.shape, value.tobytes()) == (b[name].dtype, b[name].shape, b[name].tobytes())


def test_untarred_shards_are_the_folder_banks_scenario_files(banks, tmp_path):
    folder, sharded = banks
    for shard in sharded.manifest["shards"]:
        with tarfile.open(sharded.path / shard["file"]) as tar:
            tar.extractall(tmp_path, filter="data")
    names = sorted(p.name for p in (tmp_path / "scenarios").iterdir())
    assert names == sorted(p.name for p in (folder.path / "scenarios").iterdir())
    assert all((tmp_path / "scenarios" / n).read_bytes() == (folder.path / "scenarios" / n).read_bytes() for n in names)


def test_info_reads_the_index_and_a_changed_shard_is_reported(banks, tmp_path):
    folder, sharded = banks
    info = sharded.info()
    assert info["n_shards"] == 3 and info["splits"] == folder.info()["splits"]
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("manifest.json", "index.npz"):
        (copy / name).write_bytes((sharded.path / name).read_bytes())
    (copy / "shards").mkdir()
    for shard in sharded.manifest["shards"]:
        (copy / shard["file"]).write_bytes((sharded.path / shard["file"]).read_bytes())
    last = sharded.ids()[-1]
    shard, offset, size = sharded._where[last]
    blob = bytearray((copy / shard).read_bytes())
    blob[offset + size // 2] ^= 0xFF
    (copy / shard).write_bytes(bytes(blob))
    bank = Bank(copy)
    assert len(bank) == 7  # opening reads the index only
    with pytest.raises(ScenarioError, match="sha256 differs"):
        bank.load(last)
    assert bank.load(bank.ids()[0]).scenario_id == bank.ids()[0]


def _record_files() -> dict[str, bytes]:
    files = {f"{i}.pkl": dumps(make_record(scene_id=f"scene-{i}")) for i in range(6)}
    files["6.pkl"] = dumps(make_record(scene_id="scene-2"))  # a duplicate of 2.pkl
    files["7.pkl"] = b"garbage"
    return files


def test_a_sharded_import_is_the_folder_import_bank(tmp_path):
    src = write_folder(tmp_path / "src", _record_files())
    folder = Bank(import_scenes(src, tmp_path / "folder", progress=False, test_fraction=0.5))
    sharded = Bank(import_scenes(src, tmp_path / "sharded", progress=False, test_fraction=0.5, shard_size=3,
                                 executor=Executor(workers=2)))  # fmt: skip
    assert sharded.sha256 == folder.sha256 and sharded.entries == folder.entries
    drop = ("format", "n_shards")
    assert {k: v for k, v in sharded.info().items() if k not in drop} == {
        k: v for k, v in folder.info().items() if k not in drop}  # fmt: skip
    assert all(sharded.load(s).n_agents == folder.load(s).n_agents for s in folder.ids())


def _fails_on_two(_state, unit: int) -> int:
    if unit == 2:
        raise ScenarioError("scene 2 is broken")
    return unit * 10


def test_a_failed_unit_is_reported_and_the_others_kept():
    outcomes = sorted(run_units(Executor(workers=2), _fails_on_two, range(5)), key=lambda o: o.unit)
    assert [o.value for o in outcomes] == [0, 10, None, 30, 40]
    assert outcomes[2] == Outcome(2, error="scene 2 is broken")
    with pytest.raises(CatbenchError, match="1 of 5 units failed: unit 2: scene 2 is broken"):
        run_all(Executor(), _fails_on_two, range(5), "unit")


def test_ray_missing_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "ray", None)
    with pytest.raises(CatbenchError, match=r"ray is not installed \(pip install 'catbench\[ray\]'\)"):
        list(run_units(Executor("ray"), _fails_on_two, range(2)))
    with pytest.raises(CatbenchError, match="--address: only with --executor ray"):
        Executor("local", address="ray://x:10001").validate()


def test_bank_opens_the_old_manifest_format_unchanged(banks):
    folder, _ = banks
    manifest = json.loads((folder.path / "manifest.json").read_text())
    assert manifest["format"] == BANK_FORMAT and len(manifest["scenarios"]) == 7 and "shards" not in manifest
