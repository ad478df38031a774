"""The `bench sim` measurement: its keys and the consistency of its figures (no timing assertions)."""

from __future__ import annotations

from catbench.bench.sim_speed import measure_sim_speed


def test_sim_speed_record(synthetic_bank):
    record = measure_sim_speed(synthetic_bank, "test", steps=20, limit=2)
    assert {"env_steps_per_s", "bare_mujoco_steps_per_s", "ratio", "n_scenes", "substeps"} <= set(record)
    assert record["n_scenes"] == 2 and record["substeps"] == 5 and record["lidar_beams"] == 72
    assert record["env_steps_per_s"] > 0 and record["bare_mujoco_steps_per_s"] > 0
    assert record["ratio"] == record["env_steps_per_s"] / record["bare_mujoco_steps_per_s"]
