"""The longer runs' pre-registered reading (README): closed-loop − replay early, late, and its growth, on rows with
hand-worked values."""

from __future__ import annotations

import pandas as pd
import pytest

import catbench.bench.table2.analysis as table2


def _rows(crash_by_step: dict[int, list[int]]) -> pd.DataFrame:
    """Rows of scenes a, b in both settings; `crash_by_step[step]` holds the crash of scene a and b."""
    out = []
    for step, crashes in crash_by_step.items():
        for scene, crash in zip("ab", crashes, strict=True):
            for setting in ("log_replay", "safety_critical"):
                out.append({"scenario_id": scene, "setting": setting, "crash": crash, "step": step})
    return pd.DataFrame(out)


def test_growth_is_late_minus_early_per_seed_and_scene(monkeypatch, tmp_path):
    steps = [100_000, 125_000, 150_000, 450_000, 475_000, 500_000]
    runs = [{"pipeline": p, "seed": s, "evals": [{"step": t} for t in steps]}
            for p in ("replay", "closed_loop") for s in (0, 1)]  # fmt: skip
    # replay crashes on scene a at every evaluation; closed-loop on a early only at 100k (1 of 3), never late.
    crash = {("replay", 0): [1, 0], ("replay", 1): [1, 0]}
    closed_early = {100_000: [1, 0], 125_000: [0, 0], 150_000: [0, 0]}

    def fake_rows(run_dir, picked, final_step):
        pipeline, seed = run_dir.name.rsplit("-s", 1)
        if pipeline == "replay":
            return _rows({t: crash[pipeline, int(seed)] for t in picked}), len(picked)
        return _rows({t: closed_early.get(t, [0, 0]) for t in picked}), len(picked)

    monkeypatch.setattr(table2, "run_rows", fake_rows)
    growth = table2.gap_growth(runs, tmp_path, last_evals=3, final_step=500_000)
    for setting in ("log_replay", "safety_critical"):
        g = growth[setting]
        # Early: scene a is 1/3 - 1 = -2/3, scene b 0 -> mean -1/3; late: scene a -1, b 0 -> mean -1/2.
        assert g["early"]["difference"] == pytest.approx(-1 / 3)
        assert g["late"]["difference"] == pytest.approx(-0.5)
        assert g["growth"]["difference"] == pytest.approx(-1 / 6)
        assert g["growth"]["n_pairs"] == 4 and g["growth"]["n_seeds"] == 2
    assert growth["seeds"] == [0, 1] and growth["early_end"] == 150_000
    lines = table2.growth_markdown(growth)
    assert lines[-2].startswith("| log replay | -33.3 [") and "-16.7 [" in lines[-2]
