"""`python -m catbench run`: the main job on the default bank — its summary, the agents' logged-traffic rollouts, the
generation benchmark (the CAT paper's Table 1) against the replay, IDM and pretrained agents, as a table, and the
shipped trained policies evaluated in `eval`'s two settings (a small Table 2: log replay, and CAT (N=1) against the
policy's own rollout).

The bank is `--bank`, else `$CATBENCH_SCENARIOS` (the WOMD scenes), else the built-in synthetic bank. Every method
of Table 1 runs on every scene of `--split` (default test); on a split of more than 40 scenes (WOMD's 98 test
scenes) on two worker processes (the README holds the measured times);
`--methods`, `--limit` and `--workers` override. `raw` always runs: its episodes are the agents' logged-traffic
rollouts. Default agents or methods whose weights are missing are skipped with a warning; named ones must load.
The attack figures equal those of `python -m catbench bench generation` with the same seed whatever the workers;
its generation times, measured with one worker, are the reference (two workers share the CPU). Results go to a
resumable folder in the cache (or `--out`); `--fresh` starts it over.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from catbench.cli.common import add_scene_work, executor_from, fit_width, out_folder, resolve_split_bank
from catbench.errors import CatbenchError

LARGE_BANK_SCENES = 40
"""Banks with more scenes in the split than this run on `LARGE_BANK_WORKERS` processes."""

LARGE_BANK_WORKERS = 2

SYNTHETIC_NOTE = (
    "note: this is the built-in synthetic bank: its {n} {split} scenes give wide intervals, and its results are not "
    "comparable with the paper's numbers (100 WOMD test scenes in MetaDrive). For the WOMD scenes set "
    "CATBENCH_SCENARIOS=/path/to/raw_scenes_500.tar.xz (or pass --bank)."
)


def register(subparsers: argparse._SubParsersAction) -> None:
    from catbench.bench.generation.config import DEFAULT_AGENTS

    parser = subparsers.add_parser(
        "run",
        help="bank summary, then the generation benchmark (Table 1) with replay, IDM and pretrained agents",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scene_work(parser, None, "processes (default 1, or 2 on a large bank)")
    parser.add_argument("--agents", default=None, help=f"agents (default {','.join(DEFAULT_AGENTS)})")
    parser.add_argument("--methods", default=None, help="methods (default: those of Table 1 and rule)")
    parser.add_argument(
        "--out", type=out_folder, default=None, help="results folder (default: one in the cache, resumed)"
    )
    parser.add_argument("--fresh", action="store_true", help="discard the results folder's earlier results")
    parser.add_argument("--plots", action="store_true", help="write a bird's-eye PNG per scene")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def bank_summary(resolved) -> str:
    from catbench.bench.run_summary import bank_overview
    from catbench.cli.cmd_scenarios import skipped_lines

    overview = bank_overview(resolved.bank)
    splits, agents = overview["splits"], overview["agents"]
    lines = [
        f"bank: {resolved.describe()}",
        f"  path: {resolved.bank.path}",
        f"  splits: train {splits['train']}, test {splits['test']}",
        "  agents: " + ", ".join(f"{name} {n}" for name, n in agents.items()),
        f"  map features: {overview['map_features']}",
        f"  skipped: {overview['skipped']}, duplicate scene ids: {overview['duplicates']}",
    ]
    return "\n".join(lines + skipped_lines(resolved.bank.info()))


def rollout_summary(rows, agents, seed: int, split: str) -> str:
    """One line per agent over its logged-traffic rollouts (the `raw` episodes), as `rollout` prints it."""
    from catbench.bench.run_summary import raw_rollout_summaries
    from catbench.cli.cmd_rollout import format_summary

    summaries = raw_rollout_summaries(rows, agents)
    lines = [f"rollouts ({split} split, logged traffic, seed {seed}):"]
    lines += ["  " + format_summary(agent, summary) for agent, summary in summaries.items()]
    return "\n".join(lines)


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _config(args: argparse.Namespace, n_scenes: int):
    """The generation config of the command line; defaults whose weights are missing (an untrained checkout) are
    dropped with a note, named agents and methods must load."""
    from catbench.bench.generation import DEFAULT_AGENTS, DEFAULT_METHODS, GenerationConfig
    from catbench.bench.run_summary import drop_unavailable

    methods = _names(args.methods) if args.methods else DEFAULT_METHODS
    if "raw" not in methods:
        methods = ("raw", *methods)  # the logged-traffic rollouts
    workers = args.workers or (LARGE_BANK_WORKERS if n_scenes > LARGE_BANK_SCENES else 1)
    config = GenerationConfig(
        split=args.split, agents=_names(args.agents) if args.agents else DEFAULT_AGENTS, methods=methods,
        seed=args.seed, limit=args.limit, workers=workers, plots=args.plots,
    )  # fmt: skip
    try:
        config.validate()
    except ValueError as err:
        raise CatbenchError(str(err)) from None
    return drop_unavailable(config, agents=not args.agents, methods=not args.methods)


def _out(args: argparse.Namespace, resolved, config, ids) -> Path:
    """The results folder, emptied with --fresh; a resumed one says how much of it is kept."""
    from catbench.cli.bench_generation import default_out, print_resumed

    out = Path(args.out) if args.out else default_out(resolved.bank.sha256, args.split, args.seed, prefix="run")
    if args.fresh:
        shutil.rmtree(out, ignore_errors=True)
    print_resumed(out, config, ids, " (--fresh starts over)", to_stdout=True)
    return out


def run(args: argparse.Namespace) -> int:
    from catbench.bench.generation import DEFAULT_METHODS, run_generation

    resolved = resolve_split_bank(args.bank, args.split, quiet=args.quiet)
    print(bank_summary(resolved), flush=True)
    ids = resolved.bank.ids(args.split)[: args.limit]
    config, notes = _config(args, len(ids))
    for note in notes:
        print(f"warning: {note}", file=sys.stderr)
    if resolved.kind == "synthetic":
        print(fit_width(SYNTHETIC_NOTE.format(n=len(ids), split=args.split)))
    not_run = [m for m in DEFAULT_METHODS if m not in config.methods]
    print(
        fit_width(
            f"generation benchmark: {', '.join(config.agents)} x {', '.join(config.methods)} on {len(ids)} "
            f"{args.split} scenes, {config.workers} worker(s)"
            + (f"; not run here: {', '.join(not_run)} (`python -m catbench bench generation` runs them)" if not_run
               else "")
        ),
        flush=True,
    )  # fmt: skip
    out = _out(args, resolved, config, ids)
    print(f"results: {out}", flush=True)
    result = run_generation(
        resolved.bank, out, config, bank_kind=resolved.kind, bank_origin=resolved.origin,
        progress=not args.quiet and sys.stderr.isatty(), executor=executor_from(args, config.workers),
    )  # fmt: skip
    print(fit_width(rollout_summary(result.rows, config.agents, args.seed, args.split)))
    print()
    print(fit_width(result.table), end="")
    print()
    print(fit_width(shipped_policies_table(resolved.bank, args.seed, args.limit, notes, args.split)), end="")
    for note in notes:
        print(fit_width(f"Note: {note}"))
    return 0


def shipped_policies_table(bank, seed: int, limit: int | None, notes: list[str], split: str = "test") -> str:
    """The small Table 2 of the shipped policies whose weights load; a note for each that does not."""
    from catbench.bench.evaluate import table2_markdown
    from catbench.bench.run_summary import shipped_policy_summaries

    summaries, n_scenes, missing = shipped_policy_summaries(bank, split, seed, limit)
    notes.extend(missing)
    return table2_markdown(summaries, n_scenes, split) if summaries else ""
