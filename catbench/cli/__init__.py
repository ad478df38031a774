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


class Parser(argparse.ArgumentParser):
    """An argument parser that takes no abbreviations (sub-command parsers inherit the class): with them a mistyped
    or unknown option silently became another (`bench training --seed 0` read as `--seeds 0`)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="python -m catbench",
        description="catbench: safety-critical driving benchmark (CAT, CoRL 2023) on MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=f"catbench {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    package = importlib.import_module(__name__)
    for module in sorted(m.name for m in pkgutil.iter_modules(package.__path__) if m.name.startswith("cmd_")):
        importlib.import_module(f"{__name__}.{module}").register(subparsers)
    return parser


def wants_rendering(argv: list[str]) -> bool:
    """Whether the command line renders videos (`render`, or `--videos N` with N > 0), help aside."""
    if any(a in ("-h", "--help") for a in argv):
        return False
    if argv[:1] == ["render"]:
        return True
    for i, arg in enumerate(argv):
        value = arg.partition("=")[2] if arg.startswith("--videos=") else None
        if arg == "--videos" and i + 1 < len(argv):
            value = argv[i + 1]
        if value is not None and value.strip() not in ("0", ""):
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if wants_rendering(argv):
        # MuJoCo reads MUJOCO_GL when it is imported, and building the parser imports it.
        from catbench.render.backend import RenderBackendError, configure

        try:
            configure()
        except RenderBackendError as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
