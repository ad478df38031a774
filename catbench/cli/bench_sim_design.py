"""`python -m catbench bench sim-design`: the timings behind the simulator's design (`catbench.bench.sim_design`)."""

from __future__ import annotations

import argparse

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, print_json, resolve_split_bank
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sim-design",
        help="ego contact variants, numpy vs mj_multiRay lidar, curb counts and compile times (medians over scenes)",
        description="Per scene of the split: the compiled model's counts, the free-joint vs mocap-pair ego per "
        "substep, the numpy vs mj_multiRay lidar per scan; medians over scenes, beside `bench sim`'s env speed.",
    )
    add_bank(parser)
    add_split(parser)
    add_limit(parser, "scenes of the split (default 20)")
    parser.add_argument("--steps", type=int, default=200, help="timed env decision steps per scene (default 200)")
    add_seed(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from catbench.bench.provenance import provenance
    from catbench.bench.sim_design import design_timings

    if args.steps < 1:
        raise CatbenchError(f"--steps must be >= 1, got {args.steps}")
    resolved = resolve_split_bank(args.bank, args.split, quiet=True)
    limit = 20 if args.limit is None else args.limit
    record = design_timings(resolved.bank, args.split, limit, args.steps, args.seed)
    record.update(provenance(resolved, args.seed))
    print_json(record)
    return 0
