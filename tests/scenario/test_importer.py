"""The ScenarioNet importer on hand-built scenes: conversion rules, windows, bad files, sources and splits."""

from __future__ import annotations

import copy
import hashlib
import json
import os
import pickle

import numpy as np
import pytest
from scenarionet_records import (
    DT,
    ORIGIN,
    SDC_SPEED,
    dumps,
    make_record,
    straight,
    track,
    write_folder,
    write_tar,
    write_zip,
)

from catbench.scenario.bank import Bank, hash_split
from catbench.scenario.importer import (
    DEFAULT_SIZES,
    MAX_LANE_HALF_WIDTH,
    MPH,
    RecordError,
    convert_record,
    import_scenes,
    iter_source_records,
    natural_key,
    resolve_split_rule,
)
from catbench.scenario.types import AgentType, LaneState, MapFeatureType, ScenarioError, wrap_angle


def one(record: dict, **kwargs):
    converted = convert_record(record, "set/0.pkl", **kwargs)
    assert converted.skipped == []
    assert len(converted.scenarios) == 1
    return converted.scenarios[0]


def reason_of(record: dict) -> str:
    with pytest.raises(RecordError) as err:
        convert_record(record, "set/bad.pkl")
    assert str(err.value).startswith("set/bad.pkl: ")
    return err.value.reason


# ---------------------------------------------------------------------------------------------------------------
# Conversion of one scene


def test_recentres_on_sdc_current_position_in_float64():
    s = one(make_record())
    assert s.scenario_id == "scene-a" and s.source_scene_id == "scene-a" and s.source == "testset:set/0.pkl"
    np.testing.assert_array_equal(s.offset, np.float32(ORIGIN + [SDC_SPEED * DT * 10, 0.0]).astype(np.float64))
    assert s.offset.dtype == np.float64 and s.x.dtype == np.float32
    # SDC moves 1 m a frame: recentred x at frame t is t - 10 (to float32 rounding of the 1.2e4 m source)
    np.testing.assert_allclose(s.x[s.sdc], np.arange(91) - 10.0, atol=2e-3)
    np.testing.assert_allclose(s.y[s.sdc], 0.0, atol=2e-3)
    assert s.x[s.sdc, 10] == 0.0 and s.y[s.sdc, 10] == 0.0


def test_headings_wrapped_velocities_kept_and_invalid_frames_zeroed():
    record = make_record()
    s = one(record)
    logged = record["tracks"]["sdc"]["state"]["heading"].astype(np.float64)
    assert np.abs(s.yaw).max() <= np.pi
    np.testing.assert_allclose(s.yaw[s.sdc], wrap_angle(logged), atol=1e-6)
    np.testing.assert_allclose(s.vx[s.sdc], SDC_SPEED, atol=1e-4)
    adv = list(s.track_id).index("adv")
    np.testing.assert_allclose(s.yaw[adv][s.valid[adv]], 0.0, atol=1e-6)  # -2 pi wraps to 0
    gap = slice(40, 45)
    assert not s.valid[adv, gap].any() and s.valid[adv, 39] and s.valid[adv, 45]
    for name in ("x", "y", "yaw", "vx", "vy"):
        assert np.all(getattr(s, name)[adv, gap] == 0.0), name  # zeroed, not interpolated
    ped = list(s.track_id).index("ped")
    assert not s.valid[ped, :5].any() and np.all(s.x[ped, :5] == 0.0)


def test_agent_types_and_median_sizes():
    s = one(make_record())
    assert list(s.track_id) == ["sdc", "adv", "ped", "cyc", "cone"]
    assert list(s.agent_type) == [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST, 3]
    assert s.length[0] == np.float32(4.0)  # 9.0 on 10 of 91 frames: the median ignores it
    np.testing.assert_array_equal(s.width, np.float32([1.9, 2.0, 0.6, 0.6, 0.4]))
    np.testing.assert_array_equal(s.height, np.float32([1.5, 1.6, 1.6, 1.7, 0.8]))


