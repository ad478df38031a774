"""The design timings compare like with like: both lidars see the same distances, both ego variants one scene."""

from __future__ import annotations

from catbench.bench.sim_design import contact_variants, design_timings, lidar_variants


def test_numpy_lidar_agrees_with_mj_multiray_on_a_synthetic_scene(synthetic_bank):
    scenario = synthetic_bank.load(synthetic_bank.ids("test")[0])
    out = lidar_variants(scenario, n=5)
    assert out["agree"] == 1.0
    assert out["lidar_agents"] == scenario.n_agents - 1


def test_contact_variants_time_the_scene_the_simulator_compiles(synthetic_bank):
    from catbench.sim.scene_cache import SceneCache
    from catbench.sim.simulation import Simulation

    scenario = synthetic_bank.load(synthetic_bank.ids("test")[0])
    sim = Simulation(cache=SceneCache())
    sim.reset(scenario, ego_control="replay")
    out = contact_variants(scenario, n=5)
    assert set(out) == {"free_us_per_substep", "mocap_pairs_us_per_substep", "curbs", "agents_in_model"}
    assert (out["curbs"], out["agents_in_model"]) == (sim.scene.stats["curbs"], sim.scene.stats["agents_in_model"])


def test_design_timings_carry_the_env_speed_of_bench_sim(synthetic_bank):
    record = design_timings(synthetic_bank, "test", limit=1, steps=5, seed=0)
    assert record["scenes"] == 1 and record["env"]["n_scenes"] == 1 and record["env"]["steps_per_scene"] == 5
    assert record["median"]["agree"] == 1.0
