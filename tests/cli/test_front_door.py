"""The command line's front door on a clean clone: bad --out and --seed values are usage errors before any work,
Ctrl-C is one line, `run` takes --split and says when its bank is the synthetic one, printed tables fit 120 columns,
and help / version do not import MuJoCo or torch."""

from __future__ import annotations

import subprocess
import sys

import pytest

from catbench.cli import build_parser, main
from catbench.cli.common import OUTPUT_WIDTH, fit_width

OUT_COMMANDS = {
    "rollout": ["rollout", "--out", "{}/rows.csv"],
    "eval": ["eval", "--agent", "idm", "--out", "{}"],
    "run": ["run", "--out", "{}"],
    "scenarios import": ["scenarios", "import", "--src", ".", "--out", "{}"],
    "scenarios synth": ["scenarios", "synth", "--out", "{}"],
}


def _usage_error(args: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("command", OUT_COMMANDS)
@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_an_unwritable_out_is_a_usage_error_before_any_work(command, where, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    parent = str(blocker / "sub") if where == "under_a_file" else "/proc/no-such-process/out"
    err = _usage_error([a.format(parent) for a in OUT_COMMANDS[command]], capsys)
    assert "argument --out: cannot write" in err and parent in err
    assert "Traceback" not in err


def test_a_writable_out_is_left_as_it_was(tmp_path, capsys):
    from catbench.cli.common import out_file, out_folder

    assert out_folder(str(tmp_path / "new" / "bank")) == str(tmp_path / "new" / "bank")
    assert out_file(str(tmp_path / "rows" / "r.csv")) == str(tmp_path / "rows" / "r.csv")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["bank", "new", "rows"]  # no probe file is left


@pytest.mark.parametrize("seed", ["-1", str(2**32), "1.5"])
def test_a_bad_seed_is_a_usage_error_and_run_writes_nothing(seed, tmp_path, capsys):
    out = tmp_path / "run"
    err = _usage_error(["run", "--seed", seed, "--out", str(out)], capsys)
    assert "argument --seed:" in err and "Traceback" not in err
    assert not (out / "run.json").exists()


def test_the_largest_seed_is_accepted():
    args = build_parser(["run"]).parse_args(["run", "--seed", str(2**32 - 1)])
    assert args.seed == 2**32 - 1


def test_run_takes_split(capsys):
    assert build_parser(["run"]).parse_args(["run"]).split == "test"
    assert build_parser(["run"]).parse_args(["run", "--split", "train"]).split == "train"
    assert "argument --split: invalid choice" in _usage_error(["run", "--split", "nope"], capsys)


def test_ctrl_c_is_one_line_and_status_130(monkeypatch, capsys):
    import catbench.cli.cmd_scenarios as cmd

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cmd, "run_synth", interrupted)
    assert main(["scenarios", "synth", "--out", "unused"]) == 130
    assert capsys.readouterr().err == "interrupted; rerun the same command to resume\n"


def test_run_on_the_synthetic_bank_says_so_resumes_and_fits_120_columns(tmp_path, capsys):
    args = ["run", "--split", "train", "--limit", "1", "--agents", "replay", "--methods", "raw", "--quiet",
            "--out", str(tmp_path / "run")]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= OUTPUT_WIDTH
    words = " ".join(out.split())  # lines are wrapped
    assert "built-in synthetic bank" in words and "not comparable with the paper's numbers" in words
    assert "CATBENCH_SCENARIOS=" in words and "rollouts (train split" in words and "resuming" not in words
    assert main(args) == 0
    assert "resuming " + str(tmp_path / "run") + ": 1 of 1 results kept, 0 to run" in capsys.readouterr().out


def test_fit_width_splits_wide_tables_and_wraps_prose():
    header = "| Method | " + " | ".join(f"Column {i:02d} with a long name" for i in range(8)) + " |"
    rows = [header, "|---|" + "---|" * 8, "| Raw data | " + " | ".join(f"{i}.0 %" for i in range(8)) + " |"]
    text = "word " * 60 + "\n" + "\n".join(rows) + "\n"
    fitted = fit_width(text, 120)
    lines = fitted.splitlines()
    assert max(len(line) for line in lines) <= 120 and fitted.endswith("\n")
    tables = [line for line in lines if line.startswith("| Method")]
    assert len(tables) > 1  # split, each repeating the row names
    assert sum(line.count("Column") for line in tables) == 8
    assert sum(line.startswith("| Raw data") for line in lines) == len(tables)
    prose = lines[: next(i for i, line in enumerate(lines) if line.startswith("|"))]
    assert len(prose) > 1 and " ".join(" ".join(prose).split()) == ("word " * 60).strip()
    assert fit_width("short\n| a | b |\n") == "short\n| a | b |\n"


def test_lazy_top_level_help_is_the_full_parsers():
    assert build_parser(commands=[]).format_help() == build_parser().format_help()


HEAVY = ("mujoco", "torch", "gymnasium")

PROBE = """
import sys
from catbench.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print("imported:" + ",".join(m for m in {modules!r} if m in sys.modules))
"""


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["eval", "--help"]])
def test_help_and_version_do_not_import_mujoco_torch_or_gymnasium(argv):
    code = PROBE.format(argv=argv, modules=HEAVY)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "imported:"


def test_eval_help_shows_a_single_percent(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    out = capsys.readouterr().out
    assert "95 %" in out and "%%" not in out


def test_a_resumed_bench_generation_says_how_much_it_kept(synthetic_bank, tmp_path, capsys):
    args = ["bench", "generation", "--bank", str(synthetic_bank.path), "--agents", "replay", "--methods", "raw,rule",
            "--limit", "1", "--workers", "1", "--no-progress", "--out", str(tmp_path / "gen")]  # fmt: skip
    assert main(args) == 0
    assert "resuming" not in capsys.readouterr().err
    assert main(args) == 0
    assert f"resuming {tmp_path / 'gen'}: 2 of 2 results kept, 0 to run" in capsys.readouterr().err
