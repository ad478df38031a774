"""The arguments every command shares (bank, split, seed, limit, workers, out), checked in one place.

Each is checked while the command line is parsed, so a bad value is a usage error as argparse reports it: exit
status 2 and a message naming the argument (`argument --limit: must be a positive integer, got -1`), before
any bank is opened or any work starts. Errors found later (a corrupt bank file, an unknown scenario id) are
`CatbenchError`s, which `catbench.cli.main` also turns into exit status 2 with the message.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import textwrap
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


SEED_LIMIT = 2**32
"""Seeds are numpy `SeedSequence` entropy and `RandomState` seeds: non-negative and below 2**32."""


def seed_value(text: str) -> int:
    """A seed in [0, 2**32): numpy refuses others only once the work has started (a traceback, a half-written run)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if not 0 <= value < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer below 2**32, got {value}")
    return value


def check_writable(path: Path, folder: bool) -> None:
    """Raise `OSError` unless `path` (a folder when `folder`, else a file) can be created and written: its parents
    are created and a temporary file is written and removed where the output will go."""
    ancestor = next(p for p in (path, *path.parents) if p.exists())
    if not ancestor.is_dir() and ancestor != path:
        raise NotADirectoryError(f"{ancestor} is a file, not a folder")
    if path.is_dir() and not folder:
        raise IsADirectoryError(f"{path} is a folder")
    if path.exists() and not path.is_dir() and folder:
        raise NotADirectoryError(f"{path} is a file, not a folder")
    where = path if folder else path.parent
    where.mkdir(parents=True, exist_ok=True)
    try:
        handle, name = tempfile.mkstemp(dir=where, prefix=".catbench-write-check-")
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(where)) from None
    os.close(handle)
    os.unlink(name)


def _writable(text: str, folder: bool) -> str:
    try:
        check_writable(Path(text).expanduser(), folder)
    except OSError as err:
        reason = err.strerror if err.strerror else str(err)
        where = f" ({err.filename})" if err.filename else ""
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {reason}{where}") from None
    return text


def out_folder(text: str) -> str:
    """An output folder that can be created and written, checked before any work (not after it, as a traceback)."""
    return _writable(text, folder=True)


def out_file(text: str) -> str:
    """An output file whose folder can be created and written, checked before any work."""
    return _writable(text, folder=False)


def add_seed(parser: argparse.ArgumentParser, default: int = 0) -> None:
    parser.add_argument(
        "--seed", type=seed_value, default=default, help=f"seed of every random choice (default {default})"
    )


def add_bank(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bank",
        type=bank_source,
        default=None,
        help="bank folder, or WOMD/ScenarioNet scenes to import (archive or folder); default: $CATBENCH_SCENARIOS, "
        "else the built-in synthetic bank",
    )
    parser.add_argument(
        "--allow-partial",
        action="store_true",
        help="use scenes from an archive that ends early, or an incomplete CAT 500 set, with a warning (default: "
        "an error)",
    )


def add_split(parser: argparse.ArgumentParser, default: str = "test") -> None:
    parser.add_argument("--split", choices=SPLITS, default=default, help=f"bank split (default {default})")


def add_limit(parser: argparse.ArgumentParser, what: str = "scenes of the split") -> None:
    parser.add_argument("--limit", type=positive_int, default=None, metavar="N", help=f"only the first N {what}")


def add_workers(parser: argparse.ArgumentParser, default: int | None, what: str = "processes") -> None:
    shown = "" if default is None else f" (default {default})"
    parser.add_argument("--workers", type=positive_int, default=default, metavar="W", help=f"{what}{shown}")


def add_executor(parser: argparse.ArgumentParser) -> None:
    """`--executor local|ray` and `--address ADDR` (`catbench.scenario.executor`)."""
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="where the per-scene work runs: local processes, or Ray (a local instance of --workers "
                        "CPUs, or the cluster at --address; pip install 'catbench[ray]'; default local)")  # fmt: skip
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="the Ray cluster to use with --executor ray, e.g. ray://head:10001 (default $RAY_ADDRESS, "
                        "else a local instance)")  # fmt: skip


def add_scene_work(parser: argparse.ArgumentParser, workers: int | None, workers_help: str) -> None:
    """The options every command that runs per-scene work on a bank split shares: --bank, --split, --seed,
    --limit, --workers, --executor and --address (docs/architecture.md's shared-options table)."""
    add_bank(parser)
    add_split(parser)
    add_seed(parser)
    add_limit(parser)
    add_workers(parser, workers, workers_help)
    add_executor(parser)


def executor_from(args: argparse.Namespace, workers: int | None = None):
    """The `Executor` of parsed `add_executor` (and `--workers`) arguments; Ray's absence is a one-line error."""
    from catbench.scenario.executor import Executor, require_ray

    executor = Executor(args.executor, workers or getattr(args, "workers", None) or 1, args.address).validate()
    if executor.kind == "ray":
        require_ray()
    return executor


OUTPUT_WIDTH = 120
"""Columns that printed reports fit (`fit_width`)."""


def _table_row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _split_table(rows: list[str], width: int) -> list[str]:
    """A markdown table as tables of at most `width` columns, each repeating the first column (the row names)."""
    if max(len(row) for row in rows) <= width:
        return rows
    cells = [[cell.strip() for cell in row.strip().strip("|").split("|")] for row in rows]
    n_columns = max(len(row) for row in cells)
    cells = [row + [""] * (n_columns - len(row)) for row in cells]
    cost = [max(len(row[c]) for row in cells) + 3 for c in range(n_columns)]  # the cell and its "| " and " "
    groups: list[list[int]] = []
    for column in range(1, n_columns):
        if groups and 1 + cost[0] + sum(cost[c] for c in groups[-1]) + cost[column] <= width:
            groups[-1].append(column)
        else:
            groups.append([column])
    tables: list[str] = []
    for group in groups:
        tables += ([""] if tables else []) + [_table_row([row[0]] + [row[c] for c in group]) for row in cells]
    return tables


def fit_width(text: str, width: int = OUTPUT_WIDTH) -> str:
    """`text` with no line over `width` columns where it can be helped: a markdown table too wide is split into
    narrower tables that repeat its first column, and a long line of prose is wrapped (continuations indented)."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        if lines[i].startswith("|"):
            end = i
            while end < len(lines) and lines[end].startswith("|"):
                end += 1
            out += _split_table(lines[i:end], width)
            i = end
            continue
        line = lines[i]
        indent = line[: len(line) - len(line.lstrip())]
        wrapped = textwrap.wrap(line.strip(), width, initial_indent=indent, subsequent_indent=indent + "  ",
                                break_long_words=False, break_on_hyphens=False)  # fmt: skip
        out += wrapped if len(line) > width else [line]
        i += 1
    return "\n".join(out)


def print_json(record: object) -> None:
    json.dump(record, sys.stdout, indent=1, sort_keys=False)
    sys.stdout.write("\n")


def resolve_split_bank(bank: str | None, split: str, quiet: bool = True):
    """The resolved bank (`catbench.scenario.default.resolve_bank`) after checking that `split` has scenarios: the
    one message every command gives for an empty split."""
    from catbench.errors import CatbenchError
    from catbench.scenario.default import resolve_bank

    resolved = resolve_bank(bank, quiet=quiet)
    if not resolved.bank.ids(split):
        raise CatbenchError(f"{resolved.bank.path}: no scenarios in split {split!r}")
    return resolved
