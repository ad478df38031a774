"""The committed Table-2 records recompute: every evaluation's summary from its episode rows, and every figure of
`summary.json` from the runs' records (issue 18: every figure can be recomputed from committed per-episode rows)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from catbench.bench.episodes import load_episodes
from catbench.bench.evaluate import eval_summary as summarize
from catbench.bench.generation import nan_to_none
from catbench.bench.table2.analysis import eval_episodes_path
from catbench.bench.table2.config import LAST_EVALS, METRICS

RESULTS = Path(__file__).resolve().parents[2] / "leaderboard" / "results"
TABLES = [RESULTS / t for t in ("table2", "table2_long", "table2_release", "table2_v2")
          if (RESULTS / t / "summary.json").is_file()]  # fmt: skip
RUNS = sorted(run for table in TABLES for run in (table / "runs").iterdir() if (run / "done.json").is_file())


def _common(recomputed, committed, where: str) -> None:
    """Every figure the committed summary holds equals the recomputed one (newer summaries hold more)."""
    if isinstance(committed, dict):
        for key, value in committed.items():
            _common(recomputed[key], value, f"{where}.{key}")
    elif isinstance(committed, list):
        for i, value in enumerate(committed):
            _common(recomputed[i], value, f"{where}.{i}")
    elif committed is None:
        assert recomputed is None or not math.isfinite(recomputed), where
    else:
        assert recomputed == pytest.approx(committed, rel=1e-5, abs=1e-9), where


def _recomputed(path: Path):
    return json.loads(json.dumps(nan_to_none(summarize(load_episodes(path).to_dict("records")))))


@pytest.mark.parametrize("run", RUNS, ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_each_evaluation_recomputes_from_its_episode_rows(run):
    done = json.loads((run / "done.json").read_text())
    by_step = {e["step"]: e["summary"] for e in done["evals"]}
    final = max(by_step)
    _common(_recomputed(run / "eval" / "episodes.csv"), by_step[final], f"{run.name}/eval")
    kept = [step for step in by_step if eval_episodes_path(run, step).is_file()]
    for step in kept:
        _common(_recomputed(eval_episodes_path(run, step)), by_step[step], f"{run.name}/step {step}")
    # Runs recorded before 2026-12-18 kept only their final evaluation's rows; every later one keeps them all.
    assert len(kept) in (0, len(by_step))


@pytest.mark.parametrize("table", TABLES, ids=lambda p: p.name)
def test_summary_figures_recompute_from_the_run_records(table):
    summary = json.loads((table / "summary.json").read_text())
    for name, pipeline in summary["pipelines"].items():
        for seed in pipeline["seeds"]:
            done = json.loads((table / "runs" / f"{name}-s{seed}" / "done.json").read_text())
            last = sorted(done["evals"], key=lambda e: e["step"])[-summary["eval"].get("last_evals", LAST_EVALS):]
            for setting, figures in pipeline["settings"].items():
                for metric in METRICS:
                    mean = sum(e["summary"][setting][metric]["value"] for e in last) / len(last)
                    assert figures[metric]["per_seed"][str(seed)] == pytest.approx(mean), (name, seed, metric)
        for figures in pipeline["settings"].values():
            for metric in METRICS:
                values = list(figures[metric]["per_seed"].values())
                assert figures[metric]["mean"] == pytest.approx(sum(values) / len(values))
                if len(values) > 1:  # the sample std, ddof 1
                    m = sum(values) / len(values)
                    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1))
                    assert figures[metric]["std"] == pytest.approx(sd) and figures[metric]["ddof"] == 1


VERSUS = [t for t in TABLES if json.loads((t / "summary.json").read_text()).get("versus_baseline", {}).get("holm")]


def _final_crash(table: Path, pipeline: str, seed: int, setting: str) -> dict[str, float]:
    rows = load_episodes(table / "runs" / f"{pipeline}-s{seed}" / "eval" / "episodes.csv")
    mine = rows[rows["setting"] == setting]
    return mine.groupby("scenario_id")["crash"].mean().to_dict()


@pytest.mark.parametrize("table", VERSUS, ids=lambda p: p.name)
def test_versus_baseline_gap_recomputes_from_both_sweeps_final_episodes(table):
    """The gap is the mean over (seed, scene) of (closed − replay) here minus there, on both final evaluations."""
    versus = json.loads((table / "summary.json").read_text())["versus_baseline"]
    base = RESULTS / Path(versus["path"]).name
    for setting in ("log_replay", "safety_critical"):
        gaps = []
        for seed in versus["seeds"]:
            here = [_final_crash(table, p, seed, setting) for p in ("closed_loop", "replay")]
            there = [_final_crash(base, p, seed, setting) for p in ("closed_loop", "replay")]
            scenes = set(here[0]) & set(here[1]) & set(there[0]) & set(there[1])
            gaps += [here[0][s] - here[1][s] - (there[0][s] - there[1][s]) for s in scenes]
        assert versus[setting]["gap"]["difference"] == pytest.approx(sum(gaps) / len(gaps)), setting
        assert versus[setting]["gap"]["n_pairs"] == len(gaps)


V2 = RESULTS / "table2_v2"
V2_PLAN = {f"{p}-s{s}" for p in ("replay", "closed_loop") for s in range(12)} | {
    f"{p}-s{s}" for p in ("rule", "open_loop") for s in range(6)
}
V2_LAST = (130_000, 135_000, 140_000, 145_000, 150_000)


@pytest.mark.skipif(not (V2 / "summary.json").is_file(), reason="no v2 run finished yet")
def test_v2_runs_come_from_one_commit_with_their_rows_and_policies():
    """Issue 28's contract for every finished v2 run: one git sha for all, 5 evaluations in 130k-150k each with its
    rows, the actor-only policy and actor.json, and no episode both a success and a crash."""
    summary = json.loads((V2 / "summary.json").read_text())
    runs = {p.name: p for p in (V2 / "runs").iterdir() if (p / "done.json").is_file()}
    assert set(runs) <= V2_PLAN and set(summary["missing_runs"]) == V2_PLAN - set(runs)  # a partial sweep's
    assert {f"{p}-s{s}" for p, seeds in summary["design"].items() for s in seeds} == V2_PLAN  # report: the others
    assert summary["run_git_shas"] == [json.loads((r / "done.json").read_text())["metadata"]["git_sha"]
                                       for r in list(runs.values())[:1]]  # fmt: skip
    shas = set()
    for name, run in runs.items():
        done = json.loads((run / "done.json").read_text())
        shas.add(done["metadata"]["git_sha"])
        steps = sorted(e["step"] for e in done["evals"])
        assert tuple(steps[-5:]) == V2_LAST and len(steps) == 20, name
        assert all(eval_episodes_path(run, step).is_file() for step in steps), name
        actor = json.loads((run / "actor.json").read_text())
        assert (run / "actor.zip").is_file() and actor["source_sha256"] == json.loads(
            (run / "eval" / "summary.json").read_text())["policy_sha256"], name  # fmt: skip
        for step in steps:
            rows = load_episodes(eval_episodes_path(run, step))
            assert not (rows["is_success"].astype(bool) & rows["crash"].astype(bool)).any(), (name, step)
            assert json.loads((run / "eval" / "summary.json").read_text())["kernels"] == "pinned-v1"
    assert len(shas) == 1, shas


def _v2_scene_means(pipeline: str, seed: int, setting: str) -> dict[str, float]:
    """{scene: the run's crash indicator averaged over its last 5 evaluations}."""
    per_scene: dict[str, list[float]] = {}
    for step in V2_LAST:
        rows = load_episodes(eval_episodes_path(V2 / "runs" / f"{pipeline}-s{seed}", step))
        rows = rows[rows["setting"] == setting]
        for scene, crash in zip(rows["scenario_id"], rows["crash"], strict=True):
            per_scene.setdefault(scene, []).append(float(crash))
    return {k: sum(v) / len(v) for k, v in per_scene.items()}


def _anova_components(d):
    """Two-way ANOVA without replication by its sums of squares: (seed, scene, residual) variance components."""
    a, b = d.shape
    grand = d.mean()
    ss_seed = b * ((d.mean(axis=1) - grand) ** 2).sum()
    ss_scene = a * ((d.mean(axis=0) - grand) ** 2).sum()
    ss_res = ((d - grand) ** 2).sum() - ss_seed - ss_scene
    ms_seed, ms_scene, ms_res = ss_seed / (a - 1), ss_scene / (b - 1), ss_res / ((a - 1) * (b - 1))
    return max(0.0, (ms_seed - ms_res) / b), max(0.0, (ms_scene - ms_res) / a), ms_res


@pytest.mark.skipif(not (V2 / "summary.json").is_file(), reason="no v2 run finished yet")
def test_v2_contrasts_recompute_from_the_rows_by_hand():
    """Every contrast A - B: the mean over (seed, scene) cells of each run's crash rate over its last 5 evaluations;
    its random-effects mean and variance components from a two-way ANOVA of the same cells; Holm within its family
    (README "Table 2 v2": primary closed-loop - replay, secondary the other three, both settings), and a difference
    only where the Holm-adjusted p is below 0.05."""
    summary = json.loads((V2 / "summary.json").read_text())
    families: dict[str, list[dict]] = {}
    for setting, by in summary["contrasts"].items():
        for name, entry in by.items():
            expected = "primary" if name == "closed_loop-replay" else "secondary"
            assert entry["family"] == expected and name == f"{entry['a']}-{entry['b']}"
            families.setdefault(expected, []).append(entry)
            means = {p: {s: _v2_scene_means(p, s, setting) for s in entry["seeds"]} for p in (entry["a"], entry["b"])}
            scenes = sorted(means[entry["a"]][entry["seeds"][0]])
            d = np.array([[means[entry["a"]][s][k] - means[entry["b"]][s][k] for k in scenes] for s in entry["seeds"]])
            got = entry["crash_rate"]
            assert got["difference"] == pytest.approx(d.mean()) and got["n_pairs"] == d.size
            assert got["random_effects"]["n_seeds"] == len(entry["seeds"])
            if len(entry["seeds"]) < 2:  # a partial sweep's first seed: no seed variance, no model
                assert got["random_effects"]["difference"] is None
                continue
            assert got["random_effects"]["difference"] == pytest.approx(d.mean())
            components = got["random_effects"]["components"]
            assert [components[k] for k in ("seed", "scene", "residual")] == pytest.approx(_anova_components(d))
    for entries in families.values():
        p = np.array([e["crash_rate"]["p_value"] for e in entries])
        order = np.argsort(p, kind="stable")
        adjusted = np.minimum(1, np.maximum.accumulate((len(p) - np.arange(len(p))) * p[order]))
        for e, holm in zip([entries[i] for i in order], adjusted, strict=True):
            assert e["crash_rate"]["p_holm"] == pytest.approx(holm)
            assert e["decision"] == ("difference" if holm < 0.05 else "not resolved")


def test_fallback_crashes_by_hand():
    """Four safety-critical fall-back crashes: two hit the opponent (one of them among two agents), one comes in the
    first second (frame 9; frame 10 is the second second); landed attacks, log replay and no crash are not counted."""
    import pandas as pd

    from catbench.bench.table2.analysis import fallback_crashes

    rows = pd.DataFrame({
        "setting": ["safety_critical"] * 6 + ["log_replay"],
        "attack_landed": [False, False, False, False, True, False, False],
        "crash": [1, 1, 1, 1, 1, 0, 1],
        "opponent": ["7", "12", "12", "3", "7", "7", "7"],
        "crashed_with": ["7", "5;12", "4", "30", "7", None, "7"],
        "first_crash_frame": [9, 10, 40, 0, 3, -1, 2],
    })  # fmt: skip
    got = fallback_crashes({0: rows, 1: rows.iloc[:1]})
    assert got["n"] == 5
    assert got["with_opponent"]["value"] == pytest.approx(3 / 5)  # "7" twice (seeds 0 and 1), "12" in "5;12"
    assert got["first_second"]["value"] == pytest.approx(3 / 5)  # frames 9 (twice) and 0
    assert got["with_opponent"]["ci95"][0] < 0.6 < got["with_opponent"]["ci95"][1]


@pytest.mark.skipif(not (V2 / "summary.json").is_file(), reason="no v2 run finished yet")
def test_v2_fallback_crashes_recompute_from_the_rows():
    """Each pipeline's fall-back crashes, pooled over its seeds' last 5 evaluations, counted row by row."""
    summary = json.loads((V2 / "summary.json").read_text())
    for pipeline, entry in summary["pipelines"].items():
        n = with_opponent = early = 0
        for seed in entry["seeds"]:
            for step in V2_LAST:
                rows = load_episodes(eval_episodes_path(V2 / "runs" / f"{pipeline}-s{seed}", step))
                for row in rows.to_dict("records"):
                    if row["setting"] == "safety_critical" and row["crash"] and not row["attack_landed"]:
                        n += 1
                        with_opponent += row["opponent"] in str(row["crashed_with"]).split(";")
                        early += 0 <= row["first_crash_frame"] < 10
        got = entry["attack"]["fallback_crashes"]
        assert got["n"] == n and n > 0, pipeline
        assert got["with_opponent"]["value"] == pytest.approx(with_opponent / n), pipeline
        assert got["first_second"]["value"] == pytest.approx(early / n), pipeline
