"""The CAT paper's 500 WOMD scenes: one import (the session fixture) and one pass over the archive to check it.

Expectations come from the data README (497 unique scenes, duplicates 105/311 and 377/447/465, the leak-free
399 / 98 split) and from the source pickles themselves (round trip on valid frames: 1 cm, 1e-4 rad).
"""

from __future__ import annotations

import re
import tarfile
from dataclasses import dataclass, field

import numpy as np
import pytest

from catbench.scenario.types import AgentType, wrap_angle
from catbench.scenario.unpickle import safe_loads

pytestmark = pytest.mark.womd

POSITION_TOL = 0.01  # m
HEADING_TOL = 1e-4  # rad
SIZES = ("length", "width", "height")


@dataclass
class ArchivePass:
    """What one pass over the archive found: the scene id of every file, and the worst round-trip errors."""

    scene_of_file: dict[int, str] = field(default_factory=dict)
    checked: int = 0
    position_error: float = 0.0
    heading_error: float = 0.0
    velocity_error: float = 0.0
    size_error: float = 0.0
    map_error: float = 0.0
    mismatches: list[str] = field(default_factory=list)
    swapped: set[tuple[str, str]] = field(default_factory=set)

    def expect(self, condition: bool, scene: str, what: str) -> None:
        if not condition:
            self.mismatches.append(f"{scene}: {what}")


def compare(result: ArchivePass, record: dict, scenario) -> None:
    sid = scenario.scenario_id
    tracks = record["tracks"]
    ids = [str(k) for k, t in tracks.items() if t["state"]["valid"].any()]
    result.expect(list(scenario.track_id) == ids, sid, "track ids or order differ from the source")
    states = [tracks[k]["state"] for k in ids]
    valid = np.stack([s["valid"] for s in states])
    pos = np.stack([s["position"][:, :2] for s in states]).astype(np.float64)
    heading = np.stack([s["heading"] for s in states]).astype(np.float64)
    vel = np.stack([s["velocity"] for s in states])
    result.expect(np.array_equal(scenario.valid, valid), sid, "validity differs")
    v = valid
    xy = np.stack([scenario.x, scenario.y], axis=-1).astype(np.float64) + scenario.offset
    result.position_error = max(result.position_error, float(np.abs(xy[v] - pos[v]).max()))
    result.heading_error = max(result.heading_error, float(np.abs(wrap_angle(scenario.yaw[v] - heading[v])).max()))
    stored_vel = np.stack([scenario.vx, scenario.vy], axis=-1)
    result.velocity_error = max(result.velocity_error, float(np.abs(stored_vel[v] - vel[v]).max()))
    for name in ("x", "y", "yaw", "vx", "vy"):
        result.expect(bool(np.all(getattr(scenario, name)[~v] == 0)), sid, f"{name} not zero on invalid frames")
    medians = {n: np.array([np.median(s[n][s["valid"]].astype(np.float64)) for s in states]) for n in SIZES}
    # the importer's one repair WOMD needs: a vehicle whose median width exceeds its median length is turned round
    wide = np.array([tracks[k]["type"] == "VEHICLE" for k in ids]) & (medians["width"] > medians["length"])
    medians["length"], medians["width"] = (
        np.where(wide, medians["width"], medians["length"]),
        np.where(wide, medians["length"], medians["width"]),
    )
    result.swapped |= {(sid, ids[i]) for i in np.flatnonzero(wide)}
    for name in SIZES:
        result.size_error = max(result.size_error, float(np.abs(getattr(scenario, name) - medians[name]).max()))
    meta = record["metadata"]
    sdc = scenario.sdc
    result.expect(scenario.track_id[sdc] == meta["sdc_id"], sid, "sdc is not metadata.sdc_id")
    result.expect(np.array_equal(scenario.offset, pos[sdc, 10]), sid, "offset is not the SDC's frame-10 position")
    other = [o for o in meta["objects_of_interest"] if o != meta["sdc_id"]]
    result.expect(scenario.track_id[scenario.adversary] == other[0], sid, "adversary is not the object of interest")
    result.expect(scenario.adversary_rule == "objects_of_interest", sid, "adversary rule")
    types = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.CYCLIST}
    result.expect(list(scenario.agent_type) == [types[tracks[k]["type"]] for k in ids], sid, "agent types")
    road = scenario.road_map
    features = record["map_features"]
    result.expect(list(road.feature_id) == [str(k) for k in features], sid, "map features differ from the source")
    for f, feature in enumerate(features.values()):
        if "polyline" in feature:
            line = road.polyline(f).astype(np.float64) + scenario.offset
            source = feature["polyline"][:, :2].astype(np.float64)
            if line.shape != source.shape:
                result.mismatches.append(f"{sid}: feature {f} has {len(line)} points, source {len(source)}")
                continue
            result.map_error = max(result.map_error, float(np.abs(line - source).max()))
    lights = record["dynamic_map_states"]
    result.expect(scenario.traffic_lights.lane.shape[0] == len(lights), sid, "traffic light count")
    result.checked += 1


