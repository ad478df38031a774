"""Scene assembly (map, tracks, lights, recentring) and the public API of the synthetic bank."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from catbench.constants import CURRENT_INDEX, DEFAULT_TEST_FRACTION, DT, N_FRAMES
from catbench.io import atomic_dir
from catbench.scenario.bank import Stored, finish_bank, hash_split, write_bank, write_unit
from catbench.scenario.executor import Executor, run_all
from catbench.scenario.synth.layouts import _BUILDERS
from catbench.scenario.synth.pedestrians import _pedestrians
from catbench.scenario.synth.roads import _Map
from catbench.scenario.synth.shapes import _rotate
from catbench.scenario.synth.traffic import _fits, _Junction, _overlapping_pairs, _simulate, _spawn_traffic, _vehicle
from catbench.scenario.types import (
    AgentType,
    MapFeatureType,
    RoadMap,
    Scenario,
    ScenarioError,
    TrafficLights,
    wrap_angle,
)

LAYOUTS = ("straight", "curve", "intersection", "t_junction", "merge")
GENERATOR_VERSION = 1
ADVERSARY_NEAR = 4.0
"""The adversary's logged positions come within this distance (m) of the SDC's logged positions."""


def _road_map(m: _Map, transform) -> RoadMap:
    features: list[tuple[MapFeatureType, np.ndarray]] = [(lane.kind, lane.points) for lane in m.lanes]
    features += m.lines
    features += [(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in m.edges]
    features += [(MapFeatureType.CROSSWALK, c) for c in m.crosswalks]
    features += [(MapFeatureType.STOP_SIGN, p[None]) for p in m.stop_signs]
    counts = np.array([len(p) for _, p in features])
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    n_lanes = len(m.lanes)
    width = np.full((start[-1], 2), np.nan, np.float32)
    for k, lane in enumerate(m.lanes):
        width[start[k] : start[k + 1]] = lane.half_width
    speed = np.full(len(features), np.nan, np.float32)
    speed[:n_lanes] = [lane.speed for lane in m.lanes]

    def csr(attr: str) -> tuple[np.ndarray, np.ndarray]:
        rows = [getattr(lane, attr) for lane in m.lanes] + [[] for _ in range(len(features) - n_lanes)]
        return (
            np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64),
            np.array([k for r in rows for k in r], np.int64),
        )

    (es, ei), (xs, xi), (ls, li), (rs, ri) = csr("entries"), csr("exits"), csr("lefts"), csr("rights")
    return RoadMap(
        points=transform(np.concatenate([p for _, p in features])).astype(np.float32),
        feature_start=start,
        feature_type=np.array([int(k) for k, _ in features], np.int16),
        feature_id=np.array([str(100 + k) for k in range(len(features))]),
        lane_width=width,
        speed_limit=speed,
        entry_start=es,
        entry_index=ei,
        exit_start=xs,
        exit_index=xi,
        left_start=ls,
        left_index=li,
        right_start=rs,
        right_index=ri,
    )


def _attempt(layout: str, rng: np.random.Generator, scenario_id: str) -> Scenario | None:
    m, (sdc_lanes, sdc_s0), (adv_lanes, adv_s0) = _BUILDERS[layout](rng)
    junction = _Junction.of(m)
    sdc = _vehicle(m, rng, sdc_lanes, sdc_s0, protected=True)
    adv = _vehicle(m, rng, adv_lanes, adv_s0, protected=True)
    if not _fits(m, adv, [sdc]):
        return None
    agents = [sdc, adv]
    n_others = int(rng.integers(6, 21))
    n_peds = 0 if layout == "merge" else int(rng.integers(0, 4))
    _spawn_traffic(m, rng, agents, max(n_others - 1 - n_peds, 0), layout)

    for _ in range(12):  # drop the (rare) vehicles that end up overlapping another, then re-simulate
        s, v, alive = _simulate(m, junction, agents)
        poses = [a.path.at(s[i]) for i, a in enumerate(agents)]
        x, y, yaw = (np.stack([p[c] for p in poses]) for c in range(3))
        half_l = np.array([0.5 * a.length + 0.05 for a in agents])
        half_w = np.array([0.5 * a.width + 0.05 for a in agents])
        pairs = _overlapping_pairs(x, y, yaw, half_l, half_w, alive)
        if not pairs:
            break
        drop = set()
        for i, j in pairs:
            if agents[i].protected and agents[j].protected:
                return None
            drop.add(i if agents[j].protected else j)
        agents = [a for k, a in enumerate(agents) if k not in drop]
    else:
        return None
    if not alive[:2].all():  # the SDC and the adversary stay on their paths for all 91 frames
        return None

    # the designed adversary, else the vehicle valid throughout that comes closest to the SDC's logged path
    sdc_tree = cKDTree(np.stack([x[0], y[0]], axis=1))
    near = [
        sdc_tree.query(np.stack([x[i], y[i]], axis=1))[0].min() if i and a.kind == AgentType.VEHICLE else np.inf
        for i, a in enumerate(agents)
    ]
    if near[1] > ADVERSARY_NEAR:
        pick = int(np.argmin([d if alive[i].all() else np.inf for i, d in enumerate(near)]))
        if near[pick] > ADVERSARY_NEAR:
            return None
        order = np.arange(len(agents))
        order[[1, pick]] = [pick, 1]
        agents = [agents[k] for k in order]
        x, y, yaw, v, alive = x[order], y[order], yaw[order], v[order], alive[order]
    valid = alive.copy()
    for i in range(2, len(agents)):  # some tracks start late or end early, as WOMD tracks do
        if rng.random() < 0.15:
            valid[i, : int(rng.integers(1, 41))] = False
        if rng.random() < 0.15:
            valid[i, int(rng.integers(50, 90)) :] = False
    tracks = [
        (x[i], y[i], yaw[i], v[i], valid[i], a.length, a.width, a.height)
        for i, a in enumerate(agents)
        if valid[i].sum() >= 5 or i < 2
    ]
    types = [a.kind for i, a in enumerate(agents) if valid[i].sum() >= 5 or i < 2]
    lanes_tree = cKDTree(np.concatenate([lane.points for lane in m.lanes]))
    peds = _pedestrians(m, rng, n_peds, [(x[i], y[i], yaw[i], v[i], alive[i], a.length, a.width, 0.0)
                                         for i, a in enumerate(agents)], lanes_tree)  # fmt: skip
    tracks += peds
    types += [AgentType.PEDESTRIAN] * len(peds)
    if not 6 <= len(tracks) - 1 <= 20:
        return None
    return _assemble(layout, scenario_id, m, tracks, types, rng)


def _assemble(layout: str, scenario_id: str, m: _Map, tracks: list[tuple], types: list, rng) -> Scenario:
    """Shuffle the agents, move the whole scene rigidly (random heading, WOMD-sized offset), recentre on the SDC."""
    n = len(tracks)
    order = rng.permutation(n)  # order[k] = source agent of row k
    sdc, adv = int(np.flatnonzero(order == 0)[0]), int(np.flatnonzero(order == 1)[0])
    rotation = rng.uniform(-np.pi, np.pi)
    shift = np.zeros(2) if rng.random() < 0.2 else rng.uniform(-4e4, 4e4, 2)
    x, y, yaw, speed, valid = (np.stack([tracks[k][c] for k in order]) for c in range(5))
    world = _rotate(np.stack([x, y], axis=-1).reshape(-1, 2), rotation).reshape(n, N_FRAMES, 2) + shift
    offset = world[sdc, CURRENT_INDEX].astype(np.float64)

    def transform(points: np.ndarray) -> np.ndarray:
        return _rotate(points, rotation) + shift - offset

    local = world - offset
    heading = wrap_angle(yaw + rotation)
    zero = ~valid

    def arr(a: np.ndarray) -> np.ndarray:
        return np.where(zero, 0.0, a).astype(np.float32)

    lights = [(k, lane) for k, lane in enumerate(m.lanes) if lane.signal]
    road_map = _road_map(m, transform)
    traffic_lights = TrafficLights(
        lane=np.array([k for k, _ in lights], np.int64),
        stop_point=np.array([transform(lane.points[:1])[0] for _, lane in lights], np.float32).reshape(-1, 2),
        state=np.array([m.signal_plan[lane.signal] for _, lane in lights], np.int8).reshape(-1, N_FRAMES),
    )
    track_ids = rng.choice(np.arange(100, 10000), n, replace=False)
    return Scenario(
        scenario_id=scenario_id,
        source_scene_id=scenario_id,
        source=f"synthetic:{layout}",
        dt=DT,
        current_index=CURRENT_INDEX,
        offset=offset,
        x=arr(local[..., 0]),
        y=arr(local[..., 1]),
        yaw=arr(heading),
        vx=arr(speed * np.cos(heading)),
        vy=arr(speed * np.sin(heading)),
        valid=valid.astype(bool),
        length=np.array([tracks[k][5] for k in order], np.float32),
        width=np.array([tracks[k][6] for k in order], np.float32),
        height=np.array([tracks[k][7] for k in order], np.float32),
        agent_type=np.array([int(types[k]) for k in order], np.int8),
        track_id=np.array([str(t) for t in track_ids]),
        sdc=sdc,
        adversary=adv,
        adversary_rule="objects_of_interest",
        road_map=road_map,
        traffic_lights=traffic_lights,
    )


# ----------------------------------------------------------------------------------------------------------------
# Public API


def generate_scenario(layout: str, rng: np.random.Generator, scenario_id: str) -> Scenario:
    """One synthetic scene of the given layout, drawing all randomness from `rng`.

    Scenes that fail a check (an SDC or adversary that leaves its path or is hit, too few agents, an adversary that
    never comes near the SDC) are redrawn from the same generator, so the result is still a function of `rng`.
    """
    if layout not in _BUILDERS:
        raise ValueError(f"layout {layout!r} is not one of {LAYOUTS}")
    for _ in range(40):
        scenario = _attempt(layout, rng, scenario_id)
        if scenario is not None:
            return scenario.validate()
    raise ScenarioError(f"{scenario_id}: no valid {layout} scene in 40 attempts")


def synthetic_scenario(k: int, seed: int) -> Scenario:
    """Scene k of the bank of `seed`: layout LAYOUTS[k % 5], drawn from SeedSequence(seed).spawn(n)[k] (which is
    SeedSequence(seed, spawn_key=(k,)) for every n > k, so any process can draw any scene)."""
    layout = LAYOUTS[k % len(LAYOUTS)]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
    return generate_scenario(layout, rng, f"synth-{seed}-{k}-{layout}")


def synthetic_scenarios(n: int, seed: int) -> Iterator[Scenario]:
    """Scenes 0..n-1 of the bank of `seed` (`synthetic_scenario`)."""
    return (synthetic_scenario(k, seed) for k in range(n))


def _items(start: int, stop: int, seed: int, test_fraction: float) -> Iterator[tuple[Scenario, str, str]]:
    for k in range(start, stop):
        scenario = synthetic_scenario(k, seed)
        yield scenario, hash_split(scenario.scenario_id, test_fraction), f"synthetic:seed={seed}:{k}"


def _shard(_state: None, unit: tuple[str, int, int, int, int, float]) -> list[Stored]:
    folder, index, start, stop, seed, test_fraction = unit
    return write_unit(_items(start, stop, seed, test_fraction), Path(folder), index)


def build_synthetic_bank(out: str | Path, n: int, seed: int, test_fraction: float = DEFAULT_TEST_FRACTION,
                         shard_size: int | None = None, executor: Executor | None = None) -> Path:  # fmt: skip
    """Write a bank of n synthetic scenes (every layout once n >= 5) at `out`, atomically; returns its path. With
    `shard_size`: a sharded bank, its shards written on `executor` (default: this process)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if not 0.0 <= test_fraction <= 1.0:
        raise ValueError(f"test_fraction must be in [0, 1], got {test_fraction}")
    source = f"synthetic:seed={seed},n={n}"
    extra = {"synthetic": {"n": n, "seed": seed, "test_fraction": test_fraction, "generator": GENERATOR_VERSION}}
    if shard_size is None:
        return write_bank(_items(0, n, seed, test_fraction), out, source=source, extra=extra)
    out = Path(out).resolve()
    with atomic_dir(out) as tmp:
        units = [(str(tmp), i, start, min(start + shard_size, n), seed, test_fraction)
                 for i, start in enumerate(range(0, n, shard_size))]  # fmt: skip
        stored = run_all(executor or Executor(), _shard, units, "shard")
        finish_bank(tmp, [s for shard in stored for s in shard], source, extra=extra)
    return out
