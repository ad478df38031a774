"""Training throughput at the paper's TD3 settings (256-256, batch 256, one update per env step), measured.

For a fixed short run on the bank's train split, in one process and one torch thread per run:
- `bare_env_steps_per_s`: the env alone, uniformly random actions (resets included), measured in the same run;
- `train_steps_per_s` per pipeline: env steps per second of the updating phase of a run (after its warm-up of
  random actions, timed from the run's own wall clock), with the lean update path (`catbench.train.lean`);
- `sb3_train_steps_per_s`: the same for `replay` with SB3's own update, the in-run reference for the lean path;
- `sweep_steps_per_s`: `workers` runs at once (the sweep's default parallelism), their steps/s added up;
- `targets.closed_loop_wall_per_step_vs_replay`: the closed-loop run's wall time per env step over the replay run's;
- `matmul_gflops`: a 256x256x256 float32 matmul on one thread, the reference workload of the same run: the update is
  compute-bound (~0.5 GFLOP of such matmuls), so the targets are also given scaled by this machine's figure over the
  82 GFLOP/s of the machine that measured the 73 steps/s;
- `update_gflop_per_step`: the matmul work of one gradient step of the lean update, counted from the network shapes
  (`td3_update_flop`), and `matmul_bound_steps_per_s`: the most env steps/s this machine allows if every one of those
  matmuls ran at `matmul_gflops` and nothing else cost time but the bare env's step: a run's `vs_bound` says how
  close it comes, and a target above the bound cannot be met on this machine at the paper's settings.
The targets are the project's: one run >= 1.5x and the sweep >= 2.5x the 73 steps/s of one plain SB3 process (measured
on a quiet 2-core machine); on a machine shared with other jobs, compare the in-run SB3 reference instead.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from catbench.scenario.bank import Bank

if TYPE_CHECKING:
    import gymnasium as gym

PLAIN_SB3_STEPS_PER_S = 73.0
"""One plain SB3 TD3 process at the paper's settings on a quiet 2-core machine (the project's reference measurement)."""
REFERENCE_MATMUL_GFLOPS = 82.0
"""The one-thread 256^3 float32 matmul rate of the machine where `PLAIN_SB3_STEPS_PER_S` was measured."""
RUN_TARGET = 1.5
SWEEP_TARGET = 2.5
CLOSED_LOOP_OVERHEAD_TARGET = 1.15
"""The closed-loop run's wall time per env step at most this times the replay run's (CAT's "cheap in the loop")."""


def bare_env_steps_per_s(env: gym.Env, steps: int, seed: int) -> float:
    """Env steps per second with uniformly random actions (resets included)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 2).astype(np.float32))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def matmul_gflops(size: int = 256, repeats: int = 2_000) -> float:
    """One-thread float32 matmul rate (GFLOP/s) at the update's layer size: the compute bound of TD3 on a CPU."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(0)
    a, b = (torch.randn(size, size, generator=gen) for _ in range(2))
    out = torch.empty(size, size)
    for _ in range(50):
        torch.mm(a, b, out=out)
    start = time.perf_counter()
    for _ in range(repeats):
        torch.mm(a, b, out=out)
    elapsed = time.perf_counter() - start
    torch.set_num_threads(threads)
    return 2.0 * size**3 * repeats / elapsed / 1e9


def td3_update_flop(obs_dim: int, act_dim: int, hidden: Sequence[int], batch: int, policy_delay: int) -> int:
    """Matmul FLOPs (2 per multiply-add) of one lean TD3 gradient step (`catbench.train.lean`), averaged over
    `policy_delay` steps. Critic step: target actor and both target critics forward, both critics forward and
    backward (weight gradients of every layer, input gradients below the first). Actor step, every `policy_delay`:
    actor and Q1 forward, Q1 backward to the action columns only, actor backward (weights, inputs below the first)."""

    def macs(sizes: list[int], skip_first: bool = False) -> int:
        pairs = list(zip(sizes[:-1], sizes[1:], strict=True))
        return sum(a * b for a, b in (pairs[1:] if skip_first else pairs))

    actor, critic = [obs_dim, *hidden, act_dim], [obs_dim + act_dim, *hidden, 1]
    critic_step = macs(actor) + 4 * macs(critic) + 2 * (macs(critic) + macs(critic, skip_first=True))
    actor_step = (2 * macs(actor) + macs(actor, skip_first=True) + macs(critic) + macs(critic, skip_first=True)
                  + act_dim * hidden[0])  # fmt: skip
    return round(2 * batch * (critic_step + actor_step / policy_delay))


def updating_steps_per_s(bank_path: str, pipeline: str, steps: int, warmup: int, seed: int, update: str,
                         env: dict[str, str] | None = None, device: str = "cpu") -> float:  # fmt: skip
    """Steps/s of a run's updating phase: train to the end of the warm-up, then on to `steps`, and divide the
    steps by the second part's training wall time (scene compilation during the warm-up is left out)."""
    import torch

    from catbench.train.config import default_config
    from catbench.train.td3 import train

    os.environ.update(env or {})
    torch.set_num_threads(1)
    bank = Bank(bank_path)
    config = default_config().for_steps(steps, learning_starts=warmup)
    with tempfile.TemporaryDirectory(prefix="catbench-train-speed-") as tmp:
        kwargs = dict(pipeline=pipeline, config=config, checkpoint_every=0, threads=1, update=update, command=[],
                      device=device)  # fmt: skip
        first = train(bank, steps, seed, tmp, stop_at=warmup, **kwargs)
        second = train(bank, steps, seed, tmp, resume=True, **kwargs)
    return (steps - warmup) / (second.metadata["wall_s"] - first.metadata["wall_s"])


def measure_train_speed(bank: Bank, pipelines: Sequence[str], steps: int = 2_000, warmup: int = 500, seed: int = 0,
                        workers: int = 2, repeats: int = 1, device: str = "cpu") -> dict[str, Any]:  # fmt: skip
    """The figures of the module docstring (see there), with the targets and the ratios to them. With `repeats` > 1
    every timed run is repeated, alternating (all pipelines, SB3, the sweep, then again), and each figure is the
    median of its repeats (each repeat under `runs`): one run's figure moves from run to run on a shared machine.
    `device` is where the lean runs' TD3 update runs (the SB3 reference and the bare env stay on the CPU)."""
    from catbench.env.drive import CATDriveEnv

    child_env = {k: os.environ[k] for k in ("CATBENCH_CACHE", "CATBENCH_PRIOR_WEIGHTS") if k in os.environ}
    path = str(bank.path)
    record: dict[str, Any] = {"steps": steps, "warmup": warmup, "workers": workers, "repeats": repeats,
                              "device": device}  # fmt: skip
    env = CATDriveEnv(bank, split="train")
    record["bare_env_steps_per_s"] = bare_env_steps_per_s(env, steps, seed)
    record["matmul_gflops"] = matmul_gflops()
    sweep_pipeline = "closed_loop" if "closed_loop" in pipelines else pipelines[0]
    timed: dict[str, list[float]] = {name: [] for name in [*pipelines, "sb3", "sweep"]}
    for _ in range(repeats):
        for p in pipelines:
            timed[p].append(updating_steps_per_s(path, p, steps, warmup, seed, "lean", None, device))
        timed["sb3"].append(updating_steps_per_s(path, "replay", steps, warmup, seed, "sb3"))
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            args = [(path, sweep_pipeline, steps, warmup, seed + i, "lean", child_env, device) for i in range(workers)]
            rates = list(pool.map(updating_steps_per_s, *zip(*args, strict=True)))
        timed["sweep"].append(float(sum(rates)))
    record["runs"] = timed
    record["train_steps_per_s"] = {p: float(np.median(timed[p])) for p in pipelines}
    record["sb3_train_steps_per_s"] = float(np.median(timed["sb3"]))
    record["sweep_steps_per_s"] = float(np.median(timed["sweep"]))
    record.update(_matmul_bound(record, env.observation_space.shape[0], env.action_space.shape[0]))
    record["sweep_pipeline"] = sweep_pipeline
    best_run = min(record["train_steps_per_s"].values())
    record["lean_vs_sb3"] = record["train_steps_per_s"].get("replay", best_run) / record["sb3_train_steps_per_s"]
    record["targets"] = {
        "plain_sb3_steps_per_s": PLAIN_SB3_STEPS_PER_S,
        "run_steps_per_s": RUN_TARGET * PLAIN_SB3_STEPS_PER_S,
        "sweep_steps_per_s": SWEEP_TARGET * PLAIN_SB3_STEPS_PER_S,
        "slowest_run_vs_plain_sb3": best_run / PLAIN_SB3_STEPS_PER_S,
        "sweep_vs_plain_sb3": record["sweep_steps_per_s"] / PLAIN_SB3_STEPS_PER_S,
        "slowest_run_vs_in_run_sb3": best_run / record["sb3_train_steps_per_s"],
        "sweep_vs_in_run_sb3": record["sweep_steps_per_s"] / record["sb3_train_steps_per_s"],
    }
    scale = record["matmul_gflops"] / REFERENCE_MATMUL_GFLOPS
    record["targets"]["machine_scale"] = scale
    record["targets"]["run_steps_per_s_scaled"] = RUN_TARGET * PLAIN_SB3_STEPS_PER_S * scale
    record["targets"]["sweep_steps_per_s_scaled"] = SWEEP_TARGET * PLAIN_SB3_STEPS_PER_S * scale
    record["targets"]["run_target_vs_bound"] = RUN_TARGET * PLAIN_SB3_STEPS_PER_S / record["matmul_bound_steps_per_s"]
    runs = record["train_steps_per_s"]
    if "replay" in runs and "closed_loop" in runs:
        record["targets"]["closed_loop_overhead_max"] = CLOSED_LOOP_OVERHEAD_TARGET
        record["targets"]["closed_loop_wall_per_step_vs_replay"] = runs["replay"] / runs["closed_loop"]
    record["load_average_1min"] = os.getloadavg()[0]
    record["cpu_count"] = os.cpu_count()
    return record


def _matmul_bound(record: dict[str, Any], obs_dim: int, act_dim: int) -> dict[str, Any]:
    """`update_gflop_per_step`, `matmul_bound_steps_per_s` and each run's share of that bound (module docstring),
    for the paper's TD3 settings on an env of these observation and action sizes."""
    from catbench.train.config import default_config

    config = default_config()
    flop = td3_update_flop(obs_dim, act_dim, config.net_arch, config.batch_size, config.policy_delay)
    bound = 1.0 / (flop / (record["matmul_gflops"] * 1e9) + 1.0 / record["bare_env_steps_per_s"])
    runs = record["train_steps_per_s"]
    return {"update_gflop_per_step": flop / 1e9, "matmul_bound_steps_per_s": bound,
            "vs_bound": {p: v / bound for p, v in runs.items()}}  # fmt: skip


def write_json(record: dict[str, Any], path: str | Path) -> None:
    import json

    from catbench.io import write_atomic

    write_atomic(Path(path), (json.dumps(record, indent=1) + "\n").encode())