@pytest.fixture(scope="module")
def archive_pass(womd_source, womd_bank) -> ArchivePass:
    kept = {e.source_file: e.id for e in womd_bank.entries}
    result = ArchivePass()
    with tarfile.open(womd_source, mode="r|*") as archive:
        for member in archive:
            match = re.fullmatch(r"raw_scenes_500/(\d+)\.pkl", member.name)
            if not member.isfile() or match is None:
                continue
            record = safe_loads(archive.extractfile(member).read(), member.name)
            result.scene_of_file[int(match.group(1))] = record["id"]
            if member.name in kept:
                compare(result, record, womd_bank.load(kept[member.name]))
    return result


def test_import_counts_skips_and_duplicates(womd_bank):
    info = womd_bank.info()
    assert info["n_scenarios"] == 497 and len(set(womd_bank.ids())) == 497
    assert info["skipped"] == []
    assert info["duplicates"] == [
        {
            "scene_id": "a9e13dda031b58d4",
            "files": ["raw_scenes_500/105.pkl", "raw_scenes_500/311.pkl"],
            "kept": "raw_scenes_500/105.pkl",
        },
        {
            "scene_id": "f73a30c41d57fc09",
            "files": ["raw_scenes_500/377.pkl", "raw_scenes_500/447.pkl", "raw_scenes_500/465.pkl"],
            "kept": "raw_scenes_500/377.pkl",
        },
    ]
    assert set(info) >= {"n_scenarios", "splits", "skipped", "duplicates", "sha256"}
    assert womd_bank.manifest["split_rule"] == "cat500"


def test_split_is_the_readme_rule_without_leak(womd_bank, archive_pass):
    files = archive_pass.scene_of_file
    assert sorted(files) == list(range(500))
    train = {files[i] for i in range(400)}
    test = {files[i] for i in range(400, 500)} - train
    assert womd_bank.info()["splits"] == {"train": 399, "test": 98}
    assert set(womd_bank.ids("train")) == train and set(womd_bank.ids("test")) == test
    assert not set(womd_bank.ids("train")) & set(womd_bank.ids("test"))


def test_round_trip_against_the_source_pickles(archive_pass):
    assert archive_pass.checked == 497
    assert archive_pass.mismatches == []
    assert archive_pass.position_error <= POSITION_TOL
    assert archive_pass.heading_error <= HEADING_TOL
    assert archive_pass.velocity_error <= 1e-6
    assert archive_pass.size_error <= 1e-5
    assert archive_pass.map_error <= POSITION_TOL


def test_the_only_box_repairs_are_the_swaps_of_vehicles_wider_than_long(womd_bank, archive_pass):
    repairs = womd_bank.info()["repairs"]
    assert {r["action"] for r in repairs} <= {"swap"}  # no NaN or non-positive size on a valid WOMD frame
    assert {(r["scenario_id"], r["track_id"]) for r in repairs} == archive_pass.swapped
    assert len(repairs) == len(archive_pass.swapped)


def test_every_scene_validates_and_is_recentred(womd_bank):
    for scenario in womd_bank.scenarios():
        assert scenario.x[scenario.sdc, 10] == 0.0 and scenario.y[scenario.sdc, 10] == 0.0
        assert scenario.n_frames == 91 and scenario.source.startswith("waymo:raw_scenes_500/")
