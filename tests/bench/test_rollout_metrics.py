"""Rollout metrics on hand-made rows, the rows of an env's final info, CSV output, and the seeded runner."""

from __future__ import annotations

import csv
import dataclasses
import math

import pytest

from catbench.bench.metrics import crash_rate, out_of_road_rate, route_completion, success_rate, summarize
from catbench.bench.rollout import rollout, write_rows_csv
from catbench.episode import ROW_COLUMNS, EpisodeRow


def row(scenario_id="s", vehicle=False, vru=False, off=False, completion=1.0, success=True, crashed_with=()):
    return EpisodeRow(
        scenario_id=scenario_id, crash_vehicle=vehicle, crash_vru=vru, out_of_road=off,
        first_crash_frame=12 if (vehicle or vru) else -1, crashed_with=tuple(crashed_with),
        route_completion=completion, is_success=success,
    )  # fmt: skip


ROWS = [
    row("a", completion=0.97),
    row("b", vehicle=True, completion=0.4, success=False, crashed_with=("7",)),
    row("c", vru=True, completion=0.2, success=False, crashed_with=("p1",)),
    row("d", vehicle=True, vru=True, completion=0.5, success=False, crashed_with=("7", "p1")),
    row("e", off=True, completion=0.1, success=False),
]


def test_an_object_contact_is_reported_beside_the_crash_rate_never_in_it():
    cone = dataclasses.replace(row("f", crashed_with=("cone",)), crash_object=True, first_object_crash_frame=30)
    summary = summarize([*ROWS, cone])
    assert summary["crash_rate"] == pytest.approx(3 / 6) and summary["crash_vehicle_rate"] == pytest.approx(2 / 6)
    assert summary["crash_object_rate"] == pytest.approx(1 / 6)
    assert cone.as_record()["crash_object"] is True and "crash_object" in ROW_COLUMNS


def test_metrics_by_hand():
    assert crash_rate(ROWS) == pytest.approx(3 / 5)  # a vehicle or a VRU; d counts once
    assert out_of_road_rate(ROWS) == pytest.approx(1 / 5)
    assert success_rate(ROWS) == pytest.approx(1 / 5)
    assert route_completion(ROWS) == pytest.approx((0.97 + 0.4 + 0.2 + 0.5 + 0.1) / 5)
    summary = summarize(ROWS)
    assert list(summary)[:5] == ["episodes", "route_completion", "crash_rate", "out_of_road_rate", "success_rate"]
    assert summary["episodes"] == 5
    assert summary["crash_vehicle_rate"] == pytest.approx(2 / 5) and summary["crash_vru_rate"] == pytest.approx(2 / 5)


def test_empty_rows_are_nan_not_perfect():
    summary = summarize([])
    assert summary["episodes"] == 0
    assert all(math.isnan(summary[k]) for k in ("route_completion", "crash_rate", "success_rate"))


def test_row_from_info():
    info = {
        "scenario_id": "x", "crash_vehicle": True, "crash_vru": False, "out_of_road": False, "first_crash_frame": 33,
        "crashed_with": ("12",), "route_completion": 0.5, "is_success": False, "out_of_road_cause": "",
        "out_of_road_frame": -1, "frame": 33, "spawn_overlaps": 1,
    }  # fmt: skip
    r = EpisodeRow.from_info(info)
    assert r.crashed and r.first_crash_frame == 33 and r.crashed_with == ("12",) and r.frames == 33
    assert r.spawn_overlaps == 1


def test_csv_rows(tmp_path):
    path = write_rows_csv(ROWS, tmp_path / "sub" / "rows.csv")
    with path.open() as fh:
        records = list(csv.DictReader(fh))
    assert tuple(records[0]) == ROW_COLUMNS
    assert ROW_COLUMNS[:7] == (
        "scenario_id", "crash_vehicle", "crash_vru", "out_of_road", "first_crash_frame", "crashed_with",
        "route_completion",
    )  # fmt: skip
    assert [r["scenario_id"] for r in records] == list("abcde")
    assert records[3]["crashed_with"] == "7;p1" and records[1]["first_crash_frame"] == "12"
    assert float(records[0]["route_completion"]) == pytest.approx(0.97)
    assert not list(tmp_path.joinpath("sub").glob(".rows.csv.*"))  # no temporary left behind


def test_rollout_is_seeded_and_deterministic(synthetic_bank):
    first = rollout("idm", synthetic_bank, "train", seed=5, limit=3)
    again = rollout("idm", synthetic_bank, "train", seed=5, limit=3)
    assert first.rows == again.rows and len(first.rows) == 3
    assert [r.scenario_id for r in first.rows] == synthetic_bank.ids("train")[:3]
    assert first.summary == summarize(first.rows)
    assert rollout("idm", synthetic_bank, "train", seed=5, limit=0).summary["episodes"] == 0
