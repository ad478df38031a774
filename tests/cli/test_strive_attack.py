"""`strive attack` judges plans with the benchmark's metric: the same successes as `bench generation` for the
replay agent."""

from __future__ import annotations

import json

from catbench.cli import main


def test_attack_success_is_the_benchmarks(synthetic_bank, tmp_path, capsys):
    bank = str(synthetic_bank.path)
    out = tmp_path / "attack.json"
    argv = ["strive", "attack", "--bank", bank, "--methods", "raw,rule", "--limit", "3", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    capsys.readouterr()
    rows = json.loads(out.read_text())["rows"]
    assert not any(r["attack_success"] for r in rows["raw"])  # the log never crashes the replayed ego
    bench = tmp_path / "bench"
    argv = ["bench", "generation", "--bank", bank, "--methods", "raw,rule", "--agents", "replay", "--limit", "3",
            "--out", str(bench), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads((bench / "summary.json").read_text())
    for method in ("raw", "rule"):
        # The rule-based plan does not depend on the rng: the two commands play the same plans.
        mine = sum(r["attack_success"] for r in rows[method]) / len(rows[method])
        assert mine == summary["methods"][method]["agents"]["replay"]["attack_success_rate"]
