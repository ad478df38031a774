"""What a run writes per unit: episode rows (the CSV schema), the JSON-lines results file, plan trajectories."""

from __future__ import annotations

import fcntl
import json
import os
from array import array
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np

from catbench.bench.generation.config import TRAJECTORIES, GenerationConfig
from catbench.bench.metrics import attack_success
from catbench.bench.realism.episode import REALISM_COLUMNS, VERDICT_COLUMNS
from catbench.bench.realism.features import VEHICLE
from catbench.episode import ROW_COLUMNS, EpisodeRow
from catbench.io import write_atomic

if TYPE_CHECKING:
    from catbench.adversary.loop import Round


def plan_feasible(scenario, plan, vehicle_feasible: bool) -> bool:
    """A plan's feasibility: a vehicle's against the plausibility thresholds (`vehicle_feasible`), a pedestrian's or
    cyclist's against its type's kinematic envelope (`catbench.adversary.envelope`) over the plan's valid prefix."""
    from catbench.adversary.envelope import VRU_TYPE_NAMES, feasible_mask

    if int(scenario.agent_type[plan.opponent]) not in VRU_TYPE_NAMES:
        return vehicle_feasible
    n = int(np.argmin(plan.valid)) if not plan.valid.all() else len(plan.valid)
    return bool(n < 2 or feasible_mask(scenario, plan.opponent, plan.xy()[:n]))


def attack_outcome(scenario, plan, row: EpisodeRow) -> dict[str, bool]:
    """An episode's `attack_success` (`catbench.bench.metrics.attack_success`) and `adversary_crash` (a successful
    attack in which the ego hit the plan's opponent)."""
    success = attack_success(row)
    return {"attack_success": success, "adversary_crash": success and str(scenario.track_id[plan.opponent]) in
            row.crashed_with}  # fmt: skip


def episode_record(scenario, attempt: Round, *, scene_index: int, agent: str, method: str, final: bool, plaus,
                   offroad_played: bool, realism: Mapping[str, Any]) -> dict[str, Any]:  # fmt: skip
    """One episode's row, whole (`GENERATION_COLUMNS` but the verdict's): the attack outcome, the round's plan and its
    plausibility `plaus`, the rollout's `EpisodeRow` fields and the episode's `REALISM_COLUMNS` (`realism`).

    The round's generate time is (wall, CPU) seconds; CPU time (this process, all threads) is reported beside the
    contract's wall time because it is what a machine shared with other jobs leaves comparable."""
    from catbench.adversary.plausibility import THRESHOLDS
    from catbench.bench.realism.features import reference_type

    plan, row = attempt.plan, attempt.episode.row
    record = {
        "scenario_id": scenario.scenario_id,
        "scene_index": int(scene_index),
        "agent": agent,
        "method": method,
        "round": int(attempt.index),
        "final": bool(final),
        "episode_seed": int(attempt.seed),
        **attack_outcome(scenario, plan, row),
        "opponent": str(scenario.track_id[plan.opponent]),
        "opponent_type": reference_type(scenario, plan.opponent),
        "candidate": int(plan.candidate),
        "score": float(plan.score),
        "fallback": bool(plan.extra.get("fallback", False)),
        "n_removed": len(plan.removed),
        "removed": ";".join(str(scenario.track_id[a]) for a in plan.removed),
        "n_buffered": int(attempt.n_buffered),
        "gen_time_s": float(attempt.gen_time_s),
        "gen_cpu_s": float(attempt.gen_cpu_s),
        "feasible": plan_feasible(scenario, plan, plaus.feasible(THRESHOLDS)),
        "offroad": bool(plaus.offroad),
        "offroad_played": bool(offroad_played),
        "peak_accel": float(plaus.peak_accel),
        "peak_yaw_rate": float(plaus.peak_yaw_rate),
        "peak_curvature": float(plaus.peak_curvature),
    }
    episode = row.as_record()
    episode.pop("scenario_id")
    return {**record, **episode, **{k: realism[k] for k in REALISM_COLUMNS}}


GENERATION_COLUMNS = (
    "scenario_id", "scene_index", "agent", "method", "round", "final", "episode_seed", "attack_success",
    "adversary_crash", "opponent", "candidate", "score", "fallback", "n_removed", "removed", "n_buffered",
    "gen_time_s", "gen_cpu_s", "feasible", "offroad", "offroad_played", "peak_accel", "peak_yaw_rate", "peak_curvature",
) + tuple(c for c in ROW_COLUMNS if c != "scenario_id") + REALISM_COLUMNS + VERDICT_COLUMNS + (
    "opponent_type",
)  # fmt: skip
"""Columns of `episodes.csv`, in order: the attack, the plan and its plausibility, the rollout's row, then the
realism and fault columns (`catbench.bench.realism.REALISM_COLUMNS`), the per-plan verdict (`VERDICT_COLUMNS`) and
the opponent's type (`vehicle`, `pedestrian`, `cyclist`: the reference its plan is judged against)."""


