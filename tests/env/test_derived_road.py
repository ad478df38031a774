"""The env on roads the importer derived from lane polygons (a source without road edges, links or widths): the
logged ego drives them without leaving the road, and an ego steered off the polygons hits a curb."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from catbench import testing as T
from catbench.bench.rollout import rollout
from catbench.env.drive import CATDriveEnv
from catbench.scenario.bank import Bank
from catbench.scenario.importer import import_scenes


@pytest.fixture(scope="module")
def bank(tmp_path_factory) -> Bank:
    road, junction = T.two_lane_road(), T.t_junction_lanes()
    turn = np.concatenate([junction["n_in"][-40:], junction["n_right"][1:], junction["e_out"][1:]])
    records = {
        "road.pkl": T.lane_polygon_record(
            road, {"ego": T.path_track(road["east"], 8.0, 20.0), "car": T.path_track(road["north"], 8.0, 30.0)},
            scene_id="road",
        ),
        "junction.pkl": T.lane_polygon_record(
            junction, {"ego": T.path_track(turn, 6.0), "car": T.path_track(junction["w_in"], 6.0)},
            scene_id="junction",
        ),
    }  # fmt: skip
    root = tmp_path_factory.mktemp("derived")
    (root / "src").mkdir()
    for name, record in records.items():
        (root / "src" / name).write_bytes(pickle.dumps(record, protocol=4))
    return Bank(import_scenes(root / "src", root / "bank", test_fraction=0.0, progress=False))


def test_the_bank_has_curbs_where_the_source_had_none(bank):
    for scenario in bank.scenarios():
        assert len(scenario.road_map.edge_segments()) > 500


def test_replay_of_the_logged_ego_finishes_on_the_road(bank):
    result = rollout("replay", bank, split=None, seed=0)
    assert len(result.rows) == 2
    for row in result.rows:
        assert not row.out_of_road and not row.crashed and row.is_success


def test_an_ego_steered_off_the_polygons_leaves_the_road_at_a_curb(bank):
    env = CATDriveEnv(bank, split=None, ego_control="policy")
    env.reset(seed=0, options={"scenario_id": "road"})
    for _ in range(40):  # full right lock at the logged 8 m/s: the box reaches y = -1.75 within a second
        _, _, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        if terminated or truncated:
            break
    assert info["out_of_road"] and info["out_of_road_cause"] == "curb"
    assert 0 < info["out_of_road_frame"] <= 15 and abs(info["lateral"]) < 10.0
