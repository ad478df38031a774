"""`python -m catbench bench train-speed`: training env steps/s per pipeline and for the sweep, beside the bare env."""

from __future__ import annotations

import argparse

from catbench.cli.common import add_bank, add_seed, add_workers, print_json
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train-speed",
        help="TD3 training steps/s at the paper's settings: one run per pipeline, the sweep, the bare env",
        description="A fixed short run per pipeline (one torch thread), timed over its updating phase; the SB3 "
        "update as in-run reference; `--workers` runs at once for the sweep; the bare env with random actions "
        "(catbench.bench.train_speed).",
    )
    add_bank(parser)
    parser.add_argument("--pipelines", default="replay,rule,open_loop,closed_loop", help="comma-separated")
    parser.add_argument("--steps", type=int, default=2_000, help="env steps per timed run (default 2000)")
    parser.add_argument("--warmup", type=int, default=500, help="random warm-up steps, not timed (default 500)")
    add_workers(parser, 2, "runs at once for sweep_steps_per_s")
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="time every run this many times, alternating, and report medians (default 1)",
    )
    add_seed(parser)
    parser.add_argument("--device", default="cpu", help="where the lean runs' TD3 update runs: cpu, cuda, cuda:N")
    parser.add_argument("--out", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from catbench.bench.provenance import provenance
    from catbench.bench.train_speed import measure_train_speed, write_json
    from catbench.cli.bench_training import parse_list
    from catbench.scenario.default import resolve_bank
    from catbench.train.pipelines import pipeline_names
    from catbench.train.td3 import resolve_device

    pipelines = parse_list(args.pipelines, "--pipelines")
    unknown = [p for p in pipelines if p not in pipeline_names()]
    if unknown:
        raise CatbenchError(f"--pipelines: unknown {', '.join(unknown)}; known: {', '.join(pipeline_names())}")
    if args.warmup < 1 or args.steps <= args.warmup:
        raise CatbenchError(f"--steps / --warmup: need 1 <= warmup < steps, got {args.warmup} and {args.steps}")
    if args.workers < 1:
        raise CatbenchError(f"--workers: must be >= 1, got {args.workers}")
    if args.repeats < 1:
        raise CatbenchError(f"--repeats: must be >= 1, got {args.repeats}")
    device = resolve_device(args.device)
    resolved = resolve_bank(args.bank, quiet=True)
    record = measure_train_speed(
        resolved.bank, pipelines, args.steps, args.warmup, args.seed, args.workers, args.repeats, device
    )
    record.update(provenance(resolved, args.seed))
    if args.out:
        write_json(record, args.out)
    if args.json:
        print_json(record)
    else:
        runs = ", ".join(f"{p} {v:.0f}" for p, v in record["train_steps_per_s"].items())
        print(
            f"train steps/s: {runs}; SB3 update {record['sb3_train_steps_per_s']:.0f}; sweep of "
            f"{args.workers} {record['sweep_steps_per_s']:.0f}; bare env {record['bare_env_steps_per_s']:.0f}; "
            f"256^3 matmul {record['matmul_gflops']:.0f} GFLOP/s, so at most "
            f"{record['matmul_bound_steps_per_s']:.0f} steps/s ({record['update_gflop_per_step']:.3f} GFLOP/update)"
        )
    return 0
