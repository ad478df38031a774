"""docs/architecture.md's table of which command takes which shared argument is the parsers' own (README points
at it): `bench training --limit 5` was an unrecognised argument where the docs promised it everywhere."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from catbench.cli import build_parser
from catbench.cli.cmd_bench import LazyTargets

SHARED = ("--bank", "--split", "--seed", "--limit", "--workers", "--out")
DOC = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"


def _leaves(parser: argparse.ArgumentParser, words: tuple[str, ...] = ()):
    """(command words, the leaf parser) for every runnable command, bench targets loaded from their modules."""
    subs = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    if subs is None:
        yield words, parser
        return
    if isinstance(subs, LazyTargets):
        subs.load_all()
    for name, sub in subs.choices.items():
        yield from _leaves(sub, (*words, name))


def parser_table() -> dict[str, set[str]]:
    return {" ".join(words): {o for a in leaf._actions for o in a.option_strings} & set(SHARED)
            for words, leaf in _leaves(build_parser())}  # fmt: skip


def doc_table() -> dict[str, set[str]]:
    rows = re.findall(r"^\| `([a-z -]+)` \|(.*)\|$", DOC.read_text(), re.M)
    return {cmd: {opt for opt, cell in zip(SHARED, cells.split("|"), strict=True) if cell.strip() == "✓"}
            for cmd, cells in rows}  # fmt: skip


def test_the_docs_table_of_shared_arguments_is_the_parsers():
    assert doc_table() == parser_table()
