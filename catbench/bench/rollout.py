"""Run an agent over a bank split: one episode per scene, seeded, logged traffic unless a provider is given.

Episode i of a run gets seed `episode_seeds(seed, n)[i]`, drawn from `np.random.default_rng(seed)`, so a run with
`limit` scenes repeats the first `limit` episodes of the full run exactly, and the same seed gives the same rows.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catbench.agents import Agent, get_agent
from catbench.bench.metrics import ROW_COLUMNS, EpisodeRow, summarize
from catbench.bench.protocol import run_episode
from catbench.env.drive import CATDriveEnv, DriveConfig, TrafficProvider
from catbench.io import write_atomic
from catbench.scenario.bank import Bank


@dataclass(frozen=True)
class RolloutResult:
    """Rows (one per scene, in bank order) and their summary (`catbench.bench.metrics.summarize`)."""

    agent: str
    split: str | None
    seed: int
    rows: tuple[EpisodeRow, ...]
    summary: dict[str, float | int]


def episode_seeds(seed: int, n: int) -> list[int]:
    """Per-episode seeds: the first n draws of `default_rng(seed)` (a prefix of every longer run's seeds)."""
    return [int(s) for s in np.random.default_rng(seed).integers(0, 2**31 - 1, size=n)]


def rollout(
    agent: str | Agent,
    bank: Bank,
    split: str | None = "test",
    seed: int = 0,
    limit: int | None = None,
    scenario_ids: Sequence[str] | None = None,
    config: DriveConfig | Mapping[str, Any] | None = None,
    traffic_provider: TrafficProvider | None = None,
    progress: bool | Callable[[int], None] = False,
) -> RolloutResult:
    """Run `agent` (an `Agent` or a registry name) once on every scene of `split` (or on `scenario_ids`), at most
    `limit` scenes, with logged traffic unless `traffic_provider` is given. `progress`: a tqdm bar on stderr, or
    a callback called with 1 after each episode."""
    if isinstance(agent, str):
        agent = get_agent(agent)
    ids = list(scenario_ids) if scenario_ids is not None else bank.ids(split)
    if limit is not None:
        ids = ids[: max(limit, 0)]
    seeds = episode_seeds(seed, len(ids))
    rows: list[EpisodeRow] = []
    if ids:
        env = CATDriveEnv(
            bank, split=None, config=config, ego_control=agent.ego_control, traffic_provider=traffic_provider,
            scenario_ids=ids,
        )  # fmt: skip
        bar = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=len(ids), desc=f"{agent.name or 'agent'} rollout", unit="scene", leave=False)
        for scenario_id, episode_seed in zip(ids, seeds, strict=True):
            rows.append(run_episode(env, agent, scenario_id, episode_seed, None).row)
            if bar is not None:
                bar.update(1)
            elif callable(progress):
                progress(1)
        if bar is not None:
            bar.close()
        env.close()
    return RolloutResult(agent.name, split, seed, tuple(rows), summarize(rows))


def write_rows_csv(rows: Sequence[EpisodeRow], path: str | Path) -> Path:
    """Write rows as CSV (columns `ROW_COLUMNS`), atomically: a temporary sibling renamed into place."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=ROW_COLUMNS)
    writer.writeheader()
    for row in rows:
        writer.writerow(row.as_record())
    return write_atomic(path, text.getvalue())
