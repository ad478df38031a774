"""Timings behind the simulator's design choices, on real scenes (`python -m catbench.sim.timing --bank BANK`).

- `contact_variants`: the ego as a free-joint body with contype/conaffinity bits vs a mocap body with explicit
  <pair>s, per substep of `mj_kinematics` + `mj_collision` with the logged traffic moving.
- `lidar_variants`: the numpy slab lidar vs `mj_multiRay` on a vehicles-only model (every agent but the SDC as a
  mocap box, invalid ones parked), per decision step, pose updates included.
- `env_speed`: env decision steps per second with a fixed action (resets included), and bare
  `mj_kinematics` + `mj_collision` on the same compiled model (per decision step = `substeps` calls each).
Figures are medians over scenes in this process, in CPU time of this process (`time.process_time`), which on a
shared machine estimates the code's cost better than wall-clock time; `env_speed` also reports wall-clock rates.
They depend on the machine, so compare only figures from one run.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import mujoco
import numpy as np

from catbench.scenario.types import Scenario
from catbench.sim.compiler import GROUP_AGENT, PARK_Z, SceneCache
from catbench.sim.route import logged_ego_poses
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
            sim._collide(k, float(ex[k]), float(ey[k]), float(eyaw[k]))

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
    frames = sim._t.lidar
    model, others = _vehicles_model(scenario)
    data = mujoco.MjData(model)
    beams = sim.lidar._beams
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


def env_speed(env, scenario_ids: Sequence[str], steps: int = 2000, action=(0.0, 0.0)) -> dict[str, float]:
    """Median env decision steps per second (fixed action, resets on episode end included; wall clock and CPU)
    and bare-MuJoCo decision steps per CPU second (`substeps` x kinematics + collision on the scene's compiled
    model) over `scenario_ids`."""
    env = env.unwrapped
    act = np.asarray(action, np.float32)
    rates, cpu_rates, bare = [], [], []
    substeps = env.sim.config.substeps
    for scenario_id in scenario_ids:
        options = {"scenario_id": scenario_id}
        env.reset(options=options)  # compiles (once) outside the timing
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(act)
            if terminated or truncated:
                env.reset(options=options)
        rates.append(steps / (time.perf_counter() - t0))
        cpu_rates.append(steps / (time.process_time() - c0))
        model, data = env.sim.model, env.sim.data

        def bare_step(model=model, data=data) -> None:
            for _ in range(substeps):
                mujoco.mj_kinematics(model, data)
                mujoco.mj_collision(model, data)

        bare.append(1.0 / per_call(bare_step, steps // 2))
    return {
        "env_steps_per_s": float(np.median(rates)),
        "env_steps_per_cpu_s": float(np.median(cpu_rates)),
        "bare_mujoco_steps_per_cpu_s": float(np.median(bare)),
    }


def main(argv: list[str] | None = None) -> int:
    from catbench.env import CATDriveEnv
    from catbench.scenario.default import resolve_bank

    parser = argparse.ArgumentParser(prog="python -m catbench.sim.timing", description=__doc__.splitlines()[0])
    parser.add_argument("--bank", default=None)
    parser.add_argument("--split", default="test")
    parser.add_argument("--limit", type=int, default=20, help="scenes to time (first N of the split)")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args(argv)
    bank = resolve_bank(args.bank, quiet=True).bank
    ids = bank.ids(args.split)[: args.limit]
    rows = []
    compile_s = []
    for scenario_id in ids:
        scenario = bank.load(scenario_id)
        sim = Simulation(cache=SceneCache())
        sim.reset(scenario)
        compile_s.append(sim.scene.stats["compile_s"])
        rows.append({**sim.scene.stats, **contact_variants(scenario), **lidar_variants(scenario)})
    env = CATDriveEnv(bank, split=args.split)
    speed = env_speed(env, ids, args.steps)
    keys = [k for k in rows[0] if isinstance(rows[0][k], float)]
    summary = {k: float(np.median([r[k] for r in rows])) for k in keys}
    summary["max_curbs"] = float(max(r["curbs"] for r in rows))
    summary["max_edge_segments_50m"] = float(max(r["edge_segments_50m"] for r in rows))
    print(json.dumps({"scenes": len(ids), "median": summary, **speed}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
