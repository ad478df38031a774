"""One file and one registration each: a new generator, agent and pipeline reach `run`, `bench generation`,
`bench training` and the leaderboard board without any other list naming them (docs/extending.md)."""

from __future__ import annotations

import importlib
import json
import sys

import pytest

from catbench.cli import main

PLUGINS = {"plugin_generator": "plugin_brake", "plugin_agent": "plugin_throttle", "plugin_pipeline": "plugin_rule"}


@pytest.fixture(scope="module")
def plugins():
    """The three plug-in modules imported (each registers itself), and unregistered afterwards."""
    from catbench.adversary import unregister_generator
    from catbench.agents.registry import unregister_agent
    from catbench.train.pipelines import PIPELINES

    for module in PLUGINS:
        importlib.import_module(module)
    yield PLUGINS
    unregister_generator("plugin_brake")
    unregister_agent("plugin_throttle")
    PIPELINES.unregister("plugin_rule")
    for module in PLUGINS:
        sys.modules.pop(module)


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
