"""`scenarios import` and `synth` on a local Ray instance (2 CPUs) give the bank the local executor writes."""

from __future__ import annotations

import pytest
from scenarionet_records import dumps, make_record, write_folder

from catbench.cli import main
from catbench.scenario.bank import Bank
from catbench.scenario.synth import build_synthetic_bank

pytestmark = pytest.mark.usefixtures("ray_instance")  # tests/conftest.py: fails under CI=true without ray


def test_import_and_synth_on_ray_give_the_local_bank(tmp_path):
    files = {f"{i}.pkl": dumps(make_record(scene_id=f"scene-{i}")) for i in range(5)} | {"5.pkl": b"not a pickle"}
    src = write_folder(tmp_path / "src", files)
    assert main(["scenarios", "import", "--src", str(src), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    assert main(["scenarios", "import", "--src", str(src), "--out", str(tmp_path / "ray"), "--quiet",
                 "--executor", "ray", "--workers", "2", "--shard-size", "2"]) == 0  # fmt: skip
    local, ray = Bank(tmp_path / "local"), Bank(tmp_path / "ray")
    assert ray.sharded and ray.sha256 == local.sha256 and ray.info()["skipped"] == local.info()["skipped"]
    assert main(["scenarios", "synth", "--out", str(tmp_path / "s"), "--n", "6", "--executor", "ray", "--shard-size",
                 "2"]) == 0  # fmt: skip
    assert Bank(tmp_path / "s").sha256 == Bank(build_synthetic_bank(tmp_path / "f", n=6, seed=0)).sha256
