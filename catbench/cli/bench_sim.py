"""`python -m catbench bench sim`: env decision steps per second with lidar, beside bare MuJoCo collision."""

from __future__ import annotations

import argparse

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, print_json, resolve_split_bank
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="env steps/s (lidar on, median over scenes) and first-reset times beside bare MuJoCo collision",
        description="Median over the split's scenes of env decision steps per second, and of bare MuJoCo "
        "(substeps x mj_kinematics + mj_collision) on the same scenes compiled with one slot, measured in the same "
        "process; also the env's first reset of each scene (median, p90), compiled and from the scene store.",
    )
    add_bank(parser)
    add_split(parser)
    parser.add_argument("--steps", type=int, default=200, help="timed decision steps per scene (default 200)")
    add_limit(parser)
    add_seed(parser)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from catbench.bench.provenance import provenance
    from catbench.bench.sim_speed import measure_sim_speed

    if args.steps < 1:
        raise CatbenchError(f"--steps must be >= 1, got {args.steps}")
    resolved = resolve_split_bank(args.bank, args.split, quiet=True)
    record = measure_sim_speed(resolved.bank, args.split, steps=args.steps, limit=args.limit, seed=args.seed)
    record.update(provenance(resolved, args.seed))
    if args.json:
        print_json(record)
    else:
        print(f"bank: {resolved.describe()}")
        print(
            f"env {record['env_steps_per_s']:.0f} steps/s (lidar {record['lidar_beams']} beams), bare MuJoCo "
            f"{record['bare_mujoco_steps_per_s']:.0f} steps/s ({record['substeps']} substeps), ratio "
            f"{record['ratio']:.3f}; first reset {record['first_reset_ms_median']:.1f} ms (p90 "
            f"{record['first_reset_ms_p90']:.1f} ms; {record['first_reset_store_hits']} scenes from the scene store), "
            f"compiled {record['first_reset_cold_ms_median']:.1f} ms (p90 {record['first_reset_cold_ms_p90']:.1f} ms), "
            f"repeated reset {record['reset_ms_median']:.2f} ms; medians "
            f"over {record['n_scenes']} scenes; targets {record['target_env_steps_per_s']} env steps/s, ratio "
            f"{record['target_ratio']}, first reset {record['target_first_reset_ms']:.0f} ms"
        )
    return 0
