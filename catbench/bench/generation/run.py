"""`run_generation`: run (or resume) the benchmark into a folder, then write its episodes, summary and table."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catbench import __version__
from catbench.bench.generation.config import (
    EPISODES,
    PLOTS,
    RESULTS,
    SUMMARY,
    TABLE,
    TRAJECTORIES,
    GenerationConfig,
)
from catbench.bench.generation.manifest import check_available, check_manifest, make_manifest
from catbench.bench.generation.records import (
    RecordIndex,
    index_records,
    iter_records,
    record_rows,
    repair_records,
    write_episodes_csv,
)
from catbench.bench.generation.summary import GenerationTally, judge_plan, logs_figures
from catbench.bench.generation.worker import Worker
from catbench.bench.metrics import FIRST_ATTACK_FRAME
from catbench.errors import CatbenchError
from catbench.io import write_atomic
from catbench.scenario.bank import Bank
from catbench.scenario.executor import Executor, raise_failures, run_units


@dataclass(frozen=True)
class GenerationResult:
    """What `run_generation` wrote: the summary, the table and the output folder; `rows` reads the judged episode
    rows back from the results file (the run does not hold them)."""

    summary: dict[str, Any]
    table: str
    out: Path
    index: RecordIndex
    models: Mapping[str, Any]

    @property
    def rows(self) -> list[dict[str, Any]]:
        """Every judged episode row, in `episodes.csv` order."""
        return list(judged_rows(self.index, self.models))


def judged_rows(index: RecordIndex, models: Mapping[str, Any],
                on_record: Callable[[dict[str, Any]], None] | None = None) -> Iterator[dict[str, Any]]:  # fmt: skip
    """The judged rows of the indexed records (`judge_plan`), one record read at a time; `on_record` sees each
    judged record."""
    for record in index.records():
        judged = judge_plan(record, models)
        if on_record is not None:
            on_record(judged)
        yield from record_rows(judged)


def _run_task(worker: Worker, task: tuple[int, str, str, tuple[str, ...]]) -> tuple[int, str, str, list[str]]:
    scene_index, scenario_id, agent, methods = task
    return scene_index, scenario_id, agent, worker.run(scene_index, scenario_id, agent, methods)


Task = tuple[int, str, str, tuple[str, ...]]
"""(scene index, scenario id, agent, methods still to run)."""


def _pending(out: Path, ids: Sequence[str], config: GenerationConfig) -> list[Task]:
    """The (scene, agent) tasks with methods not yet in the results file (a resumed run skips the rest)."""
    repair_records(out / RESULTS)
    done = {(r["scene_id"], r["method"], r["agent"]) for _, r in iter_records(out / RESULTS)}
    tasks = []
    for index, sid in enumerate(ids):
        for agent in config.agents:
            todo = tuple(m for m in config.methods if (sid, m, agent) not in done)
            if todo:
                tasks.append((index, sid, agent, todo))
    return tasks


def _execute(
    bank: Bank, out: Path, config: GenerationConfig, ids: Sequence[str], tasks: Sequence[Task],
    done: Callable[[tuple[int, str, str, list[str]]], None], executor: Executor,
) -> None:  # fmt: skip
    """Run the tasks on `executor` (`catbench.scenario.executor`), calling `done` per finished task; the workers
    append each unit's result to the results file as it finishes. A task that fails is reported after the others
    ran (a rerun retries it)."""
    failed: list[tuple[str, str]] = []
    setup_args = (str(Path(bank.path).resolve()), config, list(ids), str(out.resolve()))
    for outcome in run_units(executor, _run_task, tasks, setup=Worker, setup_args=setup_args):
        if outcome.error is None:
            done(outcome.value)
        else:
            failed.append((f"{outcome.unit[1]} {outcome.unit[2]}", outcome.error))
    raise_failures(failed, len(tasks), "scene-agent task", str(out))


def _provenance(
    bank: Bank, config: GenerationConfig, options: Mapping[str, Any], manifest: Mapping[str, Any],
    bank_kind: str, bank_origin: str, elapsed: float, n_tasks: int, executor: Executor,
) -> dict[str, Any]:  # fmt: skip
    from catbench import kernels
    from catbench.bench.reference_workload import matmul_reference_ms
    from catbench.io import git_sha

    return {
        "catbench_version": __version__,
        "git_sha": git_sha(),
        "kernels": kernels.active(),
        "cpu": kernels.cpu_name(),
        "bank": {"kind": bank_kind, "origin": bank_origin, "source": bank.source, "path": str(bank.path)},
        "agents": list(config.agents),
        "methods": options,
        "weights_sha256": manifest["weights"],
        "drive_config_changes": manifest["drive"],
        "limit": config.limit,
        "workers": config.workers,
        "executor": executor.kind,
        "torch_threads_per_worker": 1,
        "attack_success": f"any ego crash (vehicle or VRU) at frame >= {FIRST_ATTACK_FRAME}; episode ends at it; "
        "static-object contacts (crash_object) excluded",
        "gen_time": "wall time of one generate call; comparable across methods only with workers=1",
        "elapsed_s_this_invocation": elapsed,
        "reference_matmul_ms": matmul_reference_ms(),
        "tasks_run_this_invocation": n_tasks,
    }


def realism_model(bank: Bank, config: GenerationConfig):
    """The train logs' per-plan realism model (`catbench.bench.realism.reference_model`), None when the bank's
    train split is too small; realism-aware methods (`realistic_only`) cannot run without it."""
    from catbench.bench.realism import reference_model

    try:
        return reference_model(bank)
    except ValueError as err:
        aware = [m for m in config.methods if config.spec(m).options.get("realistic_only")]
        if aware:
            raise CatbenchError(f"{', '.join(aware)}: no realism model of the bank's train split ({err})") from None
        return None


def with_realism(config: GenerationConfig, model) -> GenerationConfig:
    """`config` with the realism model passed as `realism=` to every realism-aware method's generator."""
    extra = {m: {**config.generator_options.get(m, {}), "realism": model} for m in config.methods
             if config.spec(m).options.get("realistic_only")}  # fmt: skip
    return dataclasses.replace(config, generator_options={**config.generator_options, **extra}) if extra else config


