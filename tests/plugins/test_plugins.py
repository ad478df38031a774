"""One file and one registration each: a new generator, agent and pipeline reach `run`, `bench generation`,
`bench training` and the leaderboard board without any other list naming them (docs/extending.md). They are
installed as a plug-in is: entry points in a `*.dist-info` folder on the path, which every process (spawned
workers, a fresh command) reads on its own."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from catbench.cli import main

PLUGINS = {"plugin_generator": "plugin_brake", "plugin_agent": "plugin_throttle", "plugin_pipeline": "plugin_rule"}
GROUPS = {"plugin_generator": "catbench.generators", "plugin_agent": "catbench.agents",
          "plugin_pipeline": "catbench.pipelines"}  # fmt: skip
HERE = Path(__file__).resolve().parent


def install(site: Path, points: dict[str, tuple[str, str]]) -> Path:
    """A distribution's metadata under `site` with `points` ({name: (group, module)}): what `pip install` of a
    plug-in package leaves for `importlib.metadata` to find."""
    info = site / "catbench_test_plugins-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: catbench-test-plugins\nVersion: 0.1\n")
    groups: dict[str, list[str]] = {}
    for name, (group, module) in points.items():
        groups.setdefault(group, []).append(f"{name} = {module}")
    (info / "entry_points.txt").write_text("".join(f"[{g}]\n" + "\n".join(lines) + "\n\n"
                                                   for g, lines in groups.items()))  # fmt: skip
    return site


def command(argv: list[str], *path: Path) -> subprocess.CompletedProcess:
    """`python -m catbench ARGV` in a fresh process with `path` (and this folder's plug-in modules) importable."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, [*path, HERE]))}
    return subprocess.run([sys.executable, "-m", "catbench", *argv], capture_output=True, text=True, env=env,
                          timeout=600)  # fmt: skip


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The three plug-ins installed through entry points."""
    points = {name: (GROUPS[module], module) for module, name in PLUGINS.items()}
    return install(tmp_path_factory.mktemp("site"), points)


@pytest.fixture(scope="module")
def plugins(site):
    """The plug-ins installed (on the path for this process and those it spawns) and imported here, as the
    registries' entry-point loading does (this process may have read the entry points before they existed);
    unregistered afterwards."""
    from catbench.adversary import unregister_generator
    from catbench.agents.registry import unregister_agent
    from catbench.train.pipelines import PIPELINES

    sys.path.insert(0, str(site))
    for module in PLUGINS:
        importlib.import_module(module)
    yield PLUGINS
    unregister_generator("plugin_brake")
    unregister_agent("plugin_throttle")
    PIPELINES.unregister("plugin_rule")
    for module in PLUGINS:
        sys.modules.pop(module)
    sys.path.remove(str(site))


def test_the_plugins_reach_run_generation_training_and_the_board(plugins, synthetic_bank, tmp_path, capsys):
    bank = str(synthetic_bank.path)
    gen, sweep, evaluated, root = (tmp_path / name for name in ("gen", "sweep", "eval", "board"))
    assert main(["run", "--bank", bank, "--agents", "replay,plugin_throttle", "--methods", "raw,plugin_brake",
                 "--limit", "1", "--out", str(tmp_path / "run"), "--quiet"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "Braking opponent (plug-in)" in printed and "Throttle (plug-in)" in printed

    assert main(["bench", "generation", "--bank", bank, "--agents", "replay,plugin_throttle", "--methods",
                 "raw,plugin_brake", "--out", str(gen), "--no-progress"]) == 0  # fmt: skip
    summary = json.loads((gen / "summary.json").read_text())
    assert summary["methods"]["plugin_brake"]["label"] == "Braking opponent (plug-in)"
    assert set(summary["methods"]["plugin_brake"]["agents"]) == {"replay", "plugin_throttle"}
    assert "Throttle (plug-in)" in (gen / "table.md").read_text()

    assert main(["bench", "training", "--bank", bank, "--pipelines", "plugin_rule", "--seeds", "0", "--steps", "60",
                 "--eval-every", "60", "--workers", "1", "--out", str(sweep)]) == 0  # fmt: skip
    assert "Rule every episode (plug-in)" in (sweep / "table.md").read_text()

    # The board's generator columns are the reference agents; a new agent enters it on the policy track (`eval`).
    assert main(["eval", "--agent", "plugin_throttle", "--bank", bank, "--out", str(evaluated), "--quiet"]) == 0
    # The board takes whole splits: every run above covers every test scene.
    for results, name in ((gen, "plug-{method}"), (evaluated, "plug-throttle")):
        assert main(["leaderboard", "submit", "--results", str(results), "--name", name, "--root", str(root),
                     "--bank", bank]) == 0  # fmt: skip
    # The sweep's entry names its policy files, which lie outside the repository: `submit` refuses to write an
    # entry nobody could re-run (export the actor into the repository first, `leaderboard export-actor`).
    argv = ["leaderboard", "submit", "--results", str(sweep), "--name", "plug-{pipeline}", "--root", str(root),
            "--bank", bank]  # fmt: skip
    assert main(argv) == 2 and "policy_files.0.path" in capsys.readouterr().err
    assert "Rule every episode (plug-in)" in (sweep / "table.md").read_text()
    assert main(["leaderboard", "render", "--root", str(root), "--bank", bank]) == 0
    board = (root / "README.md").read_text()
    assert all(f"plug-{name}" in board for name in ("plugin_brake", "throttle"))


def test_a_plugin_generator_runs_on_two_workers_as_on_one(plugins, synthetic_bank, tmp_path):
    """Spawned workers import the installed plug-ins themselves: the same episodes as in this process."""
    from catbench.bench import load_episodes

    tables = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        assert main(["bench", "generation", "--bank", str(synthetic_bank.path), "--agents", "replay,plugin_throttle",
                     "--methods", "plugin_brake", "--limit", "3", "--workers", workers, "--out", str(out),
                     "--no-progress"]) == 0  # fmt: skip
        table = load_episodes(out).drop(columns=["gen_time_s", "gen_cpu_s"], errors="ignore")
        tables.append(table.sort_values(["scene_index", "agent", "round"]).reset_index(drop=True))
    assert len(tables[0]) == 6 and set(tables[0]["method"]) == {"plugin_brake"}
    assert tables[0].equals(tables[1])


def test_a_part_registered_by_hand_is_refused_by_workers_in_one_line(synthetic_bank, tmp_path, capsys):
    from catbench.adversary import register_generator, unregister_generator
    from catbench.adversary.registry import RawGenerator

    register_generator("by_hand", RawGenerator, options={"name": "by_hand"})
    try:
        code = main(["bench", "generation", "--bank", str(synthetic_bank.path), "--agents", "replay", "--methods",
                     "by_hand", "--limit", "2", "--workers", "2", "--out", str(tmp_path / "out"), "--no-progress"])
    finally:
        unregister_generator("by_hand")
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and lines[0].startswith("output: ") and len(lines) == 2, lines  # the output folder, the error
    assert lines[1].startswith("error: method 'by_hand' not registered in a worker process")
    assert lines[1].endswith("or run with --workers 1")


def test_verify_of_a_plugin_entry_needs_the_plugin_installed(plugins, site, synthetic_bank, tmp_path):
    gen, root = tmp_path / "gen", tmp_path / "board"
    bank = str(synthetic_bank.path)
    assert main(["bench", "generation", "--bank", bank, "--agents", "replay,idm", "--methods", "plugin_brake",
                 "--out", str(gen), "--no-progress"]) == 0  # fmt: skip
    assert main(["leaderboard", "submit", "--results", str(gen), "--name", "plug-brake", "--out", str(root),
                 "--bank", bank]) == 0  # fmt: skip
    entry = str(root / "plug-brake.json")
    missing = command(["leaderboard", "verify", entry, "--bank", bank])
    assert missing.returncode == 2 and missing.stdout == "", missing.stderr
    line = missing.stderr.strip()
    assert "\n" not in line and line.startswith(f"error: {entry} is not valid")
    assert "$.method.parameters.generator: \"plugin_brake\" is not a registered generator" in line
    installed = command(["leaderboard", "verify", entry, "--bank", bank, "--limit", "2"], site)
    assert installed.returncode == 0, installed.stderr
    assert installed.stdout.splitlines()[0].endswith("4 of 4 episodes identical (100.0 %; needed 99 %), re-run in "
                                                     + installed.stdout.split("re-run in ")[1].splitlines()[0])


def test_a_plugin_that_fails_to_import_is_one_line(tmp_path):
    site = install(tmp_path / "site", {"broken": ("catbench.generators", "no_such_plugin_module")})
    entry = next((Path(__file__).parents[2] / "leaderboard" / "submissions" / "generator").glob("synthetic-raw.json"))
    done = command(["leaderboard", "validate", str(entry)], site)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == ("error: generator plug-in 'broken' (entry point 'no_such_plugin_module' in group "
                                   "'catbench.generators') cannot be loaded: ModuleNotFoundError: No module named "
                                   "'no_such_plugin_module'")  # fmt: skip
