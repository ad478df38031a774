"""`python -m catbench run`: the main job on the default bank — its summary, the agents' logged-traffic rollouts, the
generation benchmark (the CAT paper's Table 1) against the replay, IDM and pretrained agents, as a table, and the
shipped trained policies evaluated in `eval`'s two settings (a small Table 2: log replay, and CAT (N=1) against the
policy's own rollout).

The bank is `--bank`, else `$CATBENCH_SCENARIOS` (the WOMD scenes), else the built-in synthetic bank. Every method
of Table 1 runs on every test scene; on a bank of more than 40 test scenes (WOMD's 98) on two worker processes
(the README holds the measured times);
`--methods`, `--limit` and `--workers` override. `raw` always runs: its episodes are the agents' logged-traffic
rollouts. Default agents or methods whose weights are missing are skipped with a warning; named ones must load.
The attack figures equal those of `python -m catbench bench generation` with the same seed whatever the workers;
its generation times, measured with one worker, are the reference (two workers share the CPU). Results go to a
resumable folder in the cache (or `--out`); `--fresh` starts it over.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

import numpy as np

from catbench.cli.common import add_bank, add_limit, add_seed, add_workers, resolve_split_bank
from catbench.scenario.types import AgentType, ScenarioError

RUN_AGENTS = ("replay", "idm", "pretrained")
"""The agents `run` attacks, in order."""

ALL_METHODS = ("raw", "rule", "m2i", "strive", "cat1", "cat5")

SHIPPED_POLICIES = ("pretrained", "closed_loop")
"""The trained agents `run` evaluates in both settings of `eval` (the small Table 2), where their weights exist."""
"""The methods `run` runs by default: the paper's Table 1 and the rule-based baseline."""

LARGE_BANK_SCENES = 40
"""Banks with more test scenes than this run on `LARGE_BANK_WORKERS` processes."""

LARGE_BANK_WORKERS = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="bank summary, then the generation benchmark (Table 1) with replay, IDM and pretrained agents",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_bank(parser)
    add_seed(parser)
    parser.add_argument("--agents", default=None, help=f"agents (default {','.join(RUN_AGENTS)})")
    parser.add_argument("--methods", default=None, help="methods (default: see above)")
    add_limit(parser, "test scenes")
    add_workers(parser, None, "processes (default 1, or 2 on a large bank)")
    parser.add_argument("--out", default=None, help="results folder (default: one in the cache, resumed)")
    parser.add_argument("--fresh", action="store_true", help="discard the results folder's earlier results")
    parser.add_argument("--plots", action="store_true", help="write a bird's-eye PNG per scene")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def bank_summary(resolved) -> str:
    bank = resolved.bank
    agents = np.zeros(len(AgentType), np.int64)
    features = 0
    for scenario in bank.scenarios():
        agents += np.bincount(scenario.agent_type, minlength=len(AgentType))
        features += scenario.road_map.n_features
    info = bank.info()
    lines = [
        f"bank: {resolved.describe()}",
        f"  path: {bank.path}",
        f"  splits: train {info['splits']['train']}, test {info['splits']['test']}",
        "  agents: " + ", ".join(f"{t.name.lower()} {int(agents[t])}" for t in AgentType),
        f"  map features: {features}",
        f"  skipped: {len(info['skipped'])}, duplicate scene ids: {len(info['duplicates'])}",
    ]
    return "\n".join(lines)


