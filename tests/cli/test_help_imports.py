"""`--help` stays quick: no command's or bench target's help imports torch or MuJoCo (the time is measured by
`python -m catbench bench cli-help`, not here), and the lazily listed bench targets are the full parsers."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys

import pytest

from catbench.cli import build_parser, main, static_help
from catbench.cli.bench_cli_help import help_command_lines
from catbench.cli.cmd_bench import target_modules

HEAVY = ("torch", "mujoco")

PROBE = """
import sys
from catbench.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print("imported:" + ",".join(m for m in {modules!r} if m in sys.modules))
"""


@pytest.mark.parametrize("argv", list(help_command_lines()),
                         ids=" ".join)  # fmt: skip
def test_help_imports_neither_torch_nor_mujoco(argv):
    done = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, modules=HEAVY)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "imported:"


def test_every_bench_target_module_registers_its_listed_name_and_help():
    for target, module in target_modules().items():
        subparsers = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"catbench.cli.{module}").register(subparsers)
        assert list(subparsers.choices) == [target]
        assert [a.help for a in subparsers._choices_actions] == [static_help(module)]


def test_a_lazily_loaded_target_parses_its_own_arguments(capsys):
    args = build_parser(["bench"]).parse_args(["bench", "sim", "--steps", "3", "--limit", "2"])
    assert (args.target, args.steps, args.limit) == ("sim", 3, 2)
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "sim", "--no-such-option"])
    assert exit_.value.code == 2 and "unrecognized arguments: --no-such-option" in capsys.readouterr().err


def test_bench_help_lists_every_target(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    out = capsys.readouterr().out
    assert all(target in out for target in target_modules())


def test_the_leaderboard_root_default_is_the_boards():
    from catbench.cli.cmd_leaderboard import DEFAULT_ROOT
    from catbench.leaderboard.board import default_root

    assert DEFAULT_ROOT == default_root()


def test_the_generation_package_exports_what_it_lists():
    import catbench.bench.generation as generation

    assert all(getattr(generation, name) is not None for name in generation.__all__)
    with pytest.raises(AttributeError):
        generation.no_such_name  # noqa: B018


def test_bench_cli_help_reports_each_line_beside_the_reference(monkeypatch, capsys):
    import json

    import catbench.cli.bench_cli_help as bench_cli_help

    monkeypatch.setattr(bench_cli_help, "help_command_lines", lambda: [["--help"], ["bench", "--help"]])
    assert main(["bench", "cli-help", "--repeats", "1", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert set(record["help_s"]) == set(record["help_cpu_s"]) == {"--help", "bench --help"}
    assert record["reference_python_c_pass_s"] > 0 and all(v > 0 for v in record["help_cpu_s"].values())
    assert record["budget_s"] == 0.5 and record["repeats"] == 1 and record["cores"] >= 1
