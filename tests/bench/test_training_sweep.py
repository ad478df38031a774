"""`bench training`: a tiny sweep gives the summary contract, resumes after an interruption, never redoes a
finished run, gets the same per-run results on Ray as on local processes, and refuses bad arguments."""

from __future__ import annotations

import json
import math
import shutil

import pytest

from catbench.bench.table2.config import SweepConfig
from catbench.bench.table2.sweep import run_sweep
from catbench.cli import main

TINY = dict(pipelines=("replay", "rule"), seeds=(0,), steps=120, eval_every=60, eval_limit=1, workers=1)
METRIC_KEYS = {"route_completion", "crash_rate", "out_of_road_rate", "success_rate"}


@pytest.fixture(scope="module")
def local_sweep(synthetic_bank, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    summary = run_sweep(synthetic_bank, SweepConfig(**TINY), out, {"test": True})
    return out, summary


def _flat(tree, prefix=""):
    """{"a.b.0": number} of a nested summary (None as NaN), for an approximate comparison of every figure."""
    if isinstance(tree, dict):
        return {k: v for key, sub in tree.items() for k, v in _flat(sub, f"{prefix}{key}.").items()}
    if isinstance(tree, list):
        return {k: v for i, sub in enumerate(tree) for k, v in _flat(sub, f"{prefix}{i}.").items()}
    return {prefix: math.nan if tree is None else float(tree)}


def _evals(out, name):
    return [json.loads(line) for line in (out / "runs" / name / "evals.jsonl").read_text().splitlines()]


def test_summary_follows_the_contract(local_sweep, synthetic_bank):
    out, summary = local_sweep
    assert {"protocol", "bank_sha256", "steps", "eval_every", "seeds", "pipelines", "provenance"} <= summary.keys()
    assert summary["bank_sha256"] == synthetic_bank.sha256 and summary["steps"] == 120
    for pipeline in ("replay", "rule"):
        p = summary["pipelines"][pipeline]
        assert p["n_runs"] == 1 and p["wall_s_per_step"] > 0 and p["env_steps_per_s"] > 0
        for setting in ("log_replay", "safety_critical"):
            assert set(p["settings"][setting]) == METRIC_KEYS
            stat = p["settings"][setting]["crash_rate"]
            assert {"mean", "std", "ddof", "ci95", "iqm", "n", "per_seed"} <= set(stat)
            # One seed has no spread: a sample std (ddof 1) is undefined, never a confident-looking 0.
            assert stat["n"] == 1 and stat["ddof"] == 1 and math.isnan(stat["std"]) and stat["iqm"] == stat["mean"]
        assert [e["step"] for e in _evals(out, f"{pipeline}-s0")] == [60, 120]
        assert (out / "runs" / f"{pipeline}-s0" / "policy.zip").is_file()
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"
    assert "Closed-loop" not in (out / "table.md").read_text() and "72.91" in (out / "table.md").read_text()
    # The run's figure is the mean of its (here two) evaluations.
    evals = _evals(out, "replay-s0")
    expected = sum(e["summary"]["log_replay"]["route_completion"]["value"] for e in evals) / 2
    assert summary["pipelines"]["replay"]["settings"]["log_replay"]["route_completion"]["mean"] == pytest.approx(
        expected
    )


def test_an_interrupted_sweep_resumes_and_finished_runs_stay(local_sweep, synthetic_bank, tmp_path):
    from catbench.train.config import default_config
    from catbench.train.td3 import train

    out, summary = local_sweep
    interrupted = tmp_path / "sweep"
    shutil.copytree(out, interrupted)
    # The rule run was killed during its evaluation at step 60: a checkpoint, no evaluation, no done.json; its
    # evaluation log ends in a torn line.
    run = interrupted / "runs" / "rule-s0"
    shutil.rmtree(run)
    train(synthetic_bank, 120, 0, run, pipeline="rule", config=default_config().for_steps(120), checkpoint_every=60,
          stop_at=60)  # fmt: skip
    (run / "evals.jsonl").write_text('{"step": 60, "summ')
    done_replay = (interrupted / "runs" / "replay-s0" / "done.json").read_text()
    resumed = run_sweep(synthetic_bank, SweepConfig(**TINY), interrupted, {"test": True})
    assert [e["step"] for e in _evals(interrupted, "rule-s0")] == [60, 120]
    assert (run / "done.json").is_file() and json.loads((run / "metadata.json").read_text())["resumed_from"] == [60]
    assert (interrupted / "runs" / "replay-s0" / "done.json").read_text() == done_replay  # never redone
    assert _flat(resumed["pipelines"]["replay"]) == pytest.approx(_flat(summary["pipelines"]["replay"]), nan_ok=True)
    assert (interrupted / "curves.png").is_file() and (interrupted / "table.md").is_file()
    with pytest.raises(Exception, match="other settings"):
        run_sweep(synthetic_bank, SweepConfig(**{**TINY, "steps": 240}), interrupted, {})


def test_final_evaluation_is_evals_output_and_submits_one_entry_per_pipeline(local_sweep, synthetic_bank, tmp_path,
                                                                              capsys):
    out, _ = local_sweep
    run = out / "runs" / "rule-s0"
    assert main(["eval", "--policy", str(run / "policy.zip"), "--bank", str(synthetic_bank.path), "--split", "test",
                 "--seed", "0", "--limit", "1", "--out", str(tmp_path / "eval"), "--quiet"]) == 0  # fmt: skip
    assert (tmp_path / "eval" / "episodes.csv").read_text() == (run / "eval" / "episodes.csv").read_text()
    ours, theirs = (json.loads((d / "summary.json").read_text()) for d in (run / "eval", tmp_path / "eval"))
    assert ours["settings"] == theirs["settings"] and ours["policy_sha256"] == theirs["policy_sha256"]
    assert _evals(out, "rule-s0")[-1] == {"step": 120, "summary": ours["settings"], "skipped": []}
    # One entry per pipeline, a policy file per seed (built without writing: these files lie outside the
    # repository, so `submit` refuses to write an entry nobody could re-run, naming the field).
    from catbench.leaderboard.policy import policy_submission, sweep_submissions

    fields = {"description": "", "url": None, "authors": []}
    subs = {s.method.name: s for s in sweep_submissions(out, "tiny-{pipeline}", fields)}
    assert sorted(subs) == ["tiny-replay", "tiny-rule"] and subs["tiny-rule"].seeds == [0]
    assert subs["tiny-rule"].method.description == "TD3 trained by the rule pipeline, 120 env steps (bench training)"
    described = sweep_submissions(out, "tiny-{pipeline}", {**fields, "description": "v2's {pipeline} runs"}, "rule")
    assert [s.method.description for s in described] == ["v2's rule runs"]
    # The finished run ships its actor alone (actor.zip, named by actor.json): the entry's file for the seed.
    actor = json.loads((run / "actor.json").read_text())
    assert actor["source_sha256"] == ours["policy_sha256"] and (run / "actor.zip").is_file()
    assert subs["tiny-rule"].method.parameters["policy_files"]["0"]["sha256"] == actor["actor_sha256"]
    argv = ["leaderboard", "submit", "--results", str(out), "--name", "tiny-{pipeline}", "--out", str(tmp_path / "s"),
            "--bank", str(synthetic_bank.path)]  # fmt: skip
    assert main(argv) == 2 and "policy_files.0.path" in capsys.readouterr().err
    with pytest.raises(ValueError):
        sweep_submissions(out, "tiny", fields)  # one name for two pipelines
    # Seeds of one pipeline are separate runs with their own policy files: one entry, a file per seed.
    assert main(["eval", "--policy", str(out / "runs" / "replay-s0" / "policy.zip"), "--bank", str(synthetic_bank.path),
                 "--split", "test", "--seed", "1", "--limit", "1", "--out", str(tmp_path / "eval1"), "--quiet"]) == 0
    two = policy_submission([run / "eval", tmp_path / "eval1"], "two-seeds", fields)
    files = two.method.parameters["policy_files"]
    assert files["0"]["sha256"] == actor["actor_sha256"] != files["1"]["sha256"]


def test_report_summarises_the_finished_runs_only(local_sweep, synthetic_bank, tmp_path, capsys):
    out, summary = local_sweep
    partial = tmp_path / "partial"
    shutil.copytree(out, partial)
    (partial / "runs" / "rule-s0" / "done.json").unlink()  # rule-s0 unfinished
    args = ["bench", "training", "--bank", str(synthetic_bank.path), "--pipelines", "replay,rule", "--seeds", "0",
            "--steps", "120", "--eval-every", "60", "--eval-limit", "1", "--out", str(partial), "--report"]  # fmt: skip
    assert main([*args, "--json"]) == 0
    reported = json.loads(capsys.readouterr().out)
    assert reported["missing_runs"] == ["rule-s0"] and set(reported["pipelines"]) == {"replay"}
    assert _flat(reported["pipelines"]["replay"]["settings"]) == pytest.approx(
        _flat(summary["pipelines"]["replay"]["settings"]), nan_ok=True
    )
    assert reported["pipelines"]["replay"]["seeds"] == [0] and reported["seeds"] == [0]
    assert "Not finished (left out): rule-s0." in (partial / "table.md").read_text()
    assert not (partial / "runs" / "rule-s0" / "done.json").exists()  # nothing was trained
    (partial / "runs" / "replay-s0" / "done.json").unlink()
    assert main(args) == 2 and "none of the 2 runs" in capsys.readouterr().err
    assert main([*args[:-2], str(tmp_path / "empty"), "--report"]) == 2 and "no sweep" in capsys.readouterr().err


def test_a_finished_runs_record_is_all_a_new_machine_needs(local_sweep, synthetic_bank, tmp_path):
    # What scripts/table2_sweep.sh commits of a run: done.json, evals/ and eval/ (no weights, no checkpoints).
    out, summary = local_sweep
    new = tmp_path / "new"
    (new / "runs").mkdir(parents=True)
    shutil.copy(out / "sweep.json", new / "sweep.json")
    for name in ("replay-s0", "rule-s0"):
        (new / "runs" / name / "eval").mkdir(parents=True)
        shutil.copy(out / "runs" / name / "done.json", new / "runs" / name / "done.json")
        for file in ("summary.json", "episodes.csv"):
            shutil.copy(out / "runs" / name / "eval" / file, new / "runs" / name / "eval" / file)
        shutil.copytree(out / "runs" / name / "evals", new / "runs" / name / "evals")
    again = run_sweep(synthetic_bank, SweepConfig(**TINY), new, {"test": True})
    assert _flat(again["pipelines"]) == pytest.approx(_flat(summary["pipelines"]), nan_ok=True)
    assert not list((new / "runs").glob("*/policy.zip"))  # nothing was trained again


def test_ray_gives_the_same_runs_as_local_processes(local_sweep, synthetic_bank, tmp_path):
    pytest.importorskip("ray")
    out, _ = local_sweep
    ray_out = tmp_path / "ray"
    run_sweep(synthetic_bank, SweepConfig(**{**TINY, "executor": "ray", "workers": 2}), ray_out, {})
    for name in ("replay-s0", "rule-s0"):
        assert _evals(ray_out, name) == _evals(out, name)
        episodes = "episodes.csv"
        assert (ray_out / "runs" / name / episodes).read_text() == (out / "runs" / name / episodes).read_text()


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--pipelines", "replay,nope"], "--pipelines"),
        (["--seeds", ""], "--seeds"),
        (["--seeds", "0,x"], "--seeds"),
        (["--steps", "0"], "--steps"),
        (["--steps", "100", "--eval-every", "200"], "--eval-every"),
    ],
)
def test_bad_sweep_arguments_exit_2_naming_them(tmp_path, capsys, args, named):
    assert main(["bench", "training", "--out", str(tmp_path / "s"), *args]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_seed_names_the_seeds_and_abbreviations_are_refused(capsys):
    from catbench.cli import build_parser

    assert build_parser().parse_args(["bench", "training", "--out", "x", "--seed", "3"]).seeds == "3"
    with pytest.raises(SystemExit) as exc:  # once read as --pipelines
        build_parser().parse_args(["bench", "training", "--out", "x", "--pipe", "replay"])
    assert exc.value.code == 2 and "unrecognized arguments: --pipe" in capsys.readouterr().err


def test_every_evaluation_keeps_its_episodes_and_they_recompute_its_summary(local_sweep):
    from catbench.bench.episodes import load_episodes
    from catbench.bench.evaluate import eval_summary as summarize
    from catbench.bench.generation import nan_to_none
    from catbench.bench.table2.analysis import eval_episodes_path

    out, summary = local_sweep
    for name in ("replay-s0", "rule-s0"):
        for evaluation in _evals(out, name):
            rows = load_episodes(eval_episodes_path(out / "runs" / name, evaluation["step"]))
            again = json.loads(json.dumps(nan_to_none(summarize(rows.to_dict("records")))))
            assert _flat(again) == pytest.approx(_flat(evaluation["summary"]), rel=1e-5, nan_ok=True)
            sc = rows[rows["setting"] == "safety_critical"]
            # Every attack is on the policy's own rollout, whose driven frames the log-replay row gives.
            assert (sc["attacked_trajectory"] == "policy").all()
            lr = rows[rows["setting"] == "log_replay"].set_index("scenario_id")["frames"]
            assert list(sc["attacked_frames"]) == [max(0, min(80, int(lr[s]) - 10)) for s in sc["scenario_id"]]
    assert {"replay", "rule"} <= set(summary["pipelines"])
    assert summary["pipelines"]["rule"]["evals_with_rows"] == {"0": 2}
    contrast = summary["contrasts"]["safety_critical"]["rule-replay"]
    assert {"difference", "ci95", "p_value", "p_holm", "p_sign_flip_scenes", "p_sign_flip_seeds",
            "relative_change", "per_seed"} <= set(contrast["crash_rate"])  # fmt: skip
    assert contrast["decision"] in ("difference", "not resolved")
    assert "Pre-registered contrasts" in (out / "table.md").read_text()


def test_baseline_must_be_a_finished_sweep_of_the_same_settings_but_the_loop(local_sweep, synthetic_bank, tmp_path,
                                                                             capsys):  # fmt: skip
    out, _ = local_sweep
    base = tmp_path / "base"
    shutil.copytree(out, base)
    manifest = json.loads((base / "sweep.json").read_text())
    (base / "sweep.json").write_text(json.dumps({**manifest, "loop": "release"}))
    args = ["bench", "training", "--bank", str(synthetic_bank.path), "--pipelines", "replay,rule", "--seeds", "0",
            "--steps", "120", "--eval-every", "60", "--eval-limit", "1", "--out", str(out), "--report"]  # fmt: skip
    assert main([*args, "--baseline", str(base), "--json"]) == 0
    versus = json.loads(capsys.readouterr().out)["versus_baseline"]
    assert versus == {"path": str(base), "loop": "release"}  # no closed_loop runs: nothing to read against
    (base / "sweep.json").write_text(json.dumps({**manifest, "steps": 150_000}))
    assert main([*args, "--baseline", str(base)]) == 2
    assert "other settings than this sweep (steps)" in capsys.readouterr().err
    (base / "sweep.json").write_text("{not json")
    assert main([*args, "--baseline", str(base)]) == 2
    assert "sweep.json: cannot read it as JSON" in capsys.readouterr().err
    assert main([*args, "--baseline", str(tmp_path / "nothing")]) == 2 and "no sweep here" in capsys.readouterr().err
    (base / "sweep.json").write_text(json.dumps(manifest))
    (base / "runs" / "rule-s0" / "done.json").write_text("[]")
    assert main([*args, "--baseline", str(base)]) == 2
    assert "rule-s0/done.json: not a run record" in capsys.readouterr().err


def test_cpu_v2_evaluates_every_10k_then_every_5k_and_reads_the_last_five():
    from catbench.bench.table2.config import PROTOCOLS

    preset = PROTOCOLS["cpu-v2"]
    config = SweepConfig(steps=preset["steps"], eval_every=preset["eval_every"], dense_from=preset["dense_from"],
                         dense_every=preset["dense_every"], last_evals=preset["last_evals"]).validate()  # fmt: skip
    steps = config.eval_steps()
    assert steps == (*range(10_000, 100_001, 10_000), *range(105_000, 150_001, 5_000)) and len(steps) == 20
    assert steps[-config.last_evals :] == (130_000, 135_000, 140_000, 145_000, 150_000)
    assert config.checkpoint_every() == 5_000
    assert "dense_every" not in SweepConfig().manifest(type("B", (), {"sha256": "x"})())  # older sweeps resume


def test_cpu_v2_asks_for_its_pre_registered_runs_only():
    """README "Table 2 v2": replay and closed-loop x seeds 0-11, rule-based and open-loop x seeds 0-5 (36 runs);
    a protocol without a design is the full product."""
    v2 = SweepConfig(protocol="cpu-v2", seeds=tuple(range(12)))
    runs = v2.runs()
    assert len(runs) == 36 and len(set(runs)) == 36
    assert {s for p, s in runs if p == "rule"} == {s for p, s in runs if p == "open_loop"} == set(range(6))
    assert {s for p, s in runs if p == "replay"} == {s for p, s in runs if p == "closed_loop"} == set(range(12))
    assert SweepConfig(protocol="cpu", seeds=tuple(range(12))).runs() == [
        (p, s) for p in ("replay", "rule", "open_loop", "closed_loop") for s in range(12)
    ]
    assert SweepConfig(protocol="cpu-v2+custom", pipelines=("rule",), seeds=(5, 6)).runs() == [("rule", 5)]


def test_a_dense_schedule_evaluates_where_it_says_and_logs_progress(synthetic_bank, tmp_path):
    dense = {**TINY, "pipelines": ("replay",), "dense_from": 60, "dense_every": 30, "last_evals": 2}
    out = tmp_path / "dense"
    summary = run_sweep(synthetic_bank, SweepConfig(**dense), out, {})
    assert [e["step"] for e in _evals(out, "replay-s0")] == [60, 90, 120]
    assert sorted(p.name for p in (out / "runs" / "replay-s0" / "evals").iterdir()) == [
        f"step_{s:09d}.csv.gz" for s in (60, 90, 120)
    ]
    assert summary["eval"]["last_evals"] == 2 and summary["eval"]["steps"] == [60, 90, 120]
    log = (out / "progress.log").read_text().splitlines()
    assert [line.split(": step ")[1].split(",")[0] for line in log] == ["60/120", "90/120", "120/120"]
    assert all("replay-s0" in line and "log replay crash" in line for line in log)
