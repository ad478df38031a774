"""The shared argument layer: every command refuses a bad --limit, an unknown --split and a missing --bank the
same way (exit 2, as argparse does, with a message naming the argument), before any work starts."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from catbench.cli import build_parser, main
from catbench.cli.cmd_bench import LazyTargets
from catbench.cli.common import positive_int


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    if isinstance(subs[0], LazyTargets):
        subs[0].load_all()
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


COMMANDS = {" ".join(path): parser for path, parser in _leaves(build_parser())}

WITHOUT = {
    "--limit": {"bench cli-help", "bench train-speed", "bench training", "calibrate", "leaderboard reverify",
                "leaderboard submit",
                "leaderboard validate", "leaderboard render", "leaderboard export-actor", "render", "scenarios import",
                "scenarios info", "scenarios synth", "train"},
    "--split": {"bench cli-help", "bench train-speed", "bench training", "leaderboard submit", "leaderboard validate",
                "leaderboard verify", "leaderboard reverify", "leaderboard render", "leaderboard cross",
                "leaderboard export-actor",
                "prior train", "render", "scenarios import", "scenarios info", "scenarios synth", "strive train",
                "train"},
    "--bank": {"bench cli-help", "leaderboard export-actor", "scenarios import", "scenarios synth"},
}  # fmt: skip
"""Commands without the argument (`scenarios import` takes --src; `leaderboard export-actor` reads a policy file
only)."""

BAD = {
    "--limit": (["--limit", "-1"], "argument --limit"),
    "--split": (["--split", "nope"], "argument --split: invalid choice"),
    "--bank": (["--bank", "/no/such/bank"], "argument --bank: no such bank or scene source"),
}


def test_every_command_is_classified():
    for option, without in WITHOUT.items():
        having = {name for name, parser in COMMANDS.items() if option in parser._option_string_actions}
        assert having | without == set(COMMANDS), f"{option}: unlisted commands {set(COMMANDS) - having - without}"
        assert not having & without, f"{option}: listed as without it but has it: {having & without}"


@pytest.mark.parametrize(
    ("command", "option"),
    [(name, option) for option in BAD for name in COMMANDS if name not in WITHOUT[option]],
)
def test_bad_values_exit_2_naming_the_argument(command, option, capsys):
    args, message = BAD[option]
    if command == "render":  # chooses its GL backend before MuJoCo is imported: a fresh process
        done = subprocess.run([sys.executable, "-m", "catbench", command, *args], capture_output=True, text=True)
        assert done.returncode == 2 and message in done.stderr
        return
    with pytest.raises(SystemExit) as exit_:
        main([*command.split(), *args])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_limit_zero_is_refused_not_an_empty_run(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "generation", "--limit", "0"])
    assert exit_.value.code == 2
    assert "argument --limit: must be a positive integer, got 0" in capsys.readouterr().err


def test_positive_int():
    assert positive_int("3") == 3
    for text in ("0", "-1", "x", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_int(text)


def test_unknown_method_is_a_usage_error(capsys):
    assert main(["bench", "generation", "--methods", "cat7", "--agents", "replay", "--limit", "1"]) == 2
    assert "unknown method(s) cat7" in capsys.readouterr().err
