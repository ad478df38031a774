"""`python -m catbench run`: the main job on the default bank: its summary, then the replay and IDM agents driven
through every test scene with logged traffic (seeded), with their rollout metrics."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from catbench.cli.common import add_bank, add_seed
from catbench.scenario.default import resolve_bank
from catbench.scenario.types import AgentType, ScenarioError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run the main job on the default bank and print its summary")
    add_bank(parser)
    add_seed(parser)
    parser.add_argument("--limit", type=int, default=None, help="drive only the first N test scenes")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


BASELINE_AGENTS = ("replay", "idm")
"""The agents `run` drives, in order."""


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


def rollout_summary(resolved, seed: int, limit: int | None = None, progress: bool = False) -> str:
    """One line per baseline agent on the test split (logged traffic), as `rollout` prints it."""
    from catbench.bench.rollout import rollout
    from catbench.cli.cmd_rollout import format_summary

    if not resolved.bank.ids("test"):
        return "rollouts: the bank has no test scenes"
    lines = [f"rollouts (test split, logged traffic, seed {seed}):"]
    for name in BASELINE_AGENTS:
        result = rollout(name, resolved.bank, "test", seed=seed, limit=limit, progress=progress)
        lines.append("  " + format_summary(name, result.summary))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.limit is not None and args.limit < 1:
        raise ScenarioError(f"--limit must be >= 1, got {args.limit}")
    resolved = resolve_bank(args.bank)
    print(bank_summary(resolved), flush=True)
    print(rollout_summary(resolved, args.seed, args.limit, progress=not args.quiet and sys.stderr.isatty()))
    return 0