def plan_models(bank: Bank, kinds: frozenset[str], model) -> dict[str, Any]:
    """The realism model of every reference type `kinds` of the records' plans: the vehicles' `model`, and a
    pedestrian's or cyclist's of the train split's tracks of that type (left out when they are too few: those
    plans get no verdict)."""
    from catbench.bench.realism import VEHICLE, reference_model

    models = {VEHICLE: model} if model is not None else {}
    for kind in sorted(kinds - {VEHICLE}):
        try:
            models[kind] = reference_model(bank, kind=kind)
        except ValueError:
            continue
    return models


def _summary(bank: Bank, config: GenerationConfig, ids: Sequence[str], index: RecordIndex,
             models: Mapping[str, Any], episodes: Path) -> tuple[dict[str, Any], dict[str, float]]:  # fmt: skip
    """The summary, written beside `episodes` (`episodes.csv`) in one pass over the records, and the realism pass's
    seconds: in the workers (this run's records), for the references and the logs, and for the split's figures.
    The logs' figures are the opponents' (`logs.realism`) and, for each VRU type the plans have, the split's logged
    tracks of that type (`logs.vru.<type>`)."""
    from catbench.bench.realism import VEHICLE, reference_sample

    started = time.perf_counter()
    references = {kind: reference_sample(bank, kind=kind) for kind in (VEHICLE, *sorted(index.kinds - {VEHICLE}))}
    logs = logs_figures(bank, ids, references, models)
    reference_s = time.perf_counter() - started
    tally, worker_s = GenerationTally(config, references), [0.0]

    def on_record(record: dict[str, Any]) -> None:
        tally.add(record)
        worker_s[0] += float(record.get("realism_s", 0.0))

    write_episodes_csv(judged_rows(index, models, on_record), episodes)
    summary = {"bank_sha256": bank.sha256, **tally.summary(len(ids), logs)}
    figures_s = time.perf_counter() - started - reference_s
    return summary, {"episodes": worker_s[0], "reference_and_logs": reference_s, "figures": figures_s}


def run_generation(
    bank: Bank,
    out: str | Path,
    config: GenerationConfig,
    *,
    bank_kind: str = "",
    bank_origin: str = "",
    progress: bool = True,
    on_task: Callable[[tuple[int, str, str, list[str]]], None] | None = None,
    executor: Executor | None = None,
) -> GenerationResult:
    """Run (or resume) the benchmark into `out` and write its episodes, summary, table and plots; the (scene,
    agent) tasks run on `executor` (default: `config.workers` local processes)."""
    from catbench.bench.generation.table import render_table

    config = config.validate()
    model = realism_model(bank, config)
    config = with_realism(config, model)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = bank.ids(config.split)
    if config.limit is not None:
        ids = ids[: config.limit]
    if not ids:
        raise CatbenchError(f"{bank.path}: no scenarios in split {config.split!r}")
    options = check_available(config)
    manifest = make_manifest(bank, config, options)
    check_manifest(out, manifest)
    tasks = _pending(out, ids, config)

    bar = None
    if progress and tasks:
        from tqdm import tqdm

        n_done = len(ids) * len(config.agents) - len(tasks)
        bar = tqdm(total=len(ids) * len(config.agents), initial=n_done, desc="generation", unit="scene-agent")

    def done(result: tuple[int, str, str, list[str]]) -> None:
        if bar is not None:
            bar.update(1)
        if on_task is not None:
            on_task(result)

    started = time.perf_counter()
    executor = executor or Executor(workers=config.workers if len(tasks) > 1 else 1)
    _execute(bank, out, config, ids, tasks, done, executor)
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - started

    index = index_records(out / RESULTS, config, ids)
    models = plan_models(bank, index.kinds, model)
    summary, realism_s = _summary(bank, config, ids, index, models, out / EPISODES)
    summary["provenance"] = _provenance(bank, config, options, manifest, bank_kind, bank_origin, elapsed, len(tasks),
                                        executor)
    summary["provenance"]["realism_s"] = realism_s
    table = render_table(summary)
    write_atomic(out / SUMMARY, (json.dumps(summary, indent=1, allow_nan=False) + "\n").encode())
    write_atomic(out / TABLE, table.encode())
    if config.plots:
        from catbench.bench.generation.plots import REALISM_PLOT, plot_realism, plot_scenes

        rows = list(judged_rows(index, models))
        plot_scenes(bank, ids, config.methods, config.agents, rows, out / TRAJECTORIES, out / PLOTS)
        plot_realism(summary, out / PLOTS / REALISM_PLOT)
    return GenerationResult(summary, table, out, index, models)
