"""`python -m catbench`: one sub-command per `catbench/cli/cmd_*.py` module, each with `--help`.

A command module `cmd_<name>.py` exposes `register(subparsers)`, which adds the parser of the command `<name>` and
sets `func(args) -> int`. Modules are discovered by name so that stages add commands without editing a central list.
`main` imports only the module of the command it runs: the others are listed by name and by the `help=` of their
`add_parser` call, read from their source, so `--help`, `--version` and `<command> --help` do not import what
every command needs (MuJoCo, torch).
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import pkgutil
import sys
from collections.abc import Collection
from pathlib import Path

from catbench import __version__
from catbench.errors import CatbenchError


class Parser(argparse.ArgumentParser):
    """An argument parser that takes no abbreviations (sub-command parsers inherit the class): with them a mistyped
    or unknown option silently became another (`bench training --seed 0` read as `--seeds 0`)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)


COMMAND_PREFIX = "cmd_"

INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as shells report it."""


def command_modules() -> dict[str, str]:
    """Command name -> module name, in name order (`cmd_<name>` registers `<name>`)."""
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name.startswith(COMMAND_PREFIX))
    return {name.removeprefix(COMMAND_PREFIX): name for name in names}


def static_help(module: str) -> str | None:
    """The `help=` literal of the first `add_parser` call in the module's `register`, read without importing it."""
    spec = importlib.util.find_spec(f"{__name__}.{module}")
    assert spec is not None and spec.origin is not None
    tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    register = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "register")
    for statement in register.body:
        for node in ast.walk(statement):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_parser":
                value = next((k.value for k in node.keywords if k.arg == "help"), None)
                return ast.literal_eval(value) if value is not None else None
    return None


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with `commands`, only those commands' modules are imported and the others are listed by name and
    help alone (enough for top-level help and usage errors)."""
    parser = Parser(
        prog="python -m catbench",
        description="catbench: safety-critical driving benchmark (CAT, CoRL 2023) on MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=f"catbench {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in command_modules().items():
        if commands is None or name in commands:
            importlib.import_module(f"{__name__}.{module}").register(subparsers)
        else:
            subparsers.add_parser(name, help=static_help(module))
    return parser


def command_of(argv: list[str]) -> str | None:
    """The command word of a command line (top-level options take no values), None when there is none."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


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
        from catbench.sim.gl_backend import RenderBackendError, configure

        try:
            configure()
        except RenderBackendError as err:  # before any episode runs: what to install, no traceback
            print(f"error: {err}", file=sys.stderr)
            return 2
    args = build_parser(commands=[command_of(argv) or ""]).parse_args(argv)
    from catbench.scenario.default import ALLOW_PARTIAL

    ALLOW_PARTIAL.set(bool(getattr(args, "allow_partial", False)))
    from catbench.registry import PluginError

    try:
        return int(args.func(args) or 0)
    except (CatbenchError, PluginError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return INTERRUPTED
