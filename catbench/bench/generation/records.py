"""What a run writes per unit: episode rows (the CSV schema), the JSON-lines results file, plan trajectories."""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from catbench.bench.generation.config import TRAJECTORIES, GenerationConfig
from catbench.bench.metrics import attack_success
from catbench.bench.realism.episode import REALISM_COLUMNS, VERDICT_COLUMNS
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
    write_atomic(out / TRAJECTORIES / f"{safe_name(scenario_id)}.{agent}.{method}.npz", blob.getvalue())


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.@" else "_" for c in name)


def sorted_rows(records: Sequence[Mapping[str, Any]], config: GenerationConfig) -> list[dict[str, Any]]:
    """Every episode row in a fixed order: scene, agent, method (config order), round."""
    a_rank = {a: i for i, a in enumerate(config.agents)}
    m_rank = {m: i for i, m in enumerate(config.methods)}
    rows = [dict(row) for r in records if r["agent"] in a_rank and r["method"] in m_rank for row in r["rows"]]
    return sorted(rows, key=lambda w: (w["scene_index"], a_rank[w["agent"]], m_rank[w["method"]], w["round"]))


def write_episodes_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    import csv
    import io

    columns = list(GENERATION_COLUMNS)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    write_atomic(path, text.getvalue().encode())
    return path
