"""`python -m catbench`: one sub-command per `catbench/cli/cmd_*.py` module, each with `--help`.

A command module exposes `register(subparsers)`, which adds its parser and sets `func(args) -> int`.
Modules are discovered by name so that stages add commands without editing a central list.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from catbench import __version__
from catbench.scenario.types import ScenarioError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m catbench",
        description="catbench: safety-critical driving benchmark (CAT, CoRL 2023) on MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=f"catbench {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    package = importlib.import_module(__name__)
    for module in sorted(m.name for m in pkgutil.iter_modules(package.__path__) if m.name.startswith("cmd_")):
        importlib.import_module(f"{__name__}.{module}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
