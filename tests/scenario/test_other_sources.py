"""A bank from ScenarioNet-style scenes of other converters (nuScenes-like: 20 s, cones, barriers, bad boxes): the
boxes are repaired and listed, static objects are never the adversary, and a replay ego that brushes a cone has an
object crash, not a vehicle crash (the crash rate counts vehicles and VRUs, as the CAT paper's does)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scenarionet_records import dumps, make_other_source_record, write_folder

from catbench.bench.rollout import rollout
from catbench.cli import main
from catbench.env.drive import CATDriveEnv
from catbench.scenario.bank import Bank
from catbench.scenario.importer import import_scenes
from catbench.scenario.types import AgentType


@pytest.fixture(scope="module")
def bank(tmp_path_factory) -> Bank:
    root = tmp_path_factory.mktemp("other")
    src = write_folder(root / "src", {"other/0.pkl": dumps(make_other_source_record())})
    return Bank(import_scenes(src, root / "bank", test_fraction=0.0, progress=False))


def test_cones_and_barriers_are_objects_and_never_the_adversary(bank):
    assert bank.ids() == ["scene-n@w0", "scene-n@w91"]  # 201 frames: two windows, the last 19 frames dropped
    for scenario in bank.scenarios():
        types = dict(zip(scenario.track_id, scenario.agent_type, strict=True))
        assert types["cone"] == AgentType.OTHER and types["barrier"] == AgentType.OTHER
        # the cone is the track closest to the SDC's path (0.9 m), the car the closest vehicle (3.5 m)
        assert scenario.adversary_rule == "closest_to_sdc_path" and scenario.track_id[scenario.adversary] == "car"


def test_swapped_box_is_repaired_and_every_repair_listed(bank, capsys):
    s = bank.load("scene-n@w0")
    assert (s.length[s.sdc], s.width[s.sdc]) == (np.float32(4.6), np.float32(1.9))
    assert main(["scenarios", "info", str(bank.path), "--json"]) == 0
    repairs = json.loads(capsys.readouterr().out)["repairs"]
    assert repairs == bank.manifest["repairs"]
    listed = {(r["scenario_id"], r["track_id"], r["field"], r["action"]) for r in repairs}
    expected = {("scene-n@w0", "car", "length", "median"), ("scene-n@w0", "car", "width", "median")}
    for window in ("scene-n@w0", "scene-n@w91"):  # the car's bad frames (50..60) lie in the first window only
        expected.add((window, "ego", "length/width", "swap"))
        expected |= {(window, "walker", name, "default") for name in ("length", "width", "height")}
    assert listed == expected
    assert all(r["file"] == "other/0.pkl" for r in repairs)


def test_replay_brushing_a_cone_is_an_object_crash_not_a_vehicle_crash(bank):
    result = rollout("replay", bank, split=None, seed=0)
    first, second = result.rows
    assert first.crash_object and not first.crash_vehicle and not first.crash_vru
    assert first.crashed_with == ("cone",)
    # the ego's front (2.3 m ahead of its centre, 1 m a frame from -10 m at frame 0) reaches the cone's back
    # (x = 40 - 10 - 0.2 in window coordinates) at frame 37.5
    assert first.first_object_crash_frame == 38 and first.first_crash_frame == -1
    assert first.is_success and not first.out_of_road  # the contact does not end the episode by default
    assert not (second.crash_object or second.crashed)
    assert result.summary["crash_rate"] == 0.0 and result.summary["crash_vehicle_rate"] == 0.0
    assert result.summary["crash_object_rate"] == 0.5


def test_the_swapped_box_would_also_have_hit_the_barrier(bank):
    s = bank.load("scene-n@w0")
    length, width = s.length.copy(), s.width.copy()
    length[s.sdc], width[s.sdc] = s.width[s.sdc], s.length[s.sdc]  # the logged 1.9 x 4.6 m: right side at -2.3 m
    env = CATDriveEnv(bank, split=None, ego_control="replay")
    env.reset(seed=0, options={"scenario": s.replace(length=length, width=width)})
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        done = terminated or truncated
    assert info["crashed_with"] == ("cone", "barrier") and not info["crash_vehicle"]


def test_object_contact_ends_the_episode_when_configured(bank):
    result = rollout("replay", bank, seed=0, scenario_ids=["scene-n@w0"], config={"terminate_on_object_crash": True})
    (row,) = result.rows
    assert row.crash_object and row.frames == 38 and not row.is_success
