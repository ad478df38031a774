"""Compare TD3 implementations at the paper's settings on `CATDriveEnv`: SB3's update, catbench's lean update, and
SBX (JAX) when it is installed (`pip install sbx-rl`; not a catbench dependency). Each round runs every backend once,
in its own process with one thread, alternating, and prints the env steps/s of its updating phase (after the
warm-up); the figures docs/measured.md's "Training speed" section gives for SBX came from this script.

    python scripts/td3_backends.py --backends sb3,lean,sbx --rounds 2 --seed 0
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def steps_per_s(backend: str, steps: int, warmup: int, seed: int) -> float:
    """Env steps/s of SB3's `learn` after `warmup` random steps, on the synthetic bank's train split."""
    import numpy as np
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    from catbench.env.drive import CATDriveEnv
    from catbench.scenario.default import synthetic_bank
    from catbench.train.config import default_config

    torch.set_num_threads(1)
    if backend == "sbx":
        from sbx import TD3
    elif backend == "lean":
        from catbench.train.lean import LeanTD3 as TD3
    else:
        from stable_baselines3 import TD3
    c = default_config()
    env = CATDriveEnv(synthetic_bank(quiet=True).bank, split="train")
    noise = NormalActionNoise(np.zeros(2), c.exploration_noise * np.ones(2))
    model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": list(c.net_arch)}, learning_rate=c.learning_rate,
                batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, train_freq=c.train_freq,
                gradient_steps=c.gradient_steps, learning_starts=warmup, buffer_size=steps + warmup,
                policy_delay=c.policy_delay, target_policy_noise=c.target_policy_noise,
                target_noise_clip=c.target_noise_clip, action_noise=noise, seed=seed)  # fmt: skip

    class Clock(BaseCallback):
        start = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps == warmup + 1:
                self.start = time.perf_counter()
            return True

    clock = Clock()
    model.learn(warmup + steps, callback=clock)
    return (steps - 1) / (time.perf_counter() - clock.start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--backends", default="sb3,lean,sbx", help="comma-separated: sb3, lean, sbx")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=2_000, help="timed env steps per run")
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--one", help=argparse.SUPPRESS)  # a single measurement, in the child process
    args = parser.parse_args()
    if args.one:
        print(steps_per_s(args.one, args.steps, args.warmup, args.seed))
        return 0
    backends = [b for b in args.backends.split(",") if b]
    unknown = sorted(set(backends) - {"sb3", "lean", "sbx"})
    if unknown or args.rounds < 1 or args.steps < 2 or args.warmup < 1:
        parser.error(f"--backends: unknown {unknown}" if unknown else "--rounds, --steps, --warmup: must be positive")
    env = {**os.environ, "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # fmt: skip
    for round_ in range(args.rounds):
        for backend in backends:
            command = [sys.executable, __file__, "--one", backend, "--steps", str(args.steps),
                       "--warmup", str(args.warmup), "--seed", str(args.seed)]  # fmt: skip
            out = subprocess.run(command, env=env, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"round {round_}: {backend} failed: {out.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
                continue
            print(f"round {round_}: {backend} {float(out.stdout.split()[-1]):.1f} env steps/s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
