"""The Table-2 sweep: train every (pipeline, seed), evaluate each run every K steps in both settings, aggregate.

Layout of the sweep folder `out`:
- `sweep.json`: what the folder holds (protocol, steps, eval_every, bank sha256, ...); a rerun with other settings
  is refused, a rerun with the same ones resumes.
- `runs/<pipeline>-s<seed>/`: the run's `train` folder (policy.zip, metadata.json, episodes.csv, checkpoints/),
  `evals.jsonl` (one JSON line per evaluation: step and the `catbench.bench.evaluate` summary),
  `evals/step_<step>.csv.gz` (each evaluation's per-episode rows, so every figure can be recomputed from
  episodes), `eval/` (the final
  policy's evaluation as `eval --out` writes it: per-episode rows, what `leaderboard submit` reads) and `done.json`
  once the run and its final evaluation are complete. A finished run is never redone; an unfinished one resumes
  from its latest checkpoint (and first evaluates that checkpoint if the interruption came during its evaluation).
- `summary.json`, `table.md`, `curves.png`: the aggregate, rewritten (atomically) at the end of every sweep, or
  from the runs finished so far by `report_sweep` (a partial sweep: `missing_runs` names the others).

Every run checkpoints every `eval_every` steps and is evaluated there (`catbench.bench.evaluate.evaluate`, the code
of `python -m catbench eval`), with the evaluation's wall time left out of the run's training time. Runs go to
W worker processes (`executor="local"`) or to Ray tasks (`executor="ray"`; `ray.init(address=$RAY_ADDRESS)` when
set, else a local instance), each with one torch thread: a run's results do not depend on the executor.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catbench.bench.stats import seed_spread
from catbench.bench.table2 import (
    FAMILIES_V2,
    GROWTH_EARLY_END,
    analyse,
    attack_markdown,
    contrasts_markdown,
    eval_episodes_path,
    gap_growth,
    growth_markdown,
    run_name,
    versus_baseline,
    versus_markdown,
)
from catbench.scenario.bank import Bank
from catbench.scenario.types import ScenarioError

SWEEP_FORMAT = "catbench-training-sweep/1"
PROTOCOLS: dict[str, dict[str, int]] = {
    "paper": {"steps": 1_000_000, "eval_every": 25_000},
    "cpu": {"steps": 150_000, "eval_every": 10_000},
    "cpu-long": {"steps": 500_000, "eval_every": 25_000},
    "cpu-v2": {"steps": 150_000, "eval_every": 10_000, "dense_from": 100_000, "dense_every": 5_000, "last_evals": 5},
}
"""`paper`: the paper's 1M steps, evaluated every 25k (a GPU or a large machine); `cpu`: the five-seed sweep, sized
for two cores (the authors' released curves separate after ~150k steps, docs/paper_vs_release.md;
docs/measured.md holds its measured cost); `cpu-long`: 500k steps, evaluated every 25k — the schedule's full T,
to see whether the gap grows with training (`leaderboard/results/table2_long/`); `cpu-v2`: `cpu`'s runs evaluated
every 10k up to 100k and every 5k after it, each run's figure the mean of its last 5 evaluations (130k-150k): the
headline Table 2 (`leaderboard/results/table2_v2/`, README "Table 2"), whose power comes from more (seed, scene,
evaluation) cells (docs/training.md, "Power")."""
DEFAULT_PIPELINES = ("replay", "rule", "open_loop", "closed_loop")
LAST_EVALS = 3
"""A run's figure is the mean of its last 3 evaluations (single evaluations swing by about +-5 points), unless its
protocol says otherwise (`cpu-v2`: 5)."""
PROGRESS_LOG = "progress.log"
"""One line per evaluation of every run of a sweep, in the sweep folder: `tail -f OUT/progress.log` watches it."""
METRICS = ("route_completion", "crash_rate", "out_of_road_rate", "success_rate")
PAPER_TABLE2 = {
    "replay": {"log_replay": (72.91, 19.89), "safety_critical": (63.48, 43.33)},
    "rule": {"log_replay": (62.42, 15.61), "safety_critical": (56.68, 30.31)},
    "open_loop": {"log_replay": (68.89, 17.15), "safety_critical": (63.48, 36.96)},
    "closed_loop": {"log_replay": (72.47, 13.43), "safety_critical": (67.62, 28.15)},
}
"""The paper's Table 2, (route completion %, crash rate %) per setting, as the paper prints them."""
RUN_ENV_VARS = ("CATBENCH_CACHE", "CATBENCH_PRIOR_WEIGHTS", "CATBENCH_PRETRAINED")


