"""`python -m catbench run`: the main job on the default bank."""

from __future__ import annotations

import argparse

import numpy as np

from catbench.cli.common import add_bank, add_seed
from catbench.scenario.default import resolve_bank
from catbench.scenario.types import AgentType


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run the main job on the default bank and print its summary")
    add_bank(parser)
    add_seed(parser)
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


def run(args: argparse.Namespace) -> int:
    resolved = resolve_bank(args.bank)
    print(bank_summary(resolved))
    return 0