def test_missing_height_gets_default_and_missing_velocity_is_derived_from_positions():
    record = make_record()
    del record["tracks"]["sdc"]["state"]["height"]
    del record["tracks"]["sdc"]["state"]["velocity"]
    s = one(record)
    assert s.height[s.sdc] == np.float32(1.5)  # DEFAULT_VEHICLE_HEIGHT
    np.testing.assert_allclose(s.vx[s.sdc], SDC_SPEED, atol=0.05)
    np.testing.assert_allclose(s.vy[s.sdc], 0.0, atol=0.05)


def test_non_finite_or_non_positive_sizes_are_left_out_of_the_median_and_listed():
    record = make_record()
    record["tracks"]["adv"]["state"]["length"][60:70] = np.nan  # frames 40..44 are invalid: 86 valid frames
    record["tracks"]["adv"]["state"]["width"][70] = -1.0
    record["tracks"]["adv"]["state"]["height"][41] = np.nan  # an invalid frame: no repair
    converted = convert_record(record, "set/0.pkl")
    s = converted.scenarios[0]
    adv = list(s.track_id).index("adv")
    assert (s.length[adv], s.width[adv], s.height[adv]) == (np.float32(4.5), np.float32(2.0), np.float32(1.6))
    assert [(r["track_id"], r["field"], r["action"]) for r in converted.repairs] == [
        ("adv", "length", "median"),
        ("adv", "width", "median"),
    ]
    assert converted.repairs[0]["detail"].startswith("10 of 86 valid frames non-finite or non-positive")


def test_a_size_with_no_usable_frame_gets_the_type_default():
    record = make_record()
    record["tracks"]["cone"]["state"]["width"][:] = 0.0
    record["tracks"]["ped"]["state"]["length"][:] = np.inf
    converted = convert_record(record, "set/0.pkl")
    s = converted.scenarios[0]
    ids = list(s.track_id)
    assert s.width[ids.index("cone")] == np.float32(DEFAULT_SIZES[AgentType.OTHER][1])
    assert s.length[ids.index("ped")] == np.float32(DEFAULT_SIZES[AgentType.PEDESTRIAN][0])
    assert {(r["track_id"], r["field"], r["action"]) for r in converted.repairs} == {
        ("cone", "width", "default"),
        ("ped", "length", "default"),
    }


def test_a_vehicle_wider_than_long_is_turned_round_but_not_a_pedestrian():
    record = make_record()
    state = record["tracks"]["adv"]["state"]
    state["length"][:], state["width"][:] = 1.7, 4.1
    record["tracks"]["ped"]["state"]["width"][:] = 0.7  # 0.6 long: a pedestrian's box may be wider than long
    converted = convert_record(record, "set/0.pkl")
    s = converted.scenarios[0]
    adv, ped = list(s.track_id).index("adv"), list(s.track_id).index("ped")
    assert (s.length[adv], s.width[adv]) == (np.float32(4.1), np.float32(1.7))
    assert (s.length[ped], s.width[ped]) == (np.float32(0.6), np.float32(0.7))
    assert converted.repairs == [
        {
            "scenario_id": "scene-a",
            "track_id": "adv",
            "field": "length/width",
            "action": "swap",
            "detail": "median width 4.1 m > median length 1.7 m; swapped",
        }
    ]


def test_well_formed_boxes_need_no_repair():
    assert convert_record(make_record(), "set/0.pkl").repairs == []


def test_adversary_from_objects_of_interest():
    s = one(make_record())
    assert s.track_id[s.adversary] == "adv" and s.adversary_rule == "objects_of_interest"


