"""`--executor ray` (a local Ray instance of 2 CPUs) against `--executor local`: the same rows, the same bank."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from catbench.cli import main
from catbench.scenario.executor import Executor, run_units

pytestmark = pytest.mark.usefixtures("ray_instance")  # tests/conftest.py: fails under CI=true without ray

TIME_COLUMNS = ("gen_time_s", "gen_cpu_s")


@pytest.fixture(scope="module")
def bank20(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ray") / "bank"
    assert main(["scenarios", "synth", "--out", str(out), "--n", "20", "--seed", "1", "--test-fraction", "1"]) == 0
    return out


def _csv_without(path: Path, columns: tuple[str, ...] = ()) -> list[list[str]]:
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in columns]
    return [[row[i] for i in keep] for row in rows]


def test_generation_rows_on_ray_are_the_local_rows(bank20, tmp_path):
    common = ["bench", "generation", "--bank", str(bank20), "--split", "test", "--methods", "raw,cat1", "--agents",
              "replay", "--no-progress"]  # fmt: skip
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    assert main([*common, "--out", str(tmp_path / "ray"), "--executor", "ray", "--workers", "2"]) == 0
    local, ray = (_csv_without(tmp_path / d / "episodes.csv", TIME_COLUMNS) for d in ("local", "ray"))
    assert len(local) == 1 + 20 * 2 and ray == local


def test_eval_rows_on_ray_are_the_local_rows(bank20, tmp_path):
    common = ["eval", "--agent", "idm", "--bank", str(bank20), "--split", "test", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    assert main([*common, "--out", str(tmp_path / "ray"), "--executor", "ray", "--workers", "2"]) == 0
    local = (tmp_path / "local" / "episodes.csv").read_bytes()
    assert local.count(b"\n") == 1 + 20 * 2 and (tmp_path / "ray" / "episodes.csv").read_bytes() == local


def _dies_once(_state, unit: tuple[str, int]) -> int:
    """Kills its worker process the first time it runs (a lost node, an out-of-memory kill), then succeeds."""
    marker, value = unit
    if not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)
    return value


def test_a_unit_whose_worker_dies_is_retried(ray_instance, tmp_path):
    import sys

    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's workers cannot import a test module
    outcomes = list(run_units(Executor("ray", workers=2), _dies_once, [(str(tmp_path / "died"), 7)]))
    assert [(o.value, o.error) for o in outcomes] == [(7, None)]
