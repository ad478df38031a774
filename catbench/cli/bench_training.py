"""`python -m catbench bench training`: the Table-2 sweep (train every pipeline x seed, evaluate, aggregate)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from catbench.cli.common import add_bank, add_workers, positive_int, print_json
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    from catbench.bench.table2.config import DEFAULT_PIPELINES, PROTOCOLS

    parser = subparsers.add_parser(
        "training",
        help="the Table-2 sweep: train each pipeline x seed, evaluate every K steps in both settings (resumable)",
        description="Trains every (pipeline, seed) on the train split and evaluates each run every --eval-every "
        "steps and at the end on the test split, with logged and with CAT traffic (catbench.bench.table2). "
        "Rerunning into the same --out resumes unfinished runs; finished runs are never redone. Presets: "
        + "; ".join(f"{k}: {v['steps']} steps, eval every {v['eval_every']}"
                   + (f" (every {v['dense_every']} after {v['dense_from']})" if "dense_every" in v else "")
                   for k, v in PROTOCOLS.items()),
    )
    parser.add_argument("--pipelines", default=",".join(DEFAULT_PIPELINES), help="comma-separated pipelines")
    parser.add_argument(
        "--seeds", "--seed", dest="seeds", default="0,1,2", help="comma-separated training seeds (default 0,1,2)"
    )
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="cpu", help="preset (default cpu)")
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (overrides the protocol)")
    parser.add_argument("--eval-every", type=int, default=None, help="steps between evaluations (overrides it)")
    parser.add_argument(
        "--eval-limit", type=positive_int, default=None, metavar="N", help="evaluate on the first N test scenes only"
    )
    parser.add_argument("--out", required=True, help="sweep folder (keep it outside the work tree)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local", help="local processes or Ray")
    add_workers(parser, 2, "runs at once (2: one per core here)")
    parser.add_argument("--update", choices=("lean", "sb3"), default="lean", help="TD3 update path (default lean)")
    parser.add_argument("--loop", default="paper", help="training-loop preset: paper (default) or release")
    add_bank(parser)
    parser.add_argument(
        "--report", action="store_true", help="train nothing: summarise the runs already finished in --out"
    )
    parser.add_argument(
        "--baseline",
        default=None,
        metavar="DIR",
        help="a finished sweep of the same settings but the training loop (e.g. leaderboard/results/table2) to read "
        "this one against: summary.json gains versus_baseline",
    )
    parser.add_argument("--json", action="store_true", help="print summary.json")
    parser.set_defaults(func=run)


def parse_list(text: str, name: str, cast=str) -> tuple:
    """A comma-separated argument as a tuple; empty or malformed raises naming the argument."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CatbenchError(f"{name}: empty")
    try:
        return tuple(cast(t) for t in items)
    except ValueError:
        raise CatbenchError(f"{name}: cannot read {text!r}") from None


def run(args: argparse.Namespace) -> int:
    from catbench.bench.provenance import provenance
    from catbench.bench.table2.config import LAST_EVALS, PROGRESS_LOG, PROTOCOLS, SweepConfig
    from catbench.bench.table2.report import table_markdown
    from catbench.bench.table2.sweep import report_sweep, run_sweep
    from catbench.scenario.default import resolve_bank

    preset = PROTOCOLS[args.protocol]
    overridden = args.steps is not None or args.eval_every is not None
    config = SweepConfig(
        pipelines=parse_list(args.pipelines, "--pipelines"),
        seeds=parse_list(args.seeds, "--seeds", int),
        steps=preset["steps"] if args.steps is None else args.steps,
        eval_every=preset["eval_every"] if args.eval_every is None else args.eval_every,
        protocol=f"{args.protocol}+custom" if overridden else args.protocol,
        eval_limit=args.eval_limit,
        workers=args.workers,
        executor=args.executor,
        update=args.update,
        loop=args.loop,
        dense_from=preset.get("dense_from"),
        dense_every=preset.get("dense_every"),
        last_evals=preset.get("last_evals", LAST_EVALS),
    ).validate()
    resolved = resolve_bank(args.bank, quiet=True)
    print(f"sweep on {resolved.describe()}: {len(config.runs())} runs", file=sys.stderr)
    if not args.report:
        print(f"progress: a line per evaluation here and in {Path(args.out) / PROGRESS_LOG}", file=sys.stderr)
    sweep = report_sweep if args.report else run_sweep
    summary = sweep(resolved.bank, config, args.out, provenance(resolved), args.baseline)
    if args.json:
        from catbench.bench.generation import nan_to_none

        print_json(nan_to_none(summary))
    else:
        print(table_markdown(summary))
    return 0