def test_adversary_without_objects_of_interest_is_closest_to_sdc_path_not_time_aligned():
    record = make_record(objects_of_interest=False)
    n = 91
    # Crosses the SDC's path at x = 60 (distance 0) at frame 80, when the SDC is 20 m further on: closest in
    # time-aligned distance is "adv" (3.5 m lateral offset), closest to the path is "crosser".
    record["tracks"]["crosser"] = track(
        straight(ORIGIN + [60.0, -40.0], (0.0, 5.0), n), np.full(n, 1.57), np.ones(n, bool)
    )
    # Even closer to the path, but not valid at the current frame: not eligible.
    late = np.arange(n) >= 20
    record["tracks"]["late"] = track(straight(ORIGIN + [5.0, 0.0], (10.0, 0.0), n), np.zeros(n), late)
    s = one(record)
    assert s.adversary_rule == "closest_to_sdc_path"
    assert s.track_id[s.adversary] == "crosser"


def test_object_of_interest_not_valid_now_falls_back_to_closest_rule():
    record = make_record()
    record["tracks"]["adv"]["state"]["valid"][10] = False
    record["tracks"]["car2"] = track(straight(ORIGIN + [-20.0, 0.0], (10.0, 0.0), 91), np.zeros(91), np.ones(91, bool))
    s = one(record)
    assert s.adversary_rule == "closest_to_sdc_path"
    assert s.track_id[s.adversary] == "car2"


def test_no_vehicle_but_sdc_skips_the_window():
    record = make_record()
    for name in ("adv",):
        record["tracks"][name]["type"] = "PEDESTRIAN"
    converted = convert_record(record, "set/0.pkl")
    assert converted.scenarios == []
    assert converted.skipped == ["window scene-a: no vehicle other than the SDC is valid at frame 10"]


def test_map_features_links_widths_speed_limits():
    rm = one(make_record()).road_map
    assert list(rm.feature_id) == ["100", "101", "102", "200", "201", "202", "300", "301", "302", "304"]
    t = MapFeatureType
    expected_types = [
        t.LANE_SURFACE_STREET,
        t.LANE_FREEWAY,
        t.LANE_SURFACE_STREET,
        t.ROAD_LINE_BROKEN_SINGLE_WHITE,
        t.ROAD_EDGE_BOUNDARY,
        t.ROAD_LINE_UNKNOWN,
        t.CROSSWALK,
        t.STOP_SIGN,
        t.ROAD_EDGE_UNKNOWN,
        t.SPEED_BUMP,
    ]
    assert list(rm.feature_type) == [int(x) for x in expected_types]  # GUARDRAIL (unknown type) left out
    assert [list(rm.links("exit", f)) for f in range(3)] == [[1], [], []]  # link to id 999 dropped
    assert [list(rm.links("entry", f)) for f in range(3)] == [[], [0], []]
    assert [list(rm.links("left", f)) for f in range(3)] == [[2], [], []]
    assert [list(rm.links("right", f)) for f in range(3)] == [[], [], [0]]
    assert all(len(rm.links(k, f)) == 0 for k in rm.LINKS for f in range(3, rm.n_features))
    np.testing.assert_allclose(rm.speed_limit[:3], [25 * MPH, np.nan, 10.0], rtol=1e-6)
    assert np.isnan(rm.speed_limit[3:]).all()
    lane0 = rm.lane_width[rm.feature_start[0] : rm.feature_start[1]]
    assert np.isnan(lane0[0]).all() and np.all(lane0[1:] == np.float32(1.75))  # 0 = unknown becomes NaN
    assert np.isnan(rm.lane_width[rm.feature_start[2] :]).all()  # lane "102" has no widths; non-lanes NaN
    rm.validate()


def test_map_geometry_recentred_polygons_open_stop_sign_one_point():
    s = one(make_record())
    rm = s.road_map
    np.testing.assert_allclose(rm.polyline(0)[:, 0], np.linspace(-100, 300, 5) - 10.0)
    np.testing.assert_allclose(rm.polyline(6), [[30, -6], [34, -6], [34, -3], [30, -3]])  # closing point dropped
    np.testing.assert_allclose(rm.polyline(7), [[25, -2]])
    np.testing.assert_allclose(rm.polyline(8), [[-10, -12], [-5, -12], [-5, -10], [-10, -12]])  # ring closed