def rollout_summary(rows, agents, seed: int) -> str:
    """One line per agent over its logged-traffic rollouts (the `raw` episodes), as `rollout` prints it."""
    from catbench.bench.metrics import EpisodeRow, summarize
    from catbench.cli.cmd_rollout import format_summary

    lines = [f"rollouts (test split, logged traffic, seed {seed}):"]
    fields = EpisodeRow.__dataclass_fields__
    for agent in agents:
        mine = [r for r in rows if r["method"] == "raw" and r["agent"] == agent]
        episodes = [
            EpisodeRow(**{k: (tuple(r[k].split(";")) if r[k] else ()) if k == "crashed_with" else r[k]
                          for k in fields})
            for r in mine
        ]  # fmt: skip
        lines.append("  " + format_summary(agent, summarize(episodes)))
    return "\n".join(lines)


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def drop_unavailable(config, agents: bool, methods: bool):
    """The config without the default agents / methods whose weights do not load, and a note for each dropped."""
    from catbench.bench.generation import check_available

    notes, keep_agents, keep_methods = [], list(config.agents), list(config.methods)
    if agents:
        for agent in config.agents:
            try:
                check_available(dataclasses.replace(config, agents=(agent,), methods=("raw",)))
            except ScenarioError as err:
                keep_agents.remove(agent)
                notes.append(f"skipped {err}")
    if methods:
        for method in config.methods:
            try:
                check_available(dataclasses.replace(config, agents=("replay",), methods=(method,)))
            except ScenarioError as err:
                keep_methods.remove(method)
                notes.append(f"skipped method {method!r}: {err}")
    if not keep_agents:
        raise ScenarioError("; ".join(notes))
    return dataclasses.replace(config, agents=tuple(keep_agents), methods=tuple(keep_methods)), notes


def run(args: argparse.Namespace) -> int:
    from catbench.bench.generation import GenerationConfig, run_generation
    from catbench.cli.bench_generation import default_out

    resolved = resolve_split_bank(args.bank, "test", quiet=args.quiet)
    print(bank_summary(resolved), flush=True)
    n_test = len(resolved.bank.ids("test"))
    n_scenes = min(n_test, args.limit or n_test)
    large = n_scenes > LARGE_BANK_SCENES
    methods = _names(args.methods) if args.methods else ALL_METHODS
    if "raw" not in methods:
        methods = ("raw", *methods)  # the logged-traffic rollouts
    config = GenerationConfig(
        split="test", agents=_names(args.agents) if args.agents else RUN_AGENTS, methods=methods, seed=args.seed,
        limit=args.limit, workers=args.workers or (LARGE_BANK_WORKERS if large else 1), plots=args.plots,
    )  # fmt: skip
    try:
        config.validate()
    except ValueError as err:
        raise ScenarioError(str(err)) from None
    # Defaults whose weights are missing (an untrained checkout) are skipped and said so; named ones must load.
    config, notes = drop_unavailable(config, agents=not args.agents, methods=not args.methods)
    for note in notes:
        print(f"warning: {note}", file=sys.stderr)
    out = Path(args.out) if args.out else default_out(resolved.bank.sha256, "test", args.seed, prefix="run")
    if args.fresh:
        shutil.rmtree(out, ignore_errors=True)
    not_run = [m for m in ALL_METHODS if m not in config.methods]
    print(
        f"generation benchmark: {', '.join(config.agents)} x {', '.join(config.methods)} on {n_scenes} test "
        f"scenes, {config.workers} worker(s)"
        + (f"; not run here: {', '.join(not_run)} (`python -m catbench bench generation` runs them)" if not_run else "")
        + f"\nresults: {out}",
        flush=True,
    )
    result = run_generation(
        resolved.bank, out, config, bank_kind=resolved.kind, bank_origin=resolved.origin,
        progress=not args.quiet and sys.stderr.isatty(),
    )  # fmt: skip
    print(rollout_summary(result.rows, config.agents, args.seed))
    print()
    print(result.table, end="")
    print()
    print(shipped_policies_table(resolved.bank, args.seed, args.limit, notes), end="")
    for note in notes:
        print(f"Note: {note}")
    return 0


def shipped_policies_table(bank, seed: int, limit: int | None, notes: list[str]) -> str:
    """The small Table 2: each of `SHIPPED_POLICIES` whose weights load, evaluated as `eval` does; a note for each
    that does not (a checkout without that agent's weights)."""
    from catbench.agents import get_agent
    from catbench.bench.evaluate import evaluate, table2_markdown

    summaries, n_scenes = {}, 0
    for name in SHIPPED_POLICIES:
        try:
            agent = get_agent(name)
        except (ValueError, FileNotFoundError, ScenarioError) as err:
            notes.append(f"policy {name!r} not evaluated: {err}")
            continue
        result = evaluate(agent, bank, "test", seed=seed, limit=limit)
        summaries[name] = result.summary
        n_scenes = len({e["scenario_id"] for e in result.episodes})
    return table2_markdown(summaries, n_scenes) if summaries else ""
