"""Timings behind the simulator's design choices, on real scenes (`python -m catbench bench sim-design`).

- `contact_variants`: the ego as a free-joint body with contype/conaffinity bits vs a mocap body with explicit
  <pair>s, per substep of `mj_kinematics` + `mj_collision` with the logged traffic moving.
- `lidar_variants`: the numpy slab lidar vs `mj_multiRay` on a vehicles-only model (every agent but the SDC as a
  mocap box, invalid ones parked), per decision step, pose updates included.
- `design_timings`: per scene the compiled model's counts (curbs, agents, compile time) and both variants, as
  medians over scenes, beside the env's speed from `catbench.bench.sim_speed` (the one env-speed measurement).
Variant figures are best-of-3 CPU time of this process (`time.process_time`), which on a shared machine estimates
the code's cost better than wall-clock time. They depend on the machine, so compare only figures from one run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import mujoco
import numpy as np

from catbench.bench.sim_speed import measure_sim_speed
from catbench.scenario.bank import Bank
from catbench.scenario.types import Scenario
from catbench.sim.compiler import GROUP_AGENT, PARK_Z
from catbench.sim.route import logged_ego_poses
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import SimConfig, Simulation


def per_call(fn: Callable[[], object], n: int, repeat: int = 3) -> float:
    """Best-of-`repeat` CPU seconds per call of `fn` over `n` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        best = min(best, (time.process_time() - t0) / n)
    return best


def contact_variants(scenario: Scenario, config: SimConfig | None = None, n: int = 2000) -> dict[str, float]:
    """Microseconds per substep (kinematics + collision, poses written) for each ego variant, and curb counts."""
    config = config or SimConfig()
    out: dict[str, float] = {}
    for variant in ("free", "mocap_pairs"):
        cfg = replace(config, compiler=replace(config.compiler, ego_variant=variant))
        sim = Simulation(cfg, SceneCache())
        sim.reset(scenario, ego_control="replay")
        ex, ey, eyaw, _ = logged_ego_poses(scenario, cfg.substeps)
        n_sub = len(ex)
        state = {"k": 0}

        def substep(sim=sim, ex=ex, ey=ey, eyaw=eyaw, n_sub=n_sub, state=state) -> None:
            k = state["k"] = (state["k"] + 1) % n_sub
            sim.collide(k, float(ex[k]), float(ey[k]), float(eyaw[k]))

        out[f"{variant}_us_per_substep"] = 1e6 * per_call(substep, n)
        out["curbs"] = sim.scene.stats["curbs"]
        out["agents_in_model"] = sim.scene.stats["agents_in_model"]
    return out


def _vehicles_model(scenario: Scenario) -> tuple[mujoco.MjModel, np.ndarray]:
    spec = mujoco.MjSpec()
    others = np.flatnonzero(np.arange(scenario.n_agents) != scenario.sdc)
    for j, a in enumerate(others):
        body = spec.worldbody.add_body(mocap=True, pos=[1e5 + 10 * j, 1e5, PARK_Z])
        size = [0.5 * scenario.length[a], 0.5 * scenario.width[a], 0.5 * scenario.height[a]]
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=size, group=GROUP_AGENT)
    return spec.compile(), others


def lidar_variants(scenario: Scenario, config: SimConfig | None = None, n: int = 500) -> dict[str, float]:
    """Microseconds per 72-beam scan, numpy vs mj_multiRay, averaged over the frames of the logged ego path."""
    config = config or SimConfig()
    sim = Simulation(config, SceneCache())
    sim.reset(scenario, ego_control="replay")
    ex, ey, eyaw, _ = logged_ego_poses(scenario, 1)
    frames = sim.lidar_frames
    model, others = _vehicles_model(scenario)
    data = mujoco.MjData(model)
    beams = sim.lidar.beams
    geomgroup = np.zeros(6, np.uint8)
    geomgroup[GROUP_AGENT] = 1
    geomid = np.zeros(config.lidar_beams, np.int32)
    dist = np.zeros(config.lidar_beams)
    park = np.stack([1e5 + 10 * np.arange(len(others)), np.full(len(others), 1e5), np.full(len(others), PARK_Z)], 1)
    state = {"f": 0}
    n_frames = scenario.n_frames

    def numpy_scan() -> np.ndarray:
        f = state["f"] = (state["f"] + 1) % n_frames
        return sim.lidar.scan_frame(frames, f, float(ex[f]), float(ey[f]), float(eyaw[f]))

    def multiray_scan() -> np.ndarray:
        f = state["f"] = (state["f"] + 1) % n_frames
        valid = frames.valid[f]
        pos = np.where(valid[:, None], np.stack([frames.x[f], frames.y[f], 0.5 * scenario.height[others]], 1), park)
        data.mocap_pos[:] = pos
        half = 0.5 * scenario.yaw[others, f]
        data.mocap_quat[:] = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], 1)
        mujoco.mj_kinematics(model, data)
        c, s = np.cos(eyaw[f]), np.sin(eyaw[f])
        vec = np.zeros((config.lidar_beams, 3))
        vec[:, 0] = c * beams[0] - s * beams[1]
        vec[:, 1] = s * beams[0] + c * beams[1]
        pnt = np.array([ex[f], ey[f], 0.5])
        mujoco.mj_multiRay(model, data, pnt, vec.ravel(), geomgroup, 1, -1, geomid, dist, None,
                           config.lidar_beams, config.lidar_range)  # fmt: skip
        return np.where(dist < 0, config.lidar_range, np.minimum(dist, config.lidar_range))

    # Both see the same boxes; the rays start 0.5 m up, below every box top, so the distances agree.
    agree = True
    for f in range(0, n_frames, 10):
        state["f"] = f - 1
        a = numpy_scan()
        state["f"] = f - 1
        b = multiray_scan()
        agree &= bool(np.allclose(a, b, atol=1e-6))
    return {
        "numpy_us_per_scan": 1e6 * per_call(numpy_scan, n),
        "multiray_us_per_scan": 1e6 * per_call(multiray_scan, n),
        "lidar_agents": float(len(others)),
        "agree": float(agree),
    }


def design_timings(bank: Bank, split: str | None, limit: int, steps: int, seed: int) -> dict[str, object]:
    """Medians over the first `limit` scenes of `split`: compile counts and times, both contact and lidar variants,
    and the env's speed (`measure_sim_speed`, `steps` decision steps per scene)."""
    ids = bank.ids(split)[:limit]
    rows = []
    for scenario_id in ids:
        scenario = bank.load(scenario_id)
        sim = Simulation(cache=SceneCache())
        sim.reset(scenario)
        rows.append({**sim.scene.stats, **contact_variants(scenario), **lidar_variants(scenario)})
    keys = [k for k in rows[0] if isinstance(rows[0][k], float)]
    summary = {k: float(np.median([r[k] for r in rows])) for k in keys}
    summary["max_curbs"] = float(max(r["curbs"] for r in rows))
    summary["max_edge_segments_50m"] = float(max(r["edge_segments_50m"] for r in rows))
    speed = measure_sim_speed(bank, split, steps=steps, limit=limit, seed=seed)
    return {"scenes": len(ids), "median": summary, "env": speed}
