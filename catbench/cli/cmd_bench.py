"""`python -m catbench bench TARGET`: speed and quality benchmarks that print figures (never timed unit tests).

Each target lives in a `catbench/cli/bench_<target>.py` module exposing `register(subparsers)`. Only the module of
the target named on the command line is imported (when argparse reaches its word); the others are listed by the
`help=` of their `add_parser` call, read from their source, so `bench --help` and `bench TARGET --help` do not
import what every target needs (MuJoCo, torch, SciPy).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil

import catbench.cli as cli_package

TARGET_PREFIX = "bench_"


def target_modules() -> dict[str, str]:
    """Target name -> module name (`bench_train_speed` registers `train-speed`), in name order."""
    names = sorted(m.name for m in pkgutil.iter_modules(cli_package.__path__) if m.name.startswith(TARGET_PREFIX))
    return {name.removeprefix(TARGET_PREFIX).replace("_", "-"): name for name in names}


class LazyTargets(argparse._SubParsersAction):
    """Sub-parsers whose targets are placeholders until one is parsed: its module then replaces its placeholder by
    the full parser (`register`) and argparse parses the rest of the command line with that one."""

    modules: dict[str, str]
    """Targets still placeholders -> their modules."""

    def load(self, name: str) -> argparse.ArgumentParser:
        """The target's full parser, registered by its module in place of its placeholder."""
        module = self.modules.pop(name, None)
        if module is not None:
            del self._name_parser_map[name]
            self._choices_actions = [a for a in self._choices_actions if a.dest != name]
            importlib.import_module(f"{cli_package.__name__}.{module}").register(self)
        return self._name_parser_map[name]

    def load_all(self) -> None:
        """Every target's full parser (what a walk over all the options needs)."""
        for name in list(self.modules):
            self.load(name)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if values[0] in self.modules:
            self.load(values[0])
        super().__call__(parser, namespace, values, option_string)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: print measured figures beside a reference workload")
    targets = parser.add_subparsers(dest="target", required=True, metavar="TARGET", action=LazyTargets)
    targets.modules = target_modules()
    for name, module in targets.modules.items():
        targets.add_parser(name, help=cli_package.static_help(module))