def test_implausible_lane_half_widths_become_unknown():
    record = make_record()
    record["map_features"]["100"]["width"][2] = [MAX_LANE_HALF_WIDTH + 1.0, 1.5]
    rm = one(record).road_map
    assert np.isnan(rm.lane_width[2, 0]) and rm.lane_width[2, 1] == np.float32(1.5)


def test_traffic_lights_lanes_stop_points_and_states():
    tl = one(make_record()).traffic_lights
    assert list(tl.lane) == [0, 2]  # light on lane 555 (not in the map, no stop point) left out
    np.testing.assert_allclose(tl.stop_point, [[28.0, 0.0], [-110.0, 3.5]])  # second: lane 102's first point
    assert tl.state.dtype == np.int8
    assert list(tl.state[0, [0, 29, 30, 80, 81, 90]]) == [LaneState.STOP] * 2 + [LaneState.GO] * 2 + [0, 0]
    assert list(tl.state[1, [0, 44, 45, 90]]) == [LaneState.GO, LaneState.GO, LaneState.STOP, LaneState.STOP]


def test_metadrive_light_strings():
    record = make_record()
    record["dynamic_map_states"]["100"]["state"]["object_state"] = ["TRAFFIC_LIGHT_YELLOW"] * 91
    assert set(one(record).traffic_lights.state[0]) == {LaneState.CAUTION}


# ---------------------------------------------------------------------------------------------------------------
# Windows and frame rate


def test_long_scene_cut_into_non_overlapping_windows():
    record = make_record("long", n_frames=201)  # 20 s at 10 Hz
    converted = convert_record(record, "set/0.pkl")
    assert [s.scenario_id for s in converted.scenarios] == ["long@w0", "long@w91"]
    second = converted.scenarios[1]
    assert second.source_scene_id == "long" and second.n_frames == 91
    np.testing.assert_allclose(second.offset, np.float32(ORIGIN + [SDC_SPEED * DT * 101, 0.0]))
    np.testing.assert_allclose(second.x[second.sdc], np.arange(91) - 10.0, atol=2e-3)
    assert second.traffic_lights.state.shape == (2, 91)


def test_window_stride_gives_overlapping_windows():
    converted = convert_record(make_record("long", n_frames=201), "set/0.pkl", window_stride=50)
    assert [s.scenario_id for s in converted.scenarios] == ["long@w0", "long@w50", "long@w100"]


def test_window_without_valid_sdc_is_skipped_others_kept():
    record = make_record("long", n_frames=201)
    record["tracks"]["sdc"]["state"]["valid"][101] = False  # frame 10 of the window starting at 91
    converted = convert_record(record, "set/0.pkl")
    assert [s.scenario_id for s in converted.scenarios] == ["long@w0"]
    assert converted.skipped == ["window long@w91: SDC not valid at frame 10 of the window"]


def test_agents_absent_from_a_window_are_left_out():
    record = make_record("long", n_frames=201)
    record["tracks"]["cone"]["state"]["valid"][91:] = False
    first, second = convert_record(record, "set/0.pkl").scenarios
    assert "cone" in first.track_id and "cone" not in second.track_id


def test_short_scene_and_other_frame_rates_are_refused_with_the_reason():
    assert reason_of(make_record(n_frames=50)) == "scene scene-a has 50 frames, needs at least 91"
    assert "not at 10 Hz" in reason_of(make_record(n_frames=91, dt=0.5))
    assert "not at 10 Hz" in reason_of(make_record(n_frames=91, dt=0.05))


