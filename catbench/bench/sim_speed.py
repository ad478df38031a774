"""Simulator speed: env decision steps per second (lidar on) beside bare MuJoCo collision on the same scenes.

Per scene of the split:
- first reset: the env's first reset of the scene (the bank read, the scene's model, its tables), timed twice: in an
  env that compiles every scene (`cold`), and in one that finds the scenes an earlier run compiled in the catbench
  cache's scene store (`catbench.sim.store`, as the default env does; `first_reset_store_hits` says how many);
- env: `steps` calls of `env.step` with a constant action, timed one by one (the resets between episodes are not
  timed); steps/s = steps / summed step time;
- bare: `steps` decisions of `substeps` x (`mj_kinematics` + `mj_collision`) on the scene compiled with one slot
  (`CompilerConfig.batch_substeps=False`: one collision pass per substep, the cost of the physics alone), in the
  state the env's last episode ended in, nothing else, in the same process right after. The env itself checks
  a decision's substeps in one pass over a model with one slot per substep.
The figures are medians over scenes; `ratio` = env / bare says how the whole decision step (the bicycle,
interpolated traffic, lidar, observation, info and the env's own collision pass) compares with bare physics.
Wall-clock rates are the headline; the same rates per CPU second of this process (`*_per_cpu_s`) are printed beside
them because on a shared machine other processes stretch wall time but not this process's CPU time.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence

import mujoco
import numpy as np

from catbench.env.drive import CATDriveEnv
from catbench.scenario.bank import Bank
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import Simulation

TARGET_ENV_STEPS_PER_S = 10_000
TARGET_RATIO = 0.2
TARGET_FIRST_RESET_MS = 10.0
"""Issue 22's targets: env steps/s on the 2-core reference machine, env / bare in the same run, first reset."""


def _bare_steps_per_s(model: mujoco.MjModel, data: mujoco.MjData, steps: int, substeps: int) -> tuple[float, float]:
    """(wall, CPU) decision steps per second of bare collision."""
    kinematics, collision = mujoco.mj_kinematics, mujoco.mj_collision
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        for _ in range(substeps):
            kinematics(model, data)
            collision(model, data)
    return steps / (time.perf_counter() - t0), steps / max(time.process_time() - c0, 1e-9)


def one_slot_copy(sim: Simulation) -> Simulation:
    """The simulator's scene compiled with one slot (one collision pass per substep), in the simulator's state: the
    agents at its current substep, the ego where it is."""
    cfg = sim.config
    ref = Simulation(dataclasses.replace(cfg, compiler=dataclasses.replace(cfg.compiler, batch_substeps=False)),
                     SceneCache(maxsize=1))  # fmt: skip
    ref.reset(sim.scenario)
    ref.collide(sim.frame * cfg.substeps, sim.ego.x, sim.ego.y, sim.ego.yaw)
    return ref


def _p90(values: Sequence[float]) -> float:
    return float(np.percentile(values, 90))


def _cold_first_resets(bank: Bank, ids: Sequence[str]) -> list[float]:
    """Seconds of each scene's first reset in an env whose scene cache has no store: compiled from scratch."""
    env = CATDriveEnv(bank, split=None, scenario_ids=ids, cache=SceneCache())
    out = []
    for scenario_id in ids:
        t0 = time.perf_counter()
        env.reset(options={"scenario_id": scenario_id})
        out.append(time.perf_counter() - t0)
    env.close()
    return out


def _drive(
    env: CATDriveEnv, scenario_id: str, seed: int, steps: int, act: np.ndarray
) -> tuple[float, float, float, list[float]]:
    """One scene: (first reset s, env steps/s, env steps per CPU s, the repeated resets' s)."""
    options = {"scenario_id": scenario_id}
    resets = []
    t0 = time.perf_counter()
    env.reset(seed=seed, options=options)
    first = time.perf_counter() - t0
    elapsed, cpu, done_steps = 0.0, 0.0, 0
    while done_steps < steps:
        t0, c0 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(act)
        elapsed += time.perf_counter() - t0
        cpu += time.process_time() - c0
        done_steps += 1
        if terminated or truncated:
            t0 = time.perf_counter()
            env.reset(options=options)
            resets.append(time.perf_counter() - t0)
    return first, done_steps / elapsed, done_steps / max(cpu, 1e-9), resets


def measure_sim_speed(
    bank: Bank,
    split: str | None = "test",
    steps: int = 200,
    limit: int | None = None,
    action: Sequence[float] = (0.0, 0.0),
    seed: int = 0,
) -> dict[str, float | int]:
    """Median env and bare-MuJoCo decision steps per second over the scenes of `split` (at most `limit`), and the
    first reset of each scene, compiled from scratch (`cold`) and as the default env meets it (the catbench
    cache's scene store, which holds the scenes an earlier run compiled)."""
    ids = bank.ids(split)[:limit] if limit is not None else bank.ids(split)
    cold = _cold_first_resets(bank, ids)
    cache = SceneCache(store="default")
    env = CATDriveEnv(bank, split=None, scenario_ids=ids, config={"terminate_on_crash": False}, cache=cache)
    act = np.asarray(action, np.float32)
    substeps = env.config.sim.substeps
    first_resets, env_rates, env_cpu_rates, bare_rates, bare_cpu_rates, resets = [], [], [], [], [], []
    for i, scenario_id in enumerate(ids):
        first, rate, cpu_rate, scene_resets = _drive(env, scenario_id, seed + i, steps, act)
        first_resets.append(first)
        resets += scene_resets
        env_rates.append(rate)
        env_cpu_rates.append(cpu_rate)
        ref = one_slot_copy(env.sim)
        bare, bare_cpu = _bare_steps_per_s(ref.model, ref.data, steps, substeps)
        bare_rates.append(bare)
        bare_cpu_rates.append(bare_cpu)
    env.close()
    env_median = statistics.median(env_rates)
    bare_median = statistics.median(bare_rates)
    return {
        "env_steps_per_s": env_median,
        "bare_mujoco_steps_per_s": bare_median,
        "ratio": env_median / bare_median,
        "n_scenes": len(ids),
        "substeps": substeps,
        "lidar_beams": env.config.sim.lidar_beams,
        "steps_per_scene": steps,
        "env_steps_per_s_min": min(env_rates),
        "env_steps_per_cpu_s": statistics.median(env_cpu_rates),
        "bare_mujoco_steps_per_cpu_s": statistics.median(bare_cpu_rates),
        "first_reset_ms_median": 1e3 * statistics.median(first_resets),
        "first_reset_ms_p90": 1e3 * _p90(first_resets),
        "first_reset_store_hits": cache.store_hits,
        "first_reset_cold_ms_median": 1e3 * statistics.median(cold),
        "first_reset_cold_ms_p90": 1e3 * _p90(cold),
        "reset_ms_median": 1e3 * statistics.median(resets) if resets else float("nan"),
        "target_env_steps_per_s": TARGET_ENV_STEPS_PER_S,
        "target_ratio": TARGET_RATIO,
        "target_first_reset_ms": TARGET_FIRST_RESET_MS,
    }
