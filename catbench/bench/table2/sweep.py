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
import multiprocessing
import os
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from catbench.bench.table2.analysis import eval_episodes_path, run_name
from catbench.bench.table2.config import PROGRESS_LOG, SweepConfig
from catbench.bench.table2.report import load_baseline, write_report
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank

RUN_ENV_VARS = ("CATBENCH_CACHE", "CATBENCH_PRIOR_WEIGHTS", "CATBENCH_PRETRAINED")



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
        raise CatbenchError(f"{policy}: its evaluation failed (exit {done.returncode}): {last}")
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
            raise CatbenchError(f"{out}: holds a sweep with other settings ({', '.join(diff)}); use a new --out")
    elif create:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (json.dumps(manifest, indent=1) + "\n").encode())
    else:
        raise CatbenchError(f"--out {out}: no sweep here (no sweep.json)")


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
    jobs = [(str(bank.path), record, p, s, str(out), env) for p, s in config.runs()]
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
    for pipeline, seed in config.runs():
        done = out / "runs" / run_name(pipeline, seed) / "done.json"
        if done.is_file():
            runs.append(json.loads(done.read_text()))
        else:
            missing.append(run_name(pipeline, seed))
    if not runs:
        raise CatbenchError(f"--out {out}: none of the {len(missing)} runs asked for has finished")
    return write_report(runs, missing, config, bank, out, provenance, base)
