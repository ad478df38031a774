"""The `bench sim` measurement: its keys and the consistency of its figures (no timing assertions)."""

from __future__ import annotations

import numpy as np

from catbench.bench.sim_speed import measure_sim_speed


def test_sim_speed_record(synthetic_bank):
    record = measure_sim_speed(synthetic_bank, "test", steps=20, limit=2)
    assert {"env_steps_per_s", "bare_mujoco_steps_per_s", "ratio", "n_scenes", "substeps"} <= set(record)
    assert 0 < record["first_reset_ms_median"] <= record["first_reset_ms_p90"]
    assert 0 < record["first_reset_cold_ms_median"] <= record["first_reset_cold_ms_p90"]
    again = measure_sim_speed(synthetic_bank, "test", steps=5, limit=2)
    assert again["first_reset_store_hits"] == 2  # the first measurement stored both scenes (if no test had)
    assert record["n_scenes"] == 2 and record["substeps"] == 5 and record["lidar_beams"] == 72
    assert record["env_steps_per_s"] > 0 and record["bare_mujoco_steps_per_s"] > 0


def test_bare_reference_is_the_one_slot_scene_in_the_same_state(synthetic_bank):
    from catbench.bench.sim_speed import one_slot_copy
    from catbench.env.drive import CATDriveEnv

    env = CATDriveEnv(synthetic_bank, split="test")
    env.reset(seed=0)
    for _ in range(7):
        env.step(np.array([0.0, 0.5], np.float32))
    ref = one_slot_copy(env.sim)
    assert env.sim.scene.slots == 5 and ref.scene.slots == 1
    assert ref.scene.model.nbody == len(ref.scene.agents) + 2  # the world, the agents, one ego
    visible = env.sim.data.mocap_pos[4 * len(env.sim.scene.agents) :]
    np.testing.assert_array_equal(ref.data.mocap_pos[: len(ref.scene.agents)], visible[: len(ref.scene.agents)])
