"""The episode record's checks and adapters, and the converter of version-1 `eval` tables (hand-made rows)."""

from __future__ import annotations

import dataclasses

import pytest

from catbench.bench.episodes import EVAL_COLUMNS, SCHEMA_VERSION, load_episodes, schema_version
from catbench.episode import EpisodeRow, from_frame, to_frame

CRASH = EpisodeRow("a", crash_vehicle=True, crash_vru=False, out_of_road=False, first_crash_frame=30,
                   crashed_with=("7", "cone"), route_completion=0.4, is_success=False, frames=30)  # fmt: skip


def test_the_record_round_trips_through_its_flat_form_and_pandas():
    assert EpisodeRow.from_record(CRASH.as_record()) == CRASH and CRASH.as_record()["crashed_with"] == "7;cone"
    clean = dataclasses.replace(CRASH, scenario_id="b", crash_vehicle=False, first_crash_frame=-1, crashed_with=())
    assert from_frame(to_frame([CRASH, clean])) == (CRASH, clean)


@pytest.mark.parametrize("change, field", [
    ({"first_crash_frame": -1}, "first_crash_frame"),  # a crash without its frame
    ({"route_completion": 1.2}, "route_completion"),
    ({"crash_object": True}, "first_object_crash_frame"),  # a contact without its frame
    ({"out_of_road_cause": "cliff"}, "out_of_road_cause"),
])  # fmt: skip
def test_validate_names_the_inconsistent_field(change, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CRASH, **change).validate()


def test_a_version_1_eval_table_is_read_at_the_current_version(tmp_path):
    v1 = [c for c in EVAL_COLUMNS if c not in ("attack_landed", "attacked_trajectory", "attacked_frames", "sc_round")]
    base = {**CRASH.as_record(), "seed": 0, "episode_seed": 1, "crash": True, "mean_speed": 5.0,
            "logged_mean_speed": 5.0, "speed_ratio": 1.0, "opponent": "", "fallback": False}  # fmt: skip
    rows = [  # scene a drove 40 frames (10 + 40 = 50), scene b 2 (under the buffer's minimum: the log was attacked)
        {**base, "setting": "log_replay", "scenario_id": "a", "frames": 50},
        {**base, "setting": "safety_critical", "scenario_id": "a", "opponent": "3"},
        {**base, "setting": "log_replay", "scenario_id": "b", "frames": 12},
        {**base, "setting": "safety_critical", "scenario_id": "b", "opponent": "4", "fallback": True},
    ]
    lines = [",".join(v1)] + [",".join(str(r[c]) for c in v1) for r in rows]
    (tmp_path / "episodes.csv").write_text("\n".join(lines) + "\n")
    table = load_episodes(tmp_path)
    assert schema_version(table) == SCHEMA_VERSION == 2 and set(EVAL_COLUMNS) <= set(table.columns)
    assert table["attack_landed"].tolist() == [False, True, False, False]
    assert table["attacked_trajectory"].tolist() == ["", "policy", "", "logged"]
    assert table["attacked_frames"].tolist() == [-1, 40, -1, 2] and table["sc_round"].tolist() == [0, 1, 0, 1]
