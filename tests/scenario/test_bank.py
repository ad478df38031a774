"""The bank on disk: round trip, manifest and bank sha256, atomic writes, tamper and corruption detection."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest
from scenarionet_records import make_record

from catbench.scenario.bank import MANIFEST, Bank, BankReport, write_bank
from catbench.scenario.importer import convert_record
from catbench.scenario.io import load_scenario, scenario_bytes
from catbench.scenario.types import RoadMap, Scenario, ScenarioError, TrafficLights


@pytest.fixture(scope="module")
def scenarios() -> list[Scenario]:
    windows = convert_record(make_record("long", n_frames=201), "src/long.pkl", window_stride=40).scenarios
    short = convert_record(make_record("short"), "src/short.pkl").scenarios
    return windows + short  # long@w0, @w40, @w80, @w110... and "short"


def items(scenarios, splits=None):
    splits = splits or ["train" if i % 2 == 0 else "test" for i in range(len(scenarios))]
    return [(s, split, f"src/{s.source_scene_id}.pkl") for s, split in zip(scenarios, splits, strict=True)]


def assert_same_scenario(a: Scenario, b: Scenario) -> None:
    for f in dataclasses.fields(Scenario):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, RoadMap | TrafficLights):
            for sub in dataclasses.fields(x):
                u, v = getattr(x, sub.name), getattr(y, sub.name)
                assert u.dtype == v.dtype, sub.name
                np.testing.assert_array_equal(u, v, err_msg=sub.name)
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y and type(x) is type(y), f.name


def test_round_trip_and_manifest(tmp_path, scenarios):
    report = BankReport(skipped=[{"file": "bad.pkl", "reason": "r"}], duplicates=[])
    bank = Bank(write_bank(items(scenarios), tmp_path / "bank", source="test:src", report=report))
    assert bank.ids() == [s.scenario_id for s in scenarios]
    for s in scenarios:
        assert_same_scenario(s, bank.load(s.scenario_id))
        entry = bank.entry(s.scenario_id)
        blob = (bank.path / entry.file).read_bytes()
        assert entry.sha256 == hashlib.sha256(blob).hexdigest() and entry.n_agents == s.n_agents
        assert entry.source_scene_id == s.source_scene_id and entry.source_file == f"src/{s.source_scene_id}.pkl"
    info = bank.info()
    assert info["n_scenarios"] == len(scenarios) and info["skipped"] == report.skipped
    assert info["splits"] == {"train": len(bank.ids("train")), "test": len(bank.ids("test"))}
    assert [s.scenario_id for s in bank.scenarios("test")] == bank.ids("test")
    lines = sorted(f"{e.id} {e.split} {e.sha256}" for e in bank.entries)
    assert bank.sha256 == hashlib.sha256("\n".join(lines).encode()).hexdigest()


def test_npz_files_are_deterministic_and_pickle_free(tmp_path, scenarios):
    assert scenario_bytes(scenarios[0]) == scenario_bytes(scenarios[0])
    a = Bank(write_bank(items(scenarios), tmp_path / "a", source="s"))
    b = Bank(write_bank(list(reversed(items(scenarios))), tmp_path / "b", source="s"))
    assert a.sha256 == b.sha256  # names content and split, not write order
    for e in a.entries:
        assert (a.path / e.file).read_bytes() == (b.path / b.entry(e.id).file).read_bytes()
        with np.load(a.path / e.file, allow_pickle=False) as data:
            assert all(data[k].dtype != object for k in data.files)


def test_sha256_changes_with_the_split(tmp_path, scenarios):
    a = Bank(write_bank(items(scenarios), tmp_path / "a", source="s"))
    flipped = ["test" if i % 2 == 0 else "train" for i in range(len(scenarios))]
    b = Bank(write_bank(items(scenarios, flipped), tmp_path / "b", source="s"))
    assert a.sha256 != b.sha256


def test_existing_bank_is_replaced_atomically(tmp_path, scenarios):
    out = tmp_path / "bank"
    first = Bank(write_bank(items(scenarios[:1]), out, source="s"))
    second = Bank(write_bank(items(scenarios), out, source="s"))
    assert len(second) == len(scenarios) and second.sha256 != first.sha256
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank"]


def test_interrupted_write_leaves_the_previous_bank(tmp_path, scenarios):
    out = tmp_path / "bank"
    before = Bank(write_bank(items(scenarios[:2]), out, source="s")).sha256

    def interrupted():
        yield from items(scenarios[:3])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_bank(interrupted(), out, source="s")
    assert Bank(out).sha256 == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank"]  # temp folder removed
    with pytest.raises(ScenarioError, match="duplicate scenario id"):
        write_bank(items(scenarios[:1]) * 2, out, source="s")
    with pytest.raises(ScenarioError, match="split 'val' is not one of"):
        write_bank(items(scenarios[:1], ["val"]), out, source="s")
    assert Bank(out).sha256 == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank"]


def test_changed_or_missing_files_are_reported(tmp_path, scenarios):
    bank = Bank(write_bank(items(scenarios[:2]), tmp_path / "bank", source="s"))
    first, second = bank.entries
    path = bank.path / first.file
    blob = bytearray(path.read_bytes())
    blob[-30] ^= 0xFF
    path.write_bytes(bytes(blob))
    with pytest.raises(ScenarioError, match="sha256 differs from the manifest"):
        bank.load(first.id)
    (bank.path / second.file).unlink()
    with pytest.raises(ScenarioError, match="listed in the manifest is missing"):
        bank.load(second.id)
    with pytest.raises(ScenarioError, match="unknown scenario id 'nope'"):
        bank.load("nope")
    with pytest.raises(ScenarioError, match="split 'dev' is not one of"):
        bank.ids("dev")


def test_unreadable_scenario_file(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ScenarioError, match=f"^{path}: unreadable scenario file"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "not a catbench bank"),
        ("{not json", "invalid JSON"),
        (json.dumps({"format": "other/1"}), "field 'format' must be"),
        (json.dumps({"format": "catbench-bank/1", "scenarios": [{"id": 1}]}), "bad field 'scenarios'"),
    ],
)
def test_bad_manifests(tmp_path, content, message):
    folder = tmp_path / "bank"
    folder.mkdir()
    if content is not None:
        (folder / MANIFEST).write_text(content)
    with pytest.raises(ScenarioError, match=message):
        Bank(folder)