def test_isolated_dropped_frames_keep_the_scene_at_10_hz():
    """One 0.2 s gap (as in a few WOMD logs) keeps the scene: 91 frames at dt 0.1, every frame the record's own
    position (nothing resampled across the gap), the SDC valid throughout."""
    record = make_record()
    record["metadata"]["ts"][30:] += np.float32(0.1)
    s = one(record)
    assert s.dt == pytest.approx(0.1) and s.n_frames == 91 and s.valid[s.sdc].all()
    logged = record["tracks"]["sdc"]["state"]["position"]
    np.testing.assert_allclose(s.x[s.sdc], logged[:, 0] - s.offset[0], atol=1e-3)
    np.testing.assert_allclose(np.diff(s.x[s.sdc]), SDC_SPEED * DT, atol=1e-3)  # one frame per record sample


# ---------------------------------------------------------------------------------------------------------------
# Bad records: each names the field


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        (("tracks", "adv", "state", "heading"), "tracks['adv'].state.heading: missing field"),
        (("tracks", "adv", "state", "position"), "tracks['adv'].state.position: missing field"),
        (("tracks", "ped", "state"), "tracks['ped'].state: missing field"),
        (("tracks", "ped", "type"), "tracks['ped'].type: missing field"),
        (("metadata", "ts"), "metadata.ts: missing field"),
        (("metadata", "sdc_id"), "metadata.sdc_id: missing field (no SDC)"),
        (("map_features",), "map_features: missing field"),
        (("id",), "id: missing field"),
    ],
)
def test_missing_fields_are_named(path, expected):
    record = make_record()
    node = record
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    assert reason_of(record) == expected


def test_nan_position_on_valid_frame_is_refused():
    record = make_record()
    record["tracks"]["adv"]["state"]["position"][50, 0] = np.nan
    assert reason_of(record) == "tracks['adv'].state.position: NaN or inf on 1 valid frame(s) (first: frame 50)"


def test_nan_on_invalid_frames_is_harmless():
    record = make_record()
    record["tracks"]["adv"]["state"]["position"][41] = np.nan  # frame 41 is invalid
    s = one(record)
    assert np.isfinite(s.x).all()


def test_sdc_not_in_tracks_and_bad_shapes():
    record = make_record()
    record["metadata"]["sdc_id"] = "ghost"
    assert reason_of(record) == "metadata.sdc_id: SDC track 'ghost' is not in tracks (no SDC)"
    record = make_record()
    record["tracks"]["cyc"]["state"]["heading"] = np.zeros(90, np.float32)
    assert reason_of(record) == "tracks['cyc'].state.heading: shape (90,), expected [91]"
    record = make_record()
    record["tracks"]["cyc"]["state"]["width"] = np.zeros(90, np.float32)
    assert reason_of(record) == "tracks['cyc'].state.width: shape (90,), expected [91]"


def test_record_that_is_not_a_dict():
    with pytest.raises(RecordError, match="must be a dict, got list"):
        convert_record([1, 2], "set/bad.pkl")


# ---------------------------------------------------------------------------------------------------------------
# Sources and the bank