@dataclass(frozen=True)
class SweepConfig:
    """One sweep.

    Attributes:
      pipelines, seeds: the runs are their product.
      steps: env steps per run; eval_every: steps between evaluations (and checkpoints).
      protocol: the preset the defaults came from ("paper", "cpu" or "custom").
      eval_limit: evaluate on the first N scenes of `eval_split` only (None: all).
      workers: runs at once; executor: "local" (processes) or "ray".
      update: the TD3 update path; loop: the training-loop preset (`catbench.train.config.LOOP_PRESETS`).
      dense_from, dense_every: past `dense_from` steps, evaluate every `dense_every` (None: every `eval_every`).
      last_evals: how many of a run's last evaluations its figure averages.
    """

    pipelines: tuple[str, ...] = DEFAULT_PIPELINES
    seeds: tuple[int, ...] = (0, 1, 2)
    steps: int = PROTOCOLS["cpu"]["steps"]
    eval_every: int = PROTOCOLS["cpu"]["eval_every"]
    protocol: str = "cpu"
    eval_split: str = "test"
    eval_limit: int | None = None
    workers: int = 2
    executor: str = "local"
    update: str = "lean"
    loop: str = "paper"
    dense_from: int | None = None
    dense_every: int | None = None
    last_evals: int = LAST_EVALS

    def eval_steps(self) -> tuple[int, ...]:
        """The steps a run is evaluated at, the last one `steps` (the final policy)."""
        every = range(self.eval_every, self.steps, self.eval_every)
        if self.dense_from is None or self.dense_every is None:
            return (*every, self.steps)
        sparse = [s for s in every if s <= self.dense_from]
        dense = range(self.dense_from + self.dense_every, self.steps, self.dense_every)
        return tuple(sorted({*sparse, *dense, self.steps}))

    def checkpoint_every(self) -> int:
        """Steps between checkpoints: every evaluation step falls on one."""
        return math.gcd(self.eval_every, self.dense_every) if self.dense_every else self.eval_every

    def validate(self) -> SweepConfig:
        from catbench.train.config import LOOP_PRESETS
        from catbench.train.pipelines import pipeline_names

        unknown = [p for p in self.pipelines if p not in pipeline_names()]
        if unknown or not self.pipelines:
            raise ScenarioError(f"--pipelines: unknown or none {unknown}; known: {', '.join(pipeline_names())}")
        if not self.seeds:
            raise ScenarioError("--seeds: at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds) or len(set(self.pipelines)) != len(self.pipelines):
            raise ScenarioError("--pipelines / --seeds: must not repeat")
        if self.steps < 1:
            raise ScenarioError(f"--steps: must be >= 1, got {self.steps}")
        if not 1 <= self.eval_every <= self.steps:
            raise ScenarioError(f"--eval-every: must be in [1, steps = {self.steps}], got {self.eval_every}")
        if self.workers < 1:
            raise ScenarioError(f"--workers: must be >= 1, got {self.workers}")
        if self.executor not in ("local", "ray"):
            raise ScenarioError(f"--executor: must be local or ray, got {self.executor!r}")
        if self.eval_limit is not None and self.eval_limit < 1:
            raise ScenarioError(f"--eval-limit: must be >= 1, got {self.eval_limit}")
        if self.loop not in LOOP_PRESETS:
            raise ScenarioError(f"--loop: must be one of {', '.join(LOOP_PRESETS)}, got {self.loop!r}")
        if (self.dense_from is None) != (self.dense_every is None) or (self.dense_every or 1) < 1:
            raise ScenarioError("protocol: dense_from and dense_every go together, dense_every >= 1")
        if self.last_evals < 1:
            raise ScenarioError(f"protocol: last_evals must be >= 1, got {self.last_evals}")
        return self

    def manifest(self, bank: Bank) -> dict[str, Any]:
        """What must match for a rerun to resume (pipelines and seeds may change between reruns)."""
        keys = ("steps", "eval_every", "eval_split", "eval_limit", "update", "loop")
        if self.dense_from is not None:  # sweeps of the older protocols keep their manifests
            keys += ("dense_from", "dense_every", "last_evals")
        return {"format": SWEEP_FORMAT, "bank_sha256": bank.sha256, **{k: getattr(self, k) for k in keys}}


@dataclass(frozen=True)
class Baseline:
    """A finished sweep to read this one against (`load_baseline`): its folder, training loop and run records."""

    path: Path
    loop: str
    runs: list[dict[str, Any]]


# ---------------------------------------------------------------------- one run (in a worker)
def _evals(path: Path) -> list[dict[str, Any]]:
    from catbench.bench.generation import load_records

    return load_records(path, repair=True)


def _evaluate(bank: Bank, config: SweepConfig, seed: int, policy: Path, out: Path) -> dict[str, Any]:
    """`python -m catbench eval` of the policy file into `out` (episodes.csv, summary.json) in a child process with
    the pinned kernels (`catbench.kernels`): the rows `eval` and `leaderboard verify` give on any CPU, while the
    training keeps the CPU's own kernels. A child also leaves the training's RNG states and scene cache untouched."""
    from catbench import kernels

    command = [sys.executable, "-m", "catbench", "eval", "--policy", str(policy), "--bank", str(bank.path),
               "--split", config.eval_split, "--seed", str(seed), "--out", str(out), "--quiet"]  # fmt: skip
    if config.eval_limit is not None:
        command += ["--limit", str(config.eval_limit)]
    done = subprocess.run(command, env=kernels.pinned_environ(), capture_output=True, text=True, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise ScenarioError(f"{policy}: its evaluation failed (exit {done.returncode}): {last}")
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


def _append_eval(evals: Path, step: int, record: Mapping[str, Any], episodes: Path) -> None:
    """The evaluation's summary as one line of `evals.jsonl`, its episodes beside it (written first, so a summary
    line never lacks its rows)."""
    import gzip

    from catbench.bench.generation import append_record
    from catbench.io import write_atomic

    write_atomic(eval_episodes_path(evals.parent, step), gzip.compress(episodes.read_bytes(), mtime=0))
    append_record(evals, {"step": int(step), "summary": record["settings"], "skipped": record["skipped"]})


def _evaluate_checkpoint(bank: Bank, config: SweepConfig, seed: int, step: int, policy: Path, evals: Path) -> None:
    import shutil

    if any(r["step"] == step for r in _evals(evals)):
        return
    scratch = evals.parent / "eval_scratch"
    shutil.rmtree(scratch, ignore_errors=True)
    record = _evaluate(bank, config, seed, policy, scratch)
    _append_eval(evals, step, record, scratch / "episodes.csv")
    shutil.rmtree(scratch)
    _progress(evals.parent, step, config.steps, record["settings"])


def _progress(run_dir: Path, step: int, steps: int, settings: Mapping[str, Any]) -> None:
    """A line per evaluation on stderr and in the sweep's `PROGRESS_LOG`: run, step, training speed, crash rates."""
    import time

    latest = sorted((run_dir / "checkpoints").glob("step_?????????.json"))
    state = json.loads(latest[-1].read_text()) if latest else {}
    rate = f"{state['step'] / state['wall_s']:.0f} steps/s mean" if state.get("wall_s") else "– steps/s"
    crash = " ".join(f"{k.replace('_', ' ')} crash {100 * v['crash_rate']['value']:.1f} %"
                     for k, v in settings.items())  # fmt: skip
    line = f"{time.strftime('%Y-%m-%d %H:%M:%S')} {run_dir.name}: step {step}/{steps}, {rate}, {crash}"
    print(line, file=sys.stderr, flush=True)
    with open(run_dir.parent.parent / PROGRESS_LOG, "a", encoding="utf-8") as log:
        log.write(line + "\n")


def final_evaluation(bank: Bank, config: SweepConfig, seed: int, run_dir: Path) -> None:
    """The run's final policy evaluated once into `run_dir/eval/` (the files `eval --policy policy.zip --seed
    <seed> --out` writes: what `leaderboard submit` reads) and, when missing, as the last line of `evals.jsonl`."""
    evals, out, policy = run_dir / "evals.jsonl", run_dir / "eval", run_dir / "policy.zip"
    if (out / "summary.json").is_file():
        return
    record = _evaluate(bank, config, seed, policy, out)
    earlier = [r["summary"] for r in _evals(evals) if r["step"] == config.steps]
    if not earlier:
        _append_eval(evals, config.steps, record, out / "episodes.csv")
        _progress(run_dir, config.steps, config.steps, record["settings"])
    elif earlier[0] != record["settings"]:
        print(f"{run_dir}: the final evaluation differs from the one in evals.jsonl", file=sys.stderr)


def export_run_actor(run_dir: Path) -> None:
    """`actor.zip` (the policy's actor alone, `leaderboard export-actor`: what `eval` and `verify` load, small enough
    to commit) and `actor.json` (its sha256 and the evaluated policy's) beside a finished run's record."""
    from catbench.agents.rl import export_actor
    from catbench.io import file_sha256, write_atomic

    policy, actor = run_dir / "policy.zip", run_dir / "actor.zip"
    if (run_dir / "actor.json").is_file() or not policy.is_file():
        return
    export_actor(policy, actor)
    record = {"actor": actor.name, "actor_sha256": file_sha256(actor), "source_sha256": file_sha256(policy),
              "command": f"python -m catbench leaderboard export-actor --policy {policy} --out {actor}"}  # fmt: skip
    write_atomic(run_dir / "actor.json", (json.dumps(record, indent=1) + "\n").encode())


def run_one(bank_path: str, config_record: Mapping[str, Any], pipeline: str, seed: int, out: str,
            env: Mapping[str, str]) -> dict[str, Any]:  # fmt: skip
    """Train and evaluate one (pipeline, seed) into `out/runs/<name>` (resuming); returns its `done.json`."""
    import torch

    from catbench.io import write_atomic
    from catbench.train.config import LOOP_PRESETS, default_config
    from catbench.train.td3 import train

    os.environ.update(env)
    torch.set_num_threads(1)
    config = SweepConfig(**{**config_record, "pipelines": tuple(config_record["pipelines"]),
                            "seeds": tuple(config_record["seeds"])})  # fmt: skip
    run_dir = Path(out) / "runs" / run_name(pipeline, seed)
    done = run_dir / "done.json"
    bank = Bank(bank_path)
    if done.is_file():
        final_evaluation(bank, config, seed, run_dir)  # runs finished before the sweep kept this folder
        return json.loads(done.read_text())
    evals = run_dir / "evals.jsonl"
    run_dir.mkdir(parents=True, exist_ok=True)
    scheduled = set(config.eval_steps()) - {config.steps}  # the final step is evaluated on policy.zip, below
    latest = sorted((run_dir / "checkpoints").glob("step_?????????.json"))
    if latest:  # an evaluation cut short by the interruption is done first
        step = int(latest[-1].stem.split("_")[1])
        if step in scheduled:
            _evaluate_checkpoint(bank, config, seed, step, latest[-1].with_suffix(".zip"), evals)

    def on_checkpoint(step: int, stem: Path) -> None:
        if step in scheduled:
            _evaluate_checkpoint(bank, config, seed, step, stem.with_suffix(".zip"), evals)

    result = train(
        bank, config.steps, seed, run_dir, pipeline=pipeline, resume=bool(latest),
        config=default_config().for_steps(config.steps), checkpoint_every=config.checkpoint_every(), threads=1,
        command=["python", "-m", "catbench", "bench", "training", "(run)", pipeline, str(seed)],
        loop=LOOP_PRESETS[config.loop], update=config.update, on_checkpoint=on_checkpoint,
    )  # fmt: skip
    final_evaluation(bank, config, seed, run_dir)
    export_run_actor(run_dir)
    record = {"pipeline": pipeline, "seed": seed, "metadata": result.metadata, "evals": _evals(evals)}
    write_atomic(done, (json.dumps(record, indent=1) + "\n").encode())
    return record


# ---------------------------------------------------------------------- the sweep
def _submit_local(jobs: list[tuple], workers: int) -> list[dict[str, Any]]:
    if workers == 1:
        return [run_one(*job) for job in jobs]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        return list(pool.map(run_one, *zip(*jobs, strict=True)))


def _submit_ray(jobs: list[tuple], workers: int) -> list[dict[str, Any]]:
    """One Ray task per run, on the cluster at $RAY_ADDRESS or a local instance (`catbench.scenario.executor`)."""
    from catbench.scenario.executor import ray_session

    with ray_session(None, workers) as ray:
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        return ray.get([task.remote(*job) for job in jobs])


def _check_manifest(out: Path, config: SweepConfig, bank: Bank, create: bool) -> None:
    """Refuse a folder holding a sweep with other settings; write the manifest of a new one when `create`."""
    from catbench.io import write_atomic

    path, manifest = out / "sweep.json", config.manifest(bank)
    if path.is_file():
        before = json.loads(path.read_text())
        diff = sorted(k for k in manifest if before.get(k) != manifest[k])
        if diff:
            raise ScenarioError(f"{out}: holds a sweep with other settings ({', '.join(diff)}); use a new --out")
    elif create:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (json.dumps(manifest, indent=1) + "\n").encode())
    else:
        raise ScenarioError(f"--out {out}: no sweep here (no sweep.json)")


def run_sweep(bank: Bank, config: SweepConfig, out: str | Path, provenance: Mapping[str, Any],
              baseline: str | Path | None = None) -> dict[str, Any]:  # fmt: skip
    """Run (or resume) every run of the sweep, then write `summary.json`, `table.md` and `curves.png` (read against
    the finished `baseline` sweep, `load_baseline`, when given)."""
    config.validate()
    out = Path(out)
    base = load_baseline(baseline, config, bank) if baseline is not None else None
    _check_manifest(out, config, bank, create=True)
    env = {k: os.environ[k] for k in RUN_ENV_VARS if k in os.environ}
    record = {**asdict(config), "pipelines": list(config.pipelines), "seeds": list(config.seeds)}
    jobs = [(str(bank.path), record, p, s, str(out), env) for p in config.pipelines for s in config.seeds]
    submit = _submit_ray if config.executor == "ray" else _submit_local
    return write_report(submit(jobs, config.workers), [], config, bank, out, provenance, base)


def report_sweep(bank: Bank, config: SweepConfig, out: str | Path, provenance: Mapping[str, Any],
                 baseline: str | Path | None = None) -> dict[str, Any]:  # fmt: skip
    """`summary.json`, `table.md` and `curves.png` from the runs of `config` already finished in `out`, training
    nothing: a partial sweep's table (the unfinished runs are listed in the summary's `missing_runs`)."""
    config.validate()
    out = Path(out)
    base = load_baseline(baseline, config, bank) if baseline is not None else None
    _check_manifest(out, config, bank, create=False)
    runs, missing = [], []
    for pipeline in config.pipelines:
        for seed in config.seeds:
            done = out / "runs" / run_name(pipeline, seed) / "done.json"
            if done.is_file():
                runs.append(json.loads(done.read_text()))
            else:
                missing.append(run_name(pipeline, seed))
    if not runs:
        raise ScenarioError(f"--out {out}: none of the {len(missing)} runs asked for has finished")
    return write_report(runs, missing, config, bank, out, provenance, base)


def load_baseline(path: str | Path, config: SweepConfig, bank: Bank) -> Baseline:
    """The finished runs of a baseline sweep folder (a sweep's `--out`, or its committed `leaderboard/results/<table>/`)
    whose settings (`sweep.json`) are this sweep's but for the training loop; bad folders raise naming the file."""
    path = Path(path)
    manifest = path / "sweep.json"
    try:
        before = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"--baseline {path}: no sweep here (no sweep.json)") from None
    except (OSError, ValueError) as e:
        raise ScenarioError(f"--baseline {manifest}: cannot read it as JSON ({e})") from None
    if not isinstance(before, dict):
        raise ScenarioError(f"--baseline {manifest}: not a sweep manifest (a JSON object)")
    mine = config.manifest(bank)
    diff = sorted(k for k in mine if k != "loop" and before.get(k) != mine[k])
    if diff:
        raise ScenarioError(f"--baseline {manifest}: other settings than this sweep ({', '.join(diff)})")
    runs = []
    for done in sorted(path.glob("runs/*/done.json")):
        try:
            run = json.loads(done.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ScenarioError(f"--baseline {done}: cannot read it as JSON ({e})") from None
        if not isinstance(run, dict) or not {"pipeline", "seed", "evals"} <= run.keys():
            raise ScenarioError(f"--baseline {done}: not a run record (pipeline, seed, evals)")
        runs.append(run)
    if not runs:
        raise ScenarioError(f"--baseline {path}: no finished run (runs/*/done.json)")
    return Baseline(path, str(before.get("loop")), runs)


def write_report(runs: Sequence[Mapping[str, Any]], missing: Sequence[str], config: SweepConfig, bank: Bank,
                 out: Path, provenance: Mapping[str, Any],
                 baseline: Baseline | None = None) -> dict[str, Any]:  # fmt: skip
    from catbench.bench.generation import nan_to_none
    from catbench.io import write_atomic

    summary = aggregate(runs, config, bank, provenance, out)
    if baseline is not None:
        versus = versus_baseline(runs, out, baseline.runs, baseline.path, config.steps, summary.get("contrasts", {}))
        summary["versus_baseline"] = {"path": str(baseline.path), "loop": baseline.loop, **(versus or {})}
    summary["missing_runs"] = list(missing)
    write_atomic(out / "summary.json", (json.dumps(nan_to_none(summary), indent=1) + "\n").encode())
    write_atomic(out / "table.md", table_markdown(summary).encode())
    plot_curves(runs, config, out / "curves.png")
    return summary


# ---------------------------------------------------------------------- aggregation
def run_figures(run: Mapping[str, Any], last_evals: int = LAST_EVALS) -> dict[str, dict[str, float]]:
    """{setting: {metric: mean over the run's last `last_evals` evaluations}}."""
    from catbench.bench.evaluate import SETTINGS

    evals = sorted(run["evals"], key=lambda r: r["step"])[-last_evals:]
    out: dict[str, dict[str, float]] = {}
    for setting in SETTINGS:
        out[setting] = {}
        for metric in METRICS:
            values = [e["summary"][setting][metric]["value"] for e in evals]
            values = [v for v in values if v is not None]
            out[setting][metric] = float(np.mean(values)) if values else math.nan
    return out


def _stat(per_seed: Mapping[str, float]) -> dict[str, Any]:
    """`seed_spread` of the runs' figures (sample std, t interval of the mean, IQM) and the figures by seed."""
    return {**seed_spread(list(per_seed.values())), "per_seed": dict(per_seed)}


def aggregate(runs: Sequence[Mapping[str, Any]], config: SweepConfig, bank: Bank,
              provenance: Mapping[str, Any], out: Path | None = None) -> dict[str, Any]:  # fmt: skip
    """The `summary.json` contract: per pipeline the seeds' mean, sample std, interval and values of each run's
    figures; with the sweep folder `out`, the per-episode analysis (`catbench.bench.table2.analyse`): attack
    accounting, bootstrap intervals and the pre-registered `contrasts`."""
    from catbench.bench.evaluate import SETTINGS

    pipelines: dict[str, Any] = {}
    for pipeline in config.pipelines:
        mine = sorted((r for r in runs if r["pipeline"] == pipeline), key=lambda r: r["seed"])
        if not mine:
            continue
        figures = {str(r["seed"]): run_figures(r, config.last_evals) for r in mine}
        walls = [r["metadata"]["wall_s"] / r["metadata"]["steps"] for r in mine]
        rates = [r["metadata"]["steps_per_s"] for r in mine]
        settings = {
            s: {m: _stat({seed: f[s][m] for seed, f in figures.items()}) for m in METRICS} for s in SETTINGS
        }
        pipelines[pipeline] = {
            "n_runs": len(mine),
            "seeds": [int(r["seed"]) for r in mine],
            "wall_s_per_step": float(np.mean(walls)),
            "env_steps_per_s": float(np.mean(rates)),
            "steps": [int(r["metadata"]["steps"]) for r in mine],
            "wall_s": [float(r["metadata"]["wall_s"]) for r in mine],
            "n_evals": [len(r["evals"]) for r in mine],
            "settings": settings,
        }
    summary: dict[str, Any] = {
        "protocol": config.protocol,
        "bank_sha256": bank.sha256,
        "steps": config.steps,
        "eval_every": config.eval_every,
        "seeds": sorted({int(r["seed"]) for r in runs}),
        "pipelines": pipelines,
    }
    if "replay" in pipelines and "closed_loop" in pipelines:
        summary["closed_loop_wall_per_step_vs_replay"] = (
            pipelines["closed_loop"]["wall_s_per_step"] / pipelines["replay"]["wall_s_per_step"]
        )
    if out is not None:
        families = FAMILIES_V2 if config.protocol.split("+")[0] == "cpu-v2" else None
        analysis = analyse(runs, Path(out), config.last_evals, config.steps, families)
        for name, extra in analysis["pipelines"].items():
            pipelines[name].update(extra)
        summary["contrasts"] = analysis["contrasts"]
        summary["runs_without_episode_rows"] = analysis["without_rows"]
        if config.steps > GROWTH_EARLY_END:
            summary["growth"] = gap_growth(runs, Path(out), config.last_evals, config.steps)
    summary["eval"] = {"split": config.eval_split, "limit": config.eval_limit, "last_evals": config.last_evals,
                       "steps": list(config.eval_steps())}  # fmt: skip
    summary["training"] = {"update": config.update, "loop": config.loop, "workers": config.workers,
                           "executor": config.executor}  # fmt: skip
    summary["provenance"] = dict(provenance)
    return summary


def _pct(stat: Mapping[str, Any]) -> str:
    """"mean ± sd [95 % CI of the mean]" in per cent; one seed: its value."""
    text = f"{100 * stat['mean']:.1f}"
    if stat.get("n", len(stat["per_seed"])) < 2 or not math.isfinite(stat["std"]):
        return text
    lo, hi = stat["ci95"]
    return f"{text} ± {100 * stat['std']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def table_markdown(summary: Mapping[str, Any]) -> str:
    """Table-2-shaped: route completion / crash rate per pipeline and setting (mean ± sample sd [95 % interval of
    the mean] over seeds, %), the paper's numbers beside them; then the attack accounting and the contrasts."""
    from catbench.train.pipelines import PIPELINES

    labels = {name: entry.title for name, entry in PIPELINES.items()}
    lines = [
        f"Protocol {summary['protocol']}: {summary['steps']} env steps per run, evaluation every "
        f"{summary['eval_every']} on split {summary['eval']['split']}, seeds {summary['seeds']}; each run's figure "
        f"is the mean of its last {summary['eval']['last_evals']} evaluations, then mean ± sample sd (ddof 1) "
        "[t-based 95 % interval of the mean] over seeds (%; one seed: its value).",
        "",
        "| Pipeline | Seeds | Log replay: route completion | crash rate | Safety-critical: route completion "
        "| crash rate | Paper (log / safety-critical: RC, CR) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in summary["pipelines"].items():
        lr, sc = p["settings"]["log_replay"], p["settings"]["safety_critical"]
        paper = PAPER_TABLE2.get(name)
        ref = (f"{paper['log_replay'][0]} / {paper['log_replay'][1]}; {paper['safety_critical'][0]} / "
               f"{paper['safety_critical'][1]}") if paper else ""  # fmt: skip
        lines.append(
            f"| {labels.get(name, name)} | {', '.join(map(str, p['seeds']))} | {_pct(lr['route_completion'])} | "
            f"{_pct(lr['crash_rate'])} | "
            f"{_pct(sc['route_completion'])} | {_pct(sc['crash_rate'])} | {ref} |"
        )
    if any("attack" in p for p in summary["pipelines"].values()):
        lines += ["", *attack_markdown({k: p for k, p in summary["pipelines"].items() if "attack" in p})]
    if any(summary.get("contrasts", {}).values()):
        lines += ["", *contrasts_markdown(summary["contrasts"])]
    if summary.get("growth"):
        lines += ["", *growth_markdown(summary["growth"])]
    versus = summary.get("versus_baseline", {})
    if versus.get("holm"):
        lines += ["", *versus_markdown(versus, f"{versus['path']} (loop {versus['loop']})")]
    if summary.get("missing_runs"):
        lines += ["", f"Not finished (left out): {', '.join(summary['missing_runs'])}."]
    return "\n".join(lines) + "\n"


def plot_curves(runs: Sequence[Mapping[str, Any]], config: SweepConfig, path: Path) -> None:
    """Route completion and crash rate (%, as the tables) against steps, both settings, one line per pipeline (mean
    over seeds) with the seeds' min-max shaded; written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from catbench.bench.evaluate import SETTINGS
    from catbench.io import write_atomic

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for col, setting in enumerate(SETTINGS):
        for row, metric in enumerate(("route_completion", "crash_rate")):
            ax = axes[row][col]
            for pipeline in config.pipelines:
                series = [{e["step"]: e["summary"][setting][metric]["value"] for e in r["evals"]}
                          for r in runs if r["pipeline"] == pipeline]  # fmt: skip
                steps = sorted(set.intersection(*(set(s) for s in series))) if series else []
                if not steps:
                    continue
                values = np.array([[s[k] if s[k] is not None else np.nan for k in steps] for s in series], float)
                values *= 100.0
                ax.plot(steps, np.nanmean(values, 0), label=pipeline)
                ax.fill_between(steps, np.nanmin(values, 0), np.nanmax(values, 0), alpha=0.2)
            ax.set_title(f"{setting.replace('_', ' ')}: {metric.replace('_', ' ')}")
            ax.set_xlabel("env steps")
            ax.set_ylabel("%")
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    blob = io.BytesIO()
    fig.savefig(blob, format="png", dpi=100)
    plt.close(fig)
    write_atomic(path, blob.getvalue())
