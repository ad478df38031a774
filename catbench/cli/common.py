"""Arguments and output helpers shared by the commands."""

from __future__ import annotations

import argparse
import json
import sys


def add_seed(parser: argparse.ArgumentParser, default: int = 0) -> None:
    parser.add_argument("--seed", type=int, default=default, help=f"seed of every random choice (default {default})")


def add_bank(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bank",
        default=None,
        help="bank folder, or WOMD/ScenarioNet scenes to import (archive or folder); default: $CATBENCH_SCENARIOS, "
        "else the built-in synthetic bank",
    )


def print_json(record: object) -> None:
    json.dump(record, sys.stdout, indent=1, sort_keys=False)
    sys.stdout.write("\n")
