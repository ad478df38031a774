"""`python -m catbench bench generation`: the generation benchmark (the CAT paper's Table 1).

    python -m catbench bench generation --bank BANK --split test --agents replay,idm,pretrained
        --methods raw,rule,m2i,strive,cat1,cat5 --seed 0 --out DIR [--limit N] [--workers W] [--plots]

Writes DIR/episodes.csv, DIR/summary.json and DIR/table.md (and DIR/plots/*.png) and prints the table; a rerun
into the same DIR resumes. See `catbench.bench.generation`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from catbench.cli.common import add_scene_work, executor_from, out_folder
from catbench.errors import CatbenchError
from catbench.scenario.default import cache_dir


def _names(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return names


def _env_change(text: str) -> tuple[str, object]:
    import json

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def add_generation_arguments(parser: argparse.ArgumentParser, agents: str, methods: str) -> None:
    """The benchmark's options (shared with `python -m catbench run`)."""
    from catbench.bench.generation import METHODS

    add_scene_work(parser, 1, "processes (or Ray CPUs) over scenes (1: generation times need it)")
    parser.add_argument("--agents", type=_names, default=_names(agents), help=f"agents (default {agents})")
    parser.add_argument(
        "--methods", type=_names, default=_names(methods), help=f"methods of {', '.join(METHODS)} (default {methods})"
    )
    parser.add_argument("--out", type=out_folder, default=None, help="output folder (default: a folder in the cache)")
    parser.add_argument("--plots", action="store_true", help="write a bird's-eye PNG per scene to OUT/plots")
    parser.add_argument(
        "--env",
        type=_env_change,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change the env config, e.g. terminate_on_arrival=false (VALUE is JSON; repeatable; default: none)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(subparsers: argparse._SubParsersAction) -> None:
    from catbench.bench.generation import DEFAULT_AGENTS, DEFAULT_METHODS

    parser = subparsers.add_parser(
        "generation",
        help="attack success of each generator against each agent (the paper's Table 1)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_generation_arguments(parser, ",".join(DEFAULT_AGENTS), ",".join(DEFAULT_METHODS))
    parser.add_argument(
        "--videos", type=int, default=0, metavar="N",
        help="also render the first N judged episodes to OUT/videos/*.mp4 (see python -m catbench render)",
    )  # fmt: skip
    parser.set_defaults(func=run)


def default_out(bank_sha256: str, split: str, seed: int, prefix: str = "generation") -> Path:
    return cache_dir() / "runs" / f"{prefix}-{bank_sha256[:12]}-{split}-s{seed}"


def run_from_args(args: argparse.Namespace, resolved, prefix: str = "generation"):
    """Run the benchmark for parsed arguments on a resolved bank; returns the `GenerationResult`."""
    from catbench.bench.generation import GenerationConfig, run_generation

    config = GenerationConfig(
        split=args.split,
        agents=args.agents,
        methods=args.methods,
        seed=args.seed,
        limit=args.limit,
        workers=args.workers,
        plots=args.plots,
        drive=dict(args.env),
    )
    try:
        config.validate()
    except ValueError as err:
        raise CatbenchError(str(err)) from None  # a usage error: exit 2
    out = args.out or default_out(resolved.bank.sha256, args.split, args.seed, prefix)
    print(f"output: {out}", file=sys.stderr)
    print_resumed(Path(out), config, resolved.bank.ids(args.split)[: args.limit])
    return run_generation(
        resolved.bank,
        out,
        config,
        bank_kind=resolved.kind,
        bank_origin=resolved.origin,
        progress=not args.no_progress,
        executor=executor_from(args),
    )


def realism_cost(provenance) -> str:
    """The realism pass's seconds against this invocation's wall time (the budget: under 10 %): the workers' share
    ran on `workers` processes at once, so it costs the run its seconds / workers; the rest ran alone."""
    parts = provenance.get("realism_s", {})
    total, wall = sum(parts.values()), provenance.get("elapsed_s_this_invocation") or 0.0
    workers = max(int(provenance.get("workers") or 1), 1)
    cost = parts.get("episodes", 0.0) / workers + sum(v for k, v in parts.items() if k != "episodes")
    ratio = f", {100 * cost / wall:.1f} % of the run's {wall:.1f} s wall time ({workers} workers)" if wall else ""
    detail = ", ".join(f"{k} {v:.2f} s" for k, v in parts.items())
    return f"\nrealism pass: {total:.2f} s ({detail}){ratio}"


def print_resumed(out: Path, config, scenario_ids, hint: str = "", to_stdout: bool = False) -> None:
    """Say that a rerun resumes and how much of the folder it keeps (it reruns only the rest)."""
    from catbench.bench.run_summary import kept_results

    kept, needed = kept_results(out, config, scenario_ids)
    if kept:
        print(f"resuming {out}: {kept} of {needed} results kept, {needed - kept} to run{hint}",
              file=sys.stdout if to_stdout else sys.stderr)  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from catbench.scenario.default import resolve_bank

    resolved = resolve_bank(args.bank)
    result = run_from_args(args, resolved)
    print(result.table, end="")
    print(realism_cost(result.summary["provenance"]))
    print(f"\nwrote {result.out}/episodes.csv, summary.json, table.md" + (", plots/" if args.plots else ""))
    return write_videos(result.out, args.videos, resolved.bank, not args.no_progress) if args.videos > 0 else 0


def write_videos(results: Path, n: int, bank, progress: bool) -> int:
    """Render the first n judged episodes of a results folder; 1 when any is missing or does not match."""
    from catbench.render import render_results

    reports = render_results(results, n, bank, progress=progress)
    for r in reports:
        where = r.path if r.path is not None else "skipped"
        print(f"video {r.scenario_id} {r.agent} {r.method}: {where}" + (f" ({r.problem})" if r.problem else ""))
    return 0 if all(r.matches for r in reports) else 1
