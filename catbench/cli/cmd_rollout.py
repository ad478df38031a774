"""`python -m catbench rollout`: run an agent once on every scene of a bank split and print the rollout metrics."""

from __future__ import annotations

import argparse
import sys

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, out_file, print_json, resolve_split_bank
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "rollout",
        help="run an agent on a bank split (logged traffic) and print route completion, crash, out-of-road rates",
        description="Run an agent once per scene of a split, seeded; print the means over scenes (crash = vehicle or "
        "VRU) and optionally write one CSV row per episode.",
    )
    add_bank(parser)
    add_split(parser)
    parser.add_argument("--agent", default="idm", help="agent name (default idm; an unknown name lists them all)")
    add_seed(parser)
    add_limit(parser)
    parser.add_argument("--out", type=out_file, default=None, help="write one row per episode to this CSV file")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def format_summary(agent: str, summary: dict) -> str:
    """One line per agent, in per cent as the tables print rates (the JSON keeps the fractions)."""
    return (
        f"{agent}: {summary['episodes']} episodes, route completion {_pct(summary['route_completion'])}, "
        f"crash rate {_pct(summary['crash_rate'])} (vehicle {_pct(summary['crash_vehicle_rate'])}, "
        f"VRU {_pct(summary['crash_vru_rate'])}; object contacts {_pct(summary['crash_object_rate'])}, not "
        f"counted), out of road {_pct(summary['out_of_road_rate'])}, success {_pct(summary['success_rate'])}"
    )


def run(args: argparse.Namespace) -> int:
    from catbench.agents import get_agent
    from catbench.bench.provenance import provenance
    from catbench.bench.rollout import rollout, write_rows_csv

    try:
        agent = get_agent(args.agent)
    except ValueError as err:
        raise CatbenchError(str(err)) from None
    resolved = resolve_split_bank(args.bank, args.split, quiet=args.quiet)
    result = rollout(
        agent, resolved.bank, args.split, seed=args.seed, limit=args.limit,
        progress=not args.quiet and sys.stderr.isatty(),
    )  # fmt: skip
    if args.out:
        write_rows_csv(result.rows, args.out)
    record = {**result.summary, "agent": agent.name, "split": args.split, **provenance(resolved, args.seed)}
    if args.json:
        print_json(record)
    else:
        print(f"bank: {resolved.describe()}")
        print(format_summary(agent.name, result.summary))
        if args.out:
            print(f"rows: {args.out}")
    return 0
