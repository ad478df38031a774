"""`python -m catbench bench TARGET`: speed and quality benchmarks that print figures (never timed unit tests).

Each target lives in a `catbench/cli/bench_<target>.py` module exposing `register(subparsers)`.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil

import catbench.cli as cli_package


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: print measured figures beside a reference workload")
    targets = parser.add_subparsers(dest="target", required=True, metavar="TARGET")
    for module in sorted(m.name for m in pkgutil.iter_modules(cli_package.__path__) if m.name.startswith("bench_")):
        importlib.import_module(f"catbench.cli.{module}").register(targets)