WALL_TIME_COLUMNS = ("gen_time_s", "gen_cpu_s")
"""Columns that depend on the machine, not on the seed (left out when comparing runs)."""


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


def _complete_lines(path: Path) -> Iterator[tuple[int, bytes, dict[str, Any]]]:
    """(byte offset, line, record) of each complete line, up to the first torn one (an interrupted write)."""
    if not path.exists():
        return
    with open(path, "rb") as fh:
        offset = 0
        for line in fh:
            try:
                if not line.endswith(b"\n"):
                    raise ValueError("torn line")
                record = json.loads(line)
            except ValueError:
                return
            yield offset, line, record
            offset += len(line)


def iter_records(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """(byte offset, record) of each complete record of a results file, one line at a time (the file is never
    read whole); a torn line and what follows it are left out."""
    for offset, _, record in _complete_lines(path):
        yield offset, record


def read_record(fh: BinaryIO, offset: int) -> dict[str, Any]:
    """The record at `offset` (an `iter_records` offset) of an open results file."""
    fh.seek(offset)
    return json.loads(fh.readline())


def repair_records(path: Path) -> None:
    """Cut a torn tail from a results file, so that later appends start on a fresh line."""
    good = 0
    for offset, line, _ in _complete_lines(path):
        good = offset + len(line)
    if path.exists() and path.stat().st_size > good:
        with open(path, "r+b") as fh:
            fh.truncate(good)


def load_records(path: Path, repair: bool = False) -> list[dict[str, Any]]:
    """The complete records of a results file (`iter_records`; with `repair`, `repair_records` first)."""
    if repair:
        repair_records(path)
    return [record for _, record in iter_records(path)]


def save_trajectories(out: Path, scenario_id: str, agent: str, method: str, ego: np.ndarray, plan) -> None:
    """The final episode's ego trajectory and the plan, for the plots."""
    import io

    blob = io.BytesIO()
    np.savez(blob, ego=np.asarray(ego, np.float32), plan_xy=plan.xy(), plan_valid=plan.valid)
    write_atomic(out / TRAJECTORIES / f"{safe_name(scenario_id)}.{agent}.{method}.npz", blob.getvalue())


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.@" else "_" for c in name)


@dataclass(frozen=True)
class RecordIndex:
    """A run's records in a results file, by byte offset, in `episodes.csv` order (scene, agent, method in config
    order): what the summary reads back one record at a time, so that no pass holds the records.

    Attributes:
      path: the results file.
      offsets: [R] int64 byte offsets of the records.
      kinds: the reference types of the records' stored plans (`catbench.bench.realism.reference_type`).
    """

    path: Path
    offsets: np.ndarray
    kinds: frozenset[str]

    def __len__(self) -> int:
        return len(self.offsets)

    def records(self) -> Iterator[dict[str, Any]]:
        with open(self.path, "rb") as fh:
            for offset in self.offsets:
                yield read_record(fh, int(offset))


def index_records(path: Path, config: GenerationConfig, ids: Sequence[str]) -> RecordIndex:
    """The `RecordIndex` of the results file's records of the scenes `ids` and the config's agents and methods."""
    a_rank = {a: i for i, a in enumerate(config.agents)}
    m_rank = {m: i for i, m in enumerate(config.methods)}
    wanted, keys, kinds = set(ids), array("q"), set()
    for offset, r in iter_records(path):
        if r["scene_id"] in wanted and r["agent"] in a_rank and r["method"] in m_rank:
            keys.extend((r["scene_index"], a_rank[r["agent"]], m_rank[r["method"]], offset))
            kinds.add((r.get("realism") or {}).get("type", VEHICLE))
    table = np.frombuffer(keys, np.int64).reshape(-1, 4)
    order = np.lexsort(table.T[::-1])
    return RecordIndex(path, table[order, 3].copy(), frozenset(kinds))


def record_rows(record: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A record's episode rows by round."""
    return sorted(record["rows"], key=lambda row: row["round"])


def write_episodes_csv(rows: Iterable[Mapping[str, Any]], path: Path) -> Path:
    """`episodes.csv` (`GENERATION_COLUMNS`) of rows, written as they come (`catbench.io.write_csv`)."""
    from catbench.io import write_csv

    return write_csv(path, GENERATION_COLUMNS, rows)
