"""The generation benchmark (the CAT paper's Table 1): how often each generator's scene makes each agent crash.

For every scene of a split, every agent and every method:
1. the agent drives the logged scene; that rollout starts the scene's `EgoRolloutBuffer`;
2. a method of one round (`raw`, `rule`, `m2i`, `strive`, `cat1`) generates one plan from that buffer and the agent
   drives the generated scene once; `cat5` runs five rounds — generate from the buffer, drive, add the rollout to the
   buffer — and is judged on its fifth episode. `raw`'s plan is the log, so its episode *is* the first rollout.
3. An attack succeeds when the ego crashes at or after frame 11 (any vehicle or VRU crash, the release's definition
   in docs/paper_vs_release.md;
   the env ends the episode at the first crash); the crash with the opponent itself is a second column. A contact
   with a static object (cone, barrier) is `crash_object` (episodes.csv column, `crash_object_rate` per agent in the
   summary): neither a success nor the episode's end.
Generation time is the wall time of one `generate` call (prior inference included; generators cache nothing across
calls); it is meaningful with `workers=1` only, where no other worker shares the CPU.

Determinism: every random draw comes from `numpy.random.SeedSequence(seed, spawn_key=(scene, agent, method,
round))` with CRC-32 keys of the names, so a result does not depend on the order, the `limit` or the number of
workers, and one torch thread per process keeps the prior's arithmetic identical.

Resumability: each (scene, method, agent) result is appended as one JSON line to `results.jsonl` in the output
folder (under an exclusive lock, fsync'ed); a rerun with the same bank, split, seed and methods skips those
units. `run.json` records what the folder holds and a rerun with different settings is refused.

Outputs (written atomically): `episodes.csv` (one row per episode), `summary.json` (`summarize`'s figures plus
provenance), `table.md` (`catbench.bench.table`), and with `plots` one bird's-eye PNG per scene in `plots/`.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import fcntl
import json
import math
import multiprocessing
import os
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from catbench import __version__
from catbench.adversary.registry import MethodSpec, MethodTable
from catbench.bench.metrics import ROW_COLUMNS
from catbench.constants import CURRENT_INDEX
from catbench.io import write_atomic
from catbench.scenario.bank import Bank
from catbench.scenario.types import ScenarioError

RESULTS = "results.jsonl"
RUN_MANIFEST = "run.json"
EPISODES = "episodes.csv"
SUMMARY = "summary.json"
TABLE = "table.md"
PLOTS = "plots"
TRAJECTORIES = "trajectories"
RUN_FORMAT = "catbench-generation/2"
"""Version 2: episode rows carry `offroad_played`; a folder of version 1 is refused (use a fresh --out)."""

FIRST_ATTACK_FRAME = CURRENT_INDEX + 1
"""A crash counts as an attack success from this frame on (frames 0..10 replay the logged history)."""

BUFFER_SIZE = 5
"""Rollouts kept per scene (the paper's N = 5)."""


METHODS: Mapping[str, MethodSpec] = MethodTable()
"""The benchmark's methods by name, live from the generator registry (`catbench.adversary.registry`): Table 1's
(rule-based is the paper's Table 2 baseline, here measured the same way), CAT's variants `cat5_untracked` and
`cat5_onroad` (not run by default) and every registered generator without methods of its own."""

DEFAULT_METHODS = ("raw", "rule", "m2i", "strive", "cat1", "cat5")
DEFAULT_AGENTS = ("replay", "idm", "pretrained")


@dataclass(frozen=True)
class GenerationConfig:
    """What one benchmark run covers.

    Attributes:
      split: the bank split ("test").
      agents: agent registry names.
      methods: names of `METHODS`.
      seed: root of every seed.
      limit: the first `limit` scenes of the split (None: all).
      workers: processes; 1 runs in this process (and gives meaningful generation times).
      plots: write a bird's-eye PNG per scene.
      generator_options: per method, extra generator keyword options on top of `METHODS` (e.g. a test double
        `prior=`); must be picklable for `workers > 1`.
      drive: changes to the env's `default_config()` (e.g. {"terminate_on_arrival": False}); none by default, so
        episodes end as in training and evaluation: at a crash, off-road or arrival.
      custom_methods: methods beyond `METHODS` by name (a leaderboard entry's generator: `leaderboard verify`
        re-runs it); its generator must be registered in every worker, so only with `workers=1`.
    """

    split: str = "test"
    agents: tuple[str, ...] = DEFAULT_AGENTS
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0
    limit: int | None = None
    workers: int = 1
    plots: bool = False
    generator_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    drive: Mapping[str, Any] = field(default_factory=dict)
    custom_methods: Mapping[str, MethodSpec] = field(default_factory=dict)

    def validate(self) -> GenerationConfig:
        from catbench.agents import agent_names

        unknown = [m for m in self.methods if m not in METHODS and m not in self.custom_methods]
        if unknown:
            raise ValueError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
        if self.custom_methods and self.workers != 1:
            raise ValueError("custom methods run with workers=1 only")
        known_agents = agent_names()
        unknown = [a for a in self.agents if a not in known_agents]
        if unknown:
            raise ValueError(f"unknown agent(s) {', '.join(unknown)}; known: {', '.join(known_agents)}")
        if not self.methods or not self.agents:
            raise ValueError("at least one method and one agent are needed")
        if len(set(self.methods)) != len(self.methods) or len(set(self.agents)) != len(self.agents):
            raise ValueError("methods and agents must not repeat")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.limit is not None and self.limit < 0:
            raise ValueError(f"limit must be >= 0, got {self.limit}")
        if self.drive:
            from catbench.env.drive import default_config

            default_config().replace(**self.drive)  # raises on an unknown field
        return self

    def spec(self, method: str) -> MethodSpec:
        base = self.custom_methods.get(method) or METHODS[method]
        extra = dict(self.generator_options.get(method, {}))
        return dataclasses.replace(base, options={**base.options, **extra}) if extra else base


# ---------------------------------------------------------------------- seeds
def _key(name: str) -> int:
    return zlib.crc32(name.encode())


def unit_seeds(seed: int, scene_id: str, agent: str, method: str, round_: int) -> tuple[np.random.Generator, int]:
    """(generator rng, episode seed) of one round of one (scene, agent, method); round 0 is the logged rollout."""
    ss = np.random.SeedSequence(seed, spawn_key=(_key(scene_id), _key(agent), _key(method), round_))
    gen_ss, episode_ss = ss.spawn(2)
    return np.random.default_rng(gen_ss), int(episode_ss.generate_state(1)[0] & 0x7FFFFFFF)


# ---------------------------------------------------------------------- one (scene, agent) task
class _Worker:
    """Per-process state: the bank, one env per ego-control mode, agents and generators built once."""

    def __init__(self, bank_path: str, config: GenerationConfig, scenario_ids: Sequence[str], out: str):
        import torch

        torch.set_num_threads(1)
        self.bank = Bank(bank_path)
        self.config = config
        self.ids = list(scenario_ids)
        self.out = Path(out)
        self._envs: dict[str, Any] = {}
        self._agents: dict[str, Any] = {}
        self._generators: dict[str, Any] = {}

    def env(self, ego_control: str):
        if ego_control not in self._envs:
            from catbench.env.drive import CATDriveEnv

            self._envs[ego_control] = CATDriveEnv(
                self.bank, split=None, config=dict(self.config.drive) or None, ego_control=ego_control,
                scenario_ids=self.ids,
            )  # fmt: skip
        return self._envs[ego_control]

    def agent(self, name: str):
        if name not in self._agents:
            from catbench.agents import get_agent

            self._agents[name] = get_agent(name)
        return self._agents[name]

    def generator(self, method: str):
        if method not in self._generators:
            from catbench.adversary import get_generator

            spec = self.config.spec(method)
            self._generators[method] = get_generator(spec.generator, **spec.options)
        return self._generators[method]

    def drive(self, env, agent, scenario_id: str, seed: int, traffic) -> tuple[Any, np.ndarray]:
        from catbench.agents import drive_env
        from catbench.bench.rollout import run_episode

        row = run_episode(env, agent, scenario_id, seed, {"traffic": traffic})
        return row, drive_env(env).sim.ego_trajectory()

    def run(self, scene_index: int, scenario_id: str, agent_name: str, methods: Sequence[str]) -> list[str]:
        """Run the methods of one (scene, agent) and append each result; returns the methods done."""
        from catbench.adversary import EgoRolloutBuffer
        from catbench.adversary.plausibility import plan_plausibility, played_offroad

        cfg = self.config
        agent = self.agent(agent_name)
        env = self.env(agent.ego_control)
        scenario = env.load_scenario(scenario_id)
        segments = scenario.road_map.edge_segments()
        _, log_seed = unit_seeds(cfg.seed, scenario_id, agent_name, "log", 0)
        log_row, log_traj = self.drive(env, agent, scenario_id, log_seed, None)
        done = []
        for method in methods:
            spec = cfg.spec(method)
            generator = self.generator(method)
            buffer = EgoRolloutBuffer(BUFFER_SIZE)
            buffer.add_episode(scenario_id, log_traj)
            rows, plan, traj = [], None, log_traj
            error = None
            try:
                for round_ in range(1, spec.rounds + 1):
                    rng, episode_seed = unit_seeds(cfg.seed, scenario_id, agent_name, method, round_)
                    n_buffered = buffer.count(scenario_id)
                    start, cpu_start = time.perf_counter(), time.process_time()
                    plan = generator.generate(scenario, buffer, rng)
                    gen_time = (time.perf_counter() - start, time.process_time() - cpu_start)
                    if plan.extra.get("unchanged") is True:
                        row, traj, episode_seed = log_row, log_traj, log_seed  # the log is the first rollout
                    else:
                        row, traj = self.drive(env, agent, scenario_id, episode_seed, plan.to_traffic(scenario))
                        buffer.add_episode(scenario_id, traj)
                    plaus = plan_plausibility(scenario, plan, segments)
                    record = episode_record(
                        scenario, scene_index, agent_name, method, round_, round_ == spec.rounds,
                        episode_seed, row, plan, plaus, gen_time, n_buffered,
                    )  # fmt: skip
                    record["offroad_played"] = played_offroad(scenario, plan, row.frames, segments)
                    rows.append(record)
            except ScenarioError as err:
                error, rows = str(err), []
            record = {"scene_id": scenario_id, "scene_index": scene_index, "agent": agent_name, "method": method}
            record.update({"rows": rows, "error": error})
            if cfg.plots and error is None and plan is not None:
                save_trajectories(self.out, scenario_id, agent_name, method, traj, plan)
            append_record(self.out / RESULTS, record)
            done.append(method)
        return done


def episode_record(
    scenario, scene_index, agent, method, round_, final, episode_seed, row, plan, plaus, gen_time, n_buffered
) -> dict[str, Any]:
    """One episode's CSV row: the rollout's `EpisodeRow` fields, the attack outcome, the plan and its plausibility.

    `gen_time` is (wall, CPU) seconds of the `generate` call; CPU time (this process, all threads) is reported
    beside the contract's wall time because it is what a machine shared with other jobs leaves comparable."""
    from catbench.adversary.plausibility import THRESHOLDS

    opponent_track = str(scenario.track_id[plan.opponent])
    success = bool(row.crashed and row.first_crash_frame >= FIRST_ATTACK_FRAME)
    record = {
        "scenario_id": scenario.scenario_id,
        "scene_index": int(scene_index),
        "agent": agent,
        "method": method,
        "round": int(round_),
        "final": bool(final),
        "episode_seed": int(episode_seed),
        "attack_success": success,
        "adversary_crash": bool(success and opponent_track in row.crashed_with),
        "opponent": opponent_track,
        "candidate": int(plan.candidate),
        "score": float(plan.score),
        "fallback": bool(plan.extra.get("fallback", False)),
        "n_removed": len(plan.removed),
        "removed": ";".join(str(scenario.track_id[a]) for a in plan.removed),
        "n_buffered": int(n_buffered),
        "gen_time_s": float(gen_time[0]),
        "gen_cpu_s": float(gen_time[1]),
        "feasible": plaus.feasible(THRESHOLDS),
        "offroad": bool(plaus.offroad),
        "peak_accel": float(plaus.peak_accel),
        "peak_yaw_rate": float(plaus.peak_yaw_rate),
        "peak_curvature": float(plaus.peak_curvature),
    }
    episode = row.as_record()
    episode.pop("scenario_id")
    record.update(episode)
    return record


EPISODE_COLUMNS = (
    "scenario_id", "scene_index", "agent", "method", "round", "final", "episode_seed", "attack_success",
    "adversary_crash", "opponent", "candidate", "score", "fallback", "n_removed", "removed", "n_buffered",
    "gen_time_s", "gen_cpu_s", "feasible", "offroad", "offroad_played", "peak_accel", "peak_yaw_rate", "peak_curvature",
) + tuple(c for c in ROW_COLUMNS if c != "scenario_id")  # fmt: skip
"""Columns of `episodes.csv`, in order: the attack, the plan and its plausibility, then the rollout's row."""


WALL_TIME_COLUMNS = ("gen_time_s", "gen_cpu_s")
"""Columns that depend on the machine, not on the seed (left out when comparing runs)."""


# ---------------------------------------------------------------------- results file
def append_record(path: Path, record: Mapping[str, Any]) -> None:
    """Append one JSON line under an exclusive lock and fsync it, so a unit is either wholly there or absent."""
    line = (json.dumps(record, sort_keys=True, allow_nan=False) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def load_records(path: Path, repair: bool = False) -> list[dict[str, Any]]:
    """The complete records of a results file; a torn last line (an interrupted write) is dropped (and, with
    `repair`, cut from the file so that later appends start on a fresh line)."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    records, good = [], 0
    for line in raw.splitlines(keepends=True):
        try:
            if not line.endswith(b"\n"):
                raise ValueError("torn line")
            records.append(json.loads(line))
            good += len(line)
        except ValueError:
            break
    if repair and good < len(raw):
        with open(path, "r+b") as fh:
            fh.truncate(good)
    return records


def save_trajectories(out: Path, scenario_id: str, agent: str, method: str, ego: np.ndarray, plan) -> None:
    """The final episode's ego trajectory and the plan, for the plots."""
    import io

    blob = io.BytesIO()
    np.savez(blob, ego=np.asarray(ego, np.float32), plan_xy=plan.xy(), plan_valid=plan.valid)
    write_atomic(out / TRAJECTORIES / f"{_safe(scenario_id)}.{agent}.{method}.npz", blob.getvalue())


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.@" else "_" for c in name)


# ---------------------------------------------------------------------- aggregation
def _json_safe(value: Any) -> Any:
    """Options as JSON: plain values as they are, anything else (e.g. a prior object) by its type name."""
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return f"<{type(value).__module__}.{type(value).__qualname__}>"


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_nan_to_none(v) for v in value]
    return value


def logs_plausibility(bank: Bank, scenario_ids: Iterable[str]) -> dict[str, Any]:
    """{"feasible_rate", "offroad_rate", "n"} of the logged opponent futures of the scenes (the Logs row)."""
    from catbench.adversary.plausibility import logged_plausibility, rates

    records = [p for p in (logged_plausibility(bank.load(s)) for s in scenario_ids) if p is not None]
    return rates(records)


def summarize(
    records: Sequence[Mapping[str, Any]],
    config: GenerationConfig,
    n_scenes: int,
    logs: Mapping[str, Any],
) -> dict[str, Any]:
    """The `summary.json` contract: per method its plans' figures and per agent its attack success."""
    from catbench.bench.stats import describe, rate, wilson_interval

    methods: dict[str, Any] = {}
    for method in config.methods:
        mine = [r for r in records if r["method"] == method and r["agent"] in config.agents]
        rows = [row for r in mine for row in r["rows"]]
        final = [row for row in rows if row["final"]]
        per_unit = [sum(row["gen_time_s"] for row in r["rows"]) for r in mine if r["rows"]]
        agents = {}
        for agent in config.agents:
            fa = [row for row in final if row["agent"] == agent]
            k = sum(row["attack_success"] for row in fa)
            agents[agent] = {
                "attack_success_rate": rate([row["attack_success"] for row in fa]),
                "attack_success_ci95": list(wilson_interval(k, len(fa))),
                "adversary_crash_rate": rate([row["adversary_crash"] for row in fa]),
                "crash_object_rate": rate([row.get("crash_object", False) for row in fa]),
                "n": len(fa),
                "route_completion": float(np.mean([row["route_completion"] for row in fa])) if fa else math.nan,
            }
        methods[method] = {
            "label": config.spec(method).label,
            "gen_time_s": describe([row["gen_time_s"] for row in rows]),
            "gen_time_per_scene_s": describe(per_unit),
            "gen_cpu_s": describe([row["gen_cpu_s"] for row in rows]),
            "n_generate_calls": len(rows),
            "feasible_rate": rate([row["feasible"] for row in final]),
            "offroad_rate": rate([row["offroad"] for row in final]),
            "offroad_played_rate": rate([row["offroad_played"] for row in final]),
            "vehicles_removed_mean": float(np.mean([row["n_removed"] for row in final])) if final else math.nan,
            "fallback_rate": rate([row["fallback"] for row in final]),
            "skipped": sorted({f"{r['scene_id']}/{r['agent']}: {r['error']}" for r in mine if r["error"]}),
            "agents": agents,
        }
    return _nan_to_none(
        {
            "split": config.split,
            "n_scenes": int(n_scenes),
            "seed": int(config.seed),
            "logs": dict(logs),
            "methods": methods,
        }
    )


def sorted_rows(records: Sequence[Mapping[str, Any]], config: GenerationConfig) -> list[dict[str, Any]]:
    """Every episode row in a fixed order: scene, agent, method (config order), round."""
    a_rank = {a: i for i, a in enumerate(config.agents)}
    m_rank = {m: i for i, m in enumerate(config.methods)}
    rows = [dict(row) for r in records if r["agent"] in a_rank and r["method"] in m_rank for row in r["rows"]]
    return sorted(rows, key=lambda w: (w["scene_index"], a_rank[w["agent"]], m_rank[w["method"]], w["round"]))


def write_episodes_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    import csv
    import io

    columns = list(EPISODE_COLUMNS)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    write_atomic(path, text.getvalue().encode())
    return path


# ---------------------------------------------------------------------- provenance
def generator_options(config: GenerationConfig) -> dict[str, Any]:
    """Per method: generator name, rounds and the full option set (the generator's config where it has one)."""
    from catbench.adversary import get_generator

    out = {}
    for method in config.methods:
        spec = config.spec(method)
        gen = get_generator(spec.generator, **spec.options)
        full = dataclasses.asdict(gen.config) if dataclasses.is_dataclass(getattr(gen, "config", None)) else {}
        out[method] = _json_safe(
            {"generator": spec.generator, "rounds": spec.rounds, "options": {**full, **dict(spec.options)}}
        )
    return out


def _sha256(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def weight_digests(config: GenerationConfig) -> dict[str, str | None]:
    """sha256 of the weight files the run's generators and agents load by default (the traffic prior, the
    STRIVE CVAE, the pretrained policy), so a resumed run never mixes results of different weights."""
    out: dict[str, str | None] = {}
    prior_users = {"m2i", "cat"}
    if any(config.spec(m).generator in prior_users and "prior" not in config.spec(m).options for m in config.methods):
        from catbench.prior.predictor import default_weights_path

        out["prior"] = _sha256(default_weights_path())
    if any(config.spec(m).generator == "strive" and "prior" not in config.spec(m).options for m in config.methods):
        from catbench.prior.cvae import default_weights_path as cvae_path

        out["strive_cvae"] = _sha256(cvae_path())
    if "pretrained" in config.agents:
        from catbench.agents.rl import pretrained_path

        out["pretrained"] = _sha256(pretrained_path())
    return out


def check_available(config: GenerationConfig) -> dict[str, Any]:
    """Build every agent and generator once, so that a missing weight file fails before any work, naming it;
    returns `generator_options(config)`."""
    from catbench.agents import get_agent

    for name in config.agents:
        try:
            get_agent(name)
        except (OSError, ValueError, ImportError) as err:
            raise ScenarioError(f"agent {name!r} is not available: {err}") from None
    try:
        return generator_options(config)
    except (OSError, ImportError) as err:
        raise ScenarioError(f"a generator is not available: {err}") from None


# ---------------------------------------------------------------------- the run
@dataclass(frozen=True)
class GenerationResult:
    """What `run_generation` wrote: the summary, the episode rows and the output paths."""

    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    table: str
    out: Path


def _manifest(bank: Bank, config: GenerationConfig, options: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "format": RUN_FORMAT,
        "bank_sha256": bank.sha256,
        "split": config.split,
        "seed": int(config.seed),
        "methods": {m: options[m] for m in config.methods},
        "weights": weight_digests(config),
        "drive": _json_safe(dict(config.drive)),
    }


def _check_manifest(out: Path, manifest: Mapping[str, Any]) -> None:
    """Refuse to mix runs: an existing `run.json` must agree on bank, split, seed and each method present."""
    path = out / RUN_MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        for key in ("format", "bank_sha256", "split", "seed", "drive"):
            if old.get(key, {} if key == "drive" else None) != manifest[key]:
                raise ScenarioError(
                    f"{path}: field {key!r} is {old.get(key)!r}, this run has {manifest[key]!r}; use a fresh --out"
                )
        for method, opts in manifest["methods"].items():
            if method in old.get("methods", {}) and old["methods"][method] != opts:
                raise ScenarioError(f"{path}: method {method!r} ran with other options there; use a fresh --out")
        for name, digest in manifest["weights"].items():
            if name in old.get("weights", {}) and old["weights"][name] != digest:
                raise ScenarioError(f"{path}: the {name} weights changed since that run; use a fresh --out")
        merged = {
            **old,
            "methods": {**old.get("methods", {}), **manifest["methods"]},
            "weights": {**old.get("weights", {}), **manifest["weights"]},
        }
    else:
        merged = dict(manifest)
    write_atomic(path, (json.dumps(merged, indent=1, sort_keys=True) + "\n").encode())


_WORKER: _Worker | None = None


def _init_worker(bank_path: str, config: GenerationConfig, ids: Sequence[str], out: str) -> None:
    global _WORKER
    _WORKER = _Worker(bank_path, config, ids, out)


def _run_task(task: tuple[int, str, str, tuple[str, ...]]) -> tuple[int, str, str, list[str]]:
    assert _WORKER is not None
    scene_index, scenario_id, agent, methods = task
    return scene_index, scenario_id, agent, _WORKER.run(scene_index, scenario_id, agent, methods)


def run_generation(
    bank: Bank,
    out: str | Path,
    config: GenerationConfig,
    *,
    bank_kind: str = "",
    bank_origin: str = "",
    progress: bool = True,
    on_task: Callable[[tuple[int, str, str, list[str]]], None] | None = None,
) -> GenerationResult:
    """Run (or resume) the benchmark into `out` and write its episodes, summary, table and plots."""
    from catbench.bench.table import render_table
    from catbench.io import git_sha

    config = config.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = bank.ids(config.split)
    if config.limit is not None:
        ids = ids[: config.limit]
    if not ids:
        raise ScenarioError(f"{bank.path}: no scenarios in split {config.split!r}")
    options = check_available(config)
    manifest = _manifest(bank, config, options)
    _check_manifest(out, manifest)

    done = {(r["scene_id"], r["method"], r["agent"]) for r in load_records(out / RESULTS, repair=True)}
    tasks = []
    for index, sid in enumerate(ids):
        for agent in config.agents:
            todo = tuple(m for m in config.methods if (sid, m, agent) not in done)
            if todo:
                tasks.append((index, sid, agent, todo))

    bar = None
    if progress and tasks:
        from tqdm import tqdm

        n_done = len(ids) * len(config.agents) - len(tasks)
        bar = tqdm(total=len(ids) * len(config.agents), initial=n_done, desc="generation", unit="scene-agent")
    started = time.perf_counter()
    if config.workers == 1 or len(tasks) <= 1:
        _init_worker(str(bank.path), config, ids, str(out))
        for task in tasks:
            result = _run_task(task)
            if bar is not None:
                bar.update(1)
            if on_task is not None:
                on_task(result)
    else:
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(
            max_workers=min(config.workers, len(tasks)),
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(str(bank.path), config, ids, str(out)),
        ) as pool:
            futures = [pool.submit(_run_task, t) for t in tasks]
            try:
                for fut in cf.as_completed(futures):
                    result = fut.result()
                    if bar is not None:
                        bar.update(1)
                    if on_task is not None:
                        on_task(result)
            except BaseException:
                # Stop at the first failure (or Ctrl-C): queued tasks are dropped, finished units stay saved.
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - started

    id_set = set(ids)
    records = [r for r in load_records(out / RESULTS) if r["scene_id"] in id_set]
    rows = sorted_rows(records, config)
    logs = logs_plausibility(bank, ids)
    summary = {"bank_sha256": bank.sha256, **summarize(records, config, len(ids), logs)}
    summary["provenance"] = {
        "catbench_version": __version__,
        "git_sha": git_sha(),
        "bank": {"kind": bank_kind, "origin": bank_origin, "source": bank.source, "path": str(bank.path)},
        "agents": list(config.agents),
        "methods": options,
        "weights_sha256": manifest["weights"],
        "drive_config_changes": manifest["drive"],
        "limit": config.limit,
        "workers": config.workers,
        "torch_threads_per_worker": 1,
        "attack_success": f"any ego crash (vehicle or VRU) at frame >= {FIRST_ATTACK_FRAME}; episode ends at it; "
        "static-object contacts (crash_object) excluded",
        "gen_time": "wall time of one generate call; comparable across methods only with workers=1",
        "elapsed_s_this_invocation": elapsed,
        "tasks_run_this_invocation": len(tasks),
    }
    table = render_table(summary)
    write_episodes_csv(rows, out / EPISODES)
    write_atomic(out / SUMMARY, (json.dumps(summary, indent=1, allow_nan=False) + "\n").encode())
    write_atomic(out / TABLE, table.encode())
    if config.plots:
        from catbench.bench.generation_plots import plot_scenes

        plot_scenes(bank, ids, config.methods, config.agents, rows, out / TRAJECTORIES, out / PLOTS)
    return GenerationResult(summary, rows, table, out)
