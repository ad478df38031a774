"""Scenes from the scene store are the scenes a fresh compile gives, and a broken entry is compiled again."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from catbench.sim.compiler import CompilerConfig
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import SimConfig, Simulation
from catbench.sim.store import SceneStore, store_key
from catbench.testing import constant_track, handmade_scenario

SDC = constant_track(0.0, 0.0, 0.0, 10.0)


def _scenario():
    edges = [np.array([[-50.0, 3.2], [200.0, 3.2]]), np.array([[-50.0, -3.2], [60.0, -3.2], [200.0, -9.0]])]
    lines = [np.array([[-50.0, 0.0], [200.0, 0.0]])]
    return handmade_scenario([SDC, constant_track(80.0, 0.0, np.pi, 10.0), constant_track(30.0, 1.5, 0.0, 5.0)],
                             edges=edges, lines=lines)  # fmt: skip


def _mjb(model: mujoco.MjModel) -> bytes:
    buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def _drive(sim: Simulation, scenario) -> list:
    sim.reset(scenario)
    return [(sim.step(0.01, 0.3), sim.ego.x, sim.ego.y, sim.projection, sim.side_distances()) for _ in range(60)]


def test_a_stored_scene_is_the_compiled_scene(tmp_path):
    scenario, store = _scenario(), SceneStore(tmp_path)
    first, second, fresh = SceneCache(store=store), SceneCache(store=store), SceneCache()
    a, b, c = Simulation(cache=first), Simulation(cache=second), Simulation(cache=fresh)
    episodes = [_drive(sim, scenario) for sim in (a, b, c)]
    assert (first.store_hits, second.store_hits) == (0, 1)
    assert episodes[0] == episodes[1] == episodes[2]
    stored, compiled = b.scene, c.scene
    assert _mjb(stored.model) == _mjb(compiled.model)
    np.testing.assert_array_equal(stored.curb_segments, compiled.curb_segments)
    for name in ("agents", "geom_agent", "geom_code", "geom_slot"):
        np.testing.assert_array_equal(getattr(stored, name), getattr(compiled, name))
    assert (stored.ego_geom, stored.ego_qpos, stored.ego_mocap) == (compiled.ego_geom, compiled.ego_qpos, -1)
    timing = {"compile_s": 0.0, "stored": 0.0}
    assert {**stored.stats, **timing} == {**compiled.stats, **timing} and stored.stats["stored"] == 1.0


def test_a_broken_entry_is_compiled_again(tmp_path):
    scenario, store = _scenario(), SceneStore(tmp_path)
    Simulation(cache=SceneCache(store=store)).reset(scenario)
    (entry,) = tmp_path.glob("*/*.npz")
    entry.write_bytes(b"not a scene")
    cache = SceneCache(store=store)
    sim = Simulation(cache=cache)
    sim.reset(scenario)
    assert cache.store_hits == 0 and sim.scene.stats["stored"] == 0.0
    again = SceneCache(store=store)
    Simulation(cache=again).reset(scenario)
    assert again.store_hits == 1  # rewritten


def test_the_key_follows_the_configuration(tmp_path):
    scenario, store = _scenario(), SceneStore(tmp_path)
    Simulation(cache=SceneCache(store=store)).reset(scenario)
    other = SceneCache(store=store)
    pairs = SimConfig(compiler=CompilerConfig(ego_variant="mocap_pairs"))
    Simulation(pairs, other).reset(scenario)
    Simulation(dataclasses.replace(pairs, lateral_limit=8.0), other).reset(scenario)
    assert other.store_hits == 0 and len(list(tmp_path.glob("*/*.npz"))) == 3
    assert store_key(("a", 1)) != store_key(("a", 2))
