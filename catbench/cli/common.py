"""The arguments every command shares (bank, split, seed, limit, workers, out), checked in one place.

Each is checked while the command line is parsed, so a bad value is a usage error as argparse reports it: exit
status 2 and a message naming the argument (`argument --limit: must be a positive integer, got -1`), before
any bank is opened or any work starts. Errors found later (a corrupt bank file, an unknown scenario id) are
`ScenarioError`s, which `catbench.cli.main` also turns into exit status 2 with the message.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from catbench.scenario.bank import SPLITS


def positive_int(text: str) -> int:
    """An integer >= 1 (`--limit`, `--workers`, counts): 0 and negatives are refused, never sliced with."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def bank_source(text: str) -> str:
    """A bank folder or a source of scenes that exists (what `catbench.scenario.default.resolve_bank` accepts)."""
    if not text or not Path(text).expanduser().exists():
        raise argparse.ArgumentTypeError(f"no such bank or scene source: {text!r}")
    return text


def add_seed(parser: argparse.ArgumentParser, default: int = 0) -> None:
    parser.add_argument("--seed", type=int, default=default, help=f"seed of every random choice (default {default})")


def add_bank(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bank",
        type=bank_source,
        default=None,
        help="bank folder, or WOMD/ScenarioNet scenes to import (archive or folder); default: $CATBENCH_SCENARIOS, "
        "else the built-in synthetic bank",
    )


def add_split(parser: argparse.ArgumentParser, default: str = "test") -> None:
    parser.add_argument("--split", choices=SPLITS, default=default, help=f"bank split (default {default})")


def add_limit(parser: argparse.ArgumentParser, what: str = "scenes of the split") -> None:
    parser.add_argument("--limit", type=positive_int, default=None, metavar="N", help=f"only the first N {what}")


def add_workers(parser: argparse.ArgumentParser, default: int | None, what: str = "processes") -> None:
    shown = "" if default is None else f" (default {default})"
    parser.add_argument("--workers", type=positive_int, default=default, metavar="W", help=f"{what}{shown}")


def print_json(record: object) -> None:
    json.dump(record, sys.stdout, indent=1, sort_keys=False)
    sys.stdout.write("\n")


def resolve_split_bank(bank: str | None, split: str, quiet: bool = True):
    """The resolved bank (`catbench.scenario.default.resolve_bank`) after checking that `split` has scenarios: the
    one message every command gives for an empty split."""
    from catbench.scenario.default import resolve_bank
    from catbench.scenario.types import ScenarioError

    resolved = resolve_bank(bank, quiet=quiet)
    if not resolved.bank.ids(split):
        raise ScenarioError(f"{resolved.bank.path}: no scenarios in split {split!r}")
    return resolved
