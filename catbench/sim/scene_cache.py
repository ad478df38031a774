"""Compiled scenes cached in the process (LRU) and, optionally, on disk: the key is the scene's id, its content hash,
the route and compiler configs, the reach and the set of agents in the model, so that two different scenes under one
id never share a model."""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict

import numpy as np

from catbench.scenario.types import Scenario
from catbench.sim.compiler import CompiledScene, CompilerConfig, compile_scene, scene_from_model
from catbench.sim.route import Route
from catbench.sim.store import SceneStore, default_store, store_key

_CONTENT_HASH: weakref.WeakKeyDictionary[Scenario, str] = weakref.WeakKeyDictionary()


def content_hash(scenario: Scenario) -> str:
    """sha256 of the scenario's arrays (map, tracks, sizes, types, SDC): the cache's content key, so that two
    different scenes under one id never share a model. Memoised per scenario object."""
    cached = _CONTENT_HASH.get(scenario)
    if cached is not None:
        return cached
    h = hashlib.sha256()
    road_map = scenario.road_map
    for arr in (
        road_map.points, road_map.feature_start, road_map.feature_type, scenario.length, scenario.width,
        scenario.height, scenario.agent_type, scenario.x, scenario.y, scenario.yaw, scenario.valid,
        np.array([scenario.sdc, scenario.adversary]),
    ):  # fmt: skip
        a = np.ascontiguousarray(arr)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    digest = h.hexdigest()
    _CONTENT_HASH[scenario] = digest
    return digest


class SceneCache:
    """LRU cache of compiled scenes keyed by scenario id, content hash, route and compiler configs, reach and the
    set of agents in the model, optionally in front of a `SceneStore` on disk ("default": the one in the catbench
    cache), which serves the scenes other processes compiled. `DEFAULT_CACHE` has the default store; a cache made
    without one compiles every scene it has not seen.

    Compiled models are immutable in use, so one cache can serve every env in a process.
    """

    def __init__(self, maxsize: int = 512, store: SceneStore | str | None = None):
        self.maxsize = maxsize
        self.store = store
        self._items: OrderedDict[tuple, CompiledScene] = OrderedDict()
        self.hits = 0
        self.misses = 0
        self.store_hits = 0

    def __len__(self) -> int:
        return len(self._items)

    def get(
        self,
        scenario: Scenario,
        route: Route,
        reach: float,
        agents: np.ndarray,
        config: CompilerConfig,
        substeps: int,
        timestep: float,
    ) -> CompiledScene:
        key = (
            scenario.scenario_id, content_hash(scenario), route.config, config, round(reach, 6), substeps, timestep,
            tuple(int(a) for a in agents),
        )  # fmt: skip
        scene = self._items.get(key)
        if scene is not None:
            self.hits += 1
            self._items.move_to_end(key)
            return scene
        self.misses += 1
        scene = self._stored(key, agents, config, reach, substeps)
        if scene is None:
            scene = compile_scene(scenario, route, reach, agents, config, substeps, timestep, key)
            scene.stats["stored"] = 0.0
            if self.store is not None:
                self._store().save(store_key(key[1:]), scene.model, scene.curb_segments, scene.stats)
        self._items[key] = scene
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)
        return scene

    def _store(self) -> SceneStore:
        # The default store is looked up at each use, so that it follows $CATBENCH_CACHE.
        return default_store() if self.store == "default" else self.store

    def _stored(
        self, key: tuple, agents: np.ndarray, config: CompilerConfig, reach: float, substeps: int
    ) -> CompiledScene | None:
        if self.store is None:
            return None
        hit = self._store().load(store_key(key[1:]))
        if hit is None:
            return None
        self.store_hits += 1
        model, curbs, stats = hit
        slots = substeps if config.batch_substeps else 1
        return scene_from_model(model, key, agents, curbs, reach, config, slots, {**stats, "stored": 1.0})


DEFAULT_CACHE = SceneCache(store="default")
"""The process-wide cache every env uses unless given its own (with the scene store of the catbench cache)."""