class Hostile:
    """Unpickling this runs `os.system(...)` under plain pickle."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_bad_files_are_skipped_with_reasons_and_good_ones_kept(tmp_path):
    marker = tmp_path / "pwned"
    nan_record = make_record("nan-scene")
    nan_record["tracks"]["sdc"]["state"]["position"][5, 1] = np.nan
    no_sdc = make_record("no-sdc")
    del no_sdc["metadata"]["sdc_id"]
    good = dumps(make_record("good-1"))
    files = {
        "1.pkl": good,
        "2.pkl": pickle.dumps({"id": "x", "payload": Hostile(marker)}),
        "3.pkl": good[: len(good) // 2],
        "4.pkl": dumps(nan_record),
        "5.pkl": dumps(no_sdc),
        "6.pkl": b"this is not a pickle\n",
        "7.pkl": dumps(make_record("good-2", n_frames=150)),
    }
    folder = write_folder(tmp_path / "src", files)
    bank = Bank(import_scenes(folder, tmp_path / "bank", progress=False))
    assert not marker.exists()
    assert sorted(bank.ids()) == ["good-1", "good-2@w0"]
    reasons = {s["file"]: s["reason"] for s in bank.info()["skipped"]}
    assert set(reasons) == {"2.pkl", "3.pkl", "4.pkl", "5.pkl", "6.pkl"}
    assert reasons["2.pkl"].startswith("refused global posix.system")
    assert reasons["3.pkl"].startswith("truncated pickle")
    assert reasons["4.pkl"] == "tracks['sdc'].state.position: NaN or inf on 1 valid frame(s) (first: frame 5)"
    assert reasons["5.pkl"] == "metadata.sdc_id: missing field (no SDC)"
    assert reasons["6.pkl"].startswith("not a pickle")
    assert [s["file"] for s in bank.info()["skipped"]] == ["2.pkl", "3.pkl", "4.pkl", "5.pkl", "6.pkl"]


def test_duplicate_scene_ids_kept_once_first_in_natural_order(tmp_path):
    files = {f"{i}.pkl": dumps(make_record("same" if i in (2, 10, 11) else f"s{i}")) for i in (1, 2, 10, 11)}
    bank = Bank(import_scenes(write_folder(tmp_path / "src", files), tmp_path / "bank", progress=False))
    assert sorted(bank.ids()) == ["s1", "same"]
    assert bank.entry("same").source_file == "2.pkl"
    assert bank.info()["duplicates"] == [{"scene_id": "same", "files": ["2.pkl", "10.pkl", "11.pkl"], "kept": "2.pkl"}]


def test_natural_key_orders_numbers_numerically():
    names = ["a/10.pkl", "a/9.pkl", "a/100.pkl", "b/1.pkl", "a/9b.pkl"]
    assert sorted(names, key=natural_key) == ["a/9.pkl", "a/9b.pkl", "a/10.pkl", "a/100.pkl", "b/1.pkl"]


def scene_files() -> dict[str, bytes]:
    return {
        "scenes/0.pkl": dumps(make_record("nuscenes-like", n_frames=201, objects_of_interest=False), protocol=5),
        "scenes/1.pkl": dumps(make_record("numpy1", dataset="waymo"), numpy1=True),
        "scenes/2.pkl": dumps(make_record("proto2"), protocol=2),
    }


def test_folder_tar_gz_tar_xz_and_zip_give_the_same_bank(tmp_path):
    files = scene_files()
    sources = [
        write_folder(tmp_path / "folder", files),
        write_tar(tmp_path / "s.tar.gz", files, "w:gz"),
        write_tar(tmp_path / "s.tar.xz", files, "w:xz"),
        write_zip(tmp_path / "s.zip", files),
    ]
    banks = [Bank(import_scenes(src, tmp_path / f"bank{i}", progress=False)) for i, src in enumerate(sources)]
    assert banks[0].ids() == ["nuscenes-like@w0", "nuscenes-like@w91", "numpy1", "proto2"]
    assert banks[0].info()["skipped"] == []
    assert len({b.sha256 for b in banks}) == 1
    assert banks[0].load("numpy1").source == "waymo:scenes/1.pkl"
    assert banks[0].load("nuscenes-like@w91").adversary_rule == "closest_to_sdc_path"


def test_scenarionet_dataset_folder_uses_summary_and_mapping(tmp_path):
    root = tmp_path / "dataset"
    records = {"sd_a.pkl": make_record("a"), "sd_b.pkl": make_record("b"), "sd_gone.pkl": None}
    summary = {name: {"id": name} for name in records}
    mapping = {"sd_a.pkl": "part_0", "sd_b.pkl": "part_1", "sd_gone.pkl": "part_1"}
    files = {
        "dataset_summary.pkl": pickle.dumps(summary),
        "dataset_mapping.pkl": pickle.dumps(mapping),
        "part_0/sd_a.pkl": dumps(records["sd_a.pkl"]),
        "part_1/sd_b.pkl": dumps(records["sd_b.pkl"]),
        "part_1/sd_not_listed.pkl": dumps(make_record("stray")),
        "part_0/dataset_summary.pkl": pickle.dumps({"sd_a.pkl": {}}),  # a sub-dataset's own summary
    }
    write_folder(root, files)
    bank = Bank(import_scenes(root, tmp_path / "bank", progress=False))
    assert sorted(bank.ids()) == ["a", "b"]
    assert bank.entry("b").source_file == "part_1/sd_b.pkl"
    assert bank.info()["skipped"] == [
        {"file": "part_1/sd_gone.pkl", "reason": "cannot read (No such file or directory)"}
    ]
    # the same dataset as a .tar.gz: the summary comes after the scenes in the stream
    ordered = dict(reversed(list(files.items())))
    tar_bank = Bank(import_scenes(write_tar(tmp_path / "d.tar.gz", ordered), tmp_path / "bank2", progress=False))
    assert tar_bank.sha256 == bank.sha256
    assert tar_bank.info()["skipped"][0]["reason"] == "listed in dataset_summary.pkl but not found in the source"


def test_iter_source_records_yields_names_and_bytes(tmp_path):
    files = scene_files()
    src = write_zip(tmp_path / "s.zip", {**files, "readme.txt": b"hi", "scenes/.hidden.pkl": b"x"})
    got = dict(iter_source_records(src))
    assert got == files


def test_empty_sources_raise_a_clear_error(tmp_path):
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    sources = [empty_dir, write_tar(tmp_path / "e.tar.gz", {}), write_tar(tmp_path / "e.tar.xz", {}, "w:xz")]
    sources.append(write_zip(tmp_path / "e.zip", {"notes.txt": b"no scenes"}))
    for src in sources:
        with pytest.raises(ScenarioError, match=r"no scene pickles \(\*\.pkl\) found"):
            import_scenes(src, tmp_path / "bank", progress=False)
    assert not (tmp_path / "bank").exists()


def test_source_with_only_bad_files_raises_and_keeps_the_previous_bank(tmp_path):
    good = Bank(
        import_scenes(write_folder(tmp_path / "ok", {"0.pkl": dumps(make_record())}), tmp_path / "bank", progress=False)
    )
    bad = write_folder(tmp_path / "bad", {"0.pkl": b"garbage"})
    with pytest.raises(ScenarioError, match="no scenario could be imported"):
        import_scenes(bad, tmp_path / "bank", progress=False)
    assert Bank(tmp_path / "bank").sha256 == good.sha256
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "bank", "ok"]  # no temp folder left


def test_truncated_archive_keeps_what_was_read_and_reports_it(tmp_path):
    files = {f"{i}.pkl": dumps(make_record(f"s{i}")) for i in range(3)}
    archive = write_tar(tmp_path / "s.tar", files, "w")
    cut = tmp_path / "cut.tar"
    member = 512 + -(-len(files["0.pkl"]) // 512) * 512  # header + padded data
    cut.write_bytes(archive.read_bytes()[: member + 1000])  # ends inside the second member
    with pytest.raises(ScenarioError, match="archive unreadable after member 0.pkl"):
        import_scenes(cut, tmp_path / "bank", progress=False)  # partial only when allowed (test_truncated_archive)
    bank = Bank(import_scenes(cut, tmp_path / "bank", progress=False, allow_partial=True))
    assert bank.ids() == ["s0"]
    problem = bank.info()["skipped"][0]
    assert problem == {
        "file": "cut.tar",
        "reason": "archive unreadable after member 0.pkl (ReadError: unexpected end of data); later members lost",
    }
    xz = write_tar(tmp_path / "s.tar.xz", files, "w:xz")
    (tmp_path / "cut.tar.xz").write_bytes(xz.read_bytes()[:100])
    with pytest.raises(ScenarioError, match="no scene pickles.*archive unreadable"):
        import_scenes(tmp_path / "cut.tar.xz", tmp_path / "bank2", progress=False)


def test_not_a_source(tmp_path):
    path = tmp_path / "scenes.txt"
    path.write_text("hello")
    with pytest.raises(ScenarioError, match="not a folder, .pkl, .zip or .tar"):
        import_scenes(path, tmp_path / "bank", progress=False)
    with pytest.raises(ScenarioError, match="no such scene source"):
        import_scenes(tmp_path / "missing", tmp_path / "bank", progress=False)


# ---------------------------------------------------------------------------------------------------------------
# Splits


def test_hash_split_is_sha256_of_the_source_scene_id():
    for scene in ("a", "b", "9410e72c551f0aec"):
        fraction = int(hashlib.sha256(scene.encode()).hexdigest()[:16], 16) / 2**64
        assert hash_split(scene, 0.3) == ("test" if fraction < 0.3 else "train")
        assert hash_split(scene, 0.0) == "train" and hash_split(scene, 1.0) == "test"


def test_hash_split_keeps_windows_of_a_scene_together(tmp_path):
    files = {f"{i}.pkl": dumps(make_record(f"long{i}", n_frames=201)) for i in range(6)}
    bank = Bank(import_scenes(write_folder(tmp_path / "s", files), tmp_path / "b", test_fraction=0.5, progress=False))
    assert bank.manifest["split_rule"] == "hash" and bank.manifest["test_fraction"] == 0.5
    for e in bank.entries:
        assert e.split == hash_split(e.source_scene_id, 0.5)
    assert len(bank) == 12 and {e.split for e in bank.entries} == {"train", "test"}


def test_split_rule_auto_detects_the_cat500_files():
    assert resolve_split_rule("auto", [f"raw_scenes_500/{i}.pkl" for i in range(500)]) == "cat500"
    assert resolve_split_rule("auto", [f"{i}.pkl" for i in range(500)]) == "cat500"
    assert resolve_split_rule("auto", [f"{i}.pkl" for i in range(499)]) == "hash"
    assert resolve_split_rule("auto", [f"{i}.pkl" for i in range(499)] + ["x/499.pkl"]) == "hash"
    assert resolve_split_rule("hash", [f"{i}.pkl" for i in range(500)]) == "hash"
    with pytest.raises(ScenarioError, match="split rule cat500 needs files named <index>.pkl"):
        resolve_split_rule("cat500", ["sd_a.pkl"])
    with pytest.raises(ScenarioError, match="is not one of"):
        resolve_split_rule("random", [])


def test_cat500_rule_train_below_400_test_once_and_not_in_train(tmp_path):
    ids = {398: "t1", 399: "dup", 400: "dup", 401: "u1", 402: "u1"}
    files = {f"raw_scenes_500/{i}.pkl": dumps(make_record(scene)) for i, scene in ids.items()}
    bank = Bank(import_scenes(write_folder(tmp_path / "s", files), tmp_path / "b", split_rule="cat500", progress=False))
    assert set(bank.ids("train")) == {"t1", "dup"} and bank.ids("test") == ["u1"]
    assert bank.entry("dup").source_file == "raw_scenes_500/399.pkl"
    assert [d["kept"] for d in bank.info()["duplicates"]] == ["raw_scenes_500/399.pkl", "raw_scenes_500/401.pkl"]
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert manifest["split_rule"] == "cat500" and manifest["test_fraction"] is None


def test_bad_arguments():
    with pytest.raises(ScenarioError, match="test_fraction"):
        import_scenes("x", "y", test_fraction=1.5)
    with pytest.raises(ScenarioError, match="window_stride"):
        import_scenes("x", "y", window_stride=0)


def test_conversion_is_deterministic():
    a = one(make_record())
    b = one(copy.deepcopy(make_record()))
    from catbench.scenario.io import scenario_bytes

    assert scenario_bytes(a) == scenario_bytes(b)
