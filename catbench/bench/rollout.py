"""Run an agent over a bank split: one episode per scene, seeded, logged traffic unless a provider is given.

Seeds are the benchmark's (`catbench.adversary.loop.GenerationSeeds` of the scene, the agent's name and a method):
a scene's logged-traffic episode is seeded as `bench generation`'s logged episode of that agent, so `rollout`,
`eval`'s log replay and generation's `raw` drive the same episode; a seed does not depend on the scene order or
`limit`. The torch arithmetic is the benchmark's too (one thread, `one_torch_thread`).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catbench.adversary import Generator
from catbench.adversary.loop import GenerationSeeds, generation_attack
from catbench.agents import Agent, get_agent
from catbench.bench.metrics import summarize
from catbench.bench.runner import attack_rounds, one_torch_thread, run_episode
from catbench.env.drive import CATDriveEnv, DriveConfig, TrafficProvider
from catbench.episode import ROW_COLUMNS, EpisodeRow
from catbench.errors import CatbenchError
from catbench.io import write_atomic
from catbench.scenario.bank import Bank


@dataclass(frozen=True)
class RolloutResult:
    """Rows (one per scene, in bank order; none for a scene in `skipped`) and their summary
    (`catbench.bench.metrics.summarize`)."""

    agent: str
    split: str | None
    seed: int
    rows: tuple[EpisodeRow, ...]
    summary: dict[str, float | int]
    skipped: tuple[str, ...] = ()


def rollout(
    agent: str | Agent,
    bank: Bank,
    split: str | None = "test",
    seed: int = 0,
    limit: int | None = None,
    scenario_ids: Sequence[str] | None = None,
    config: DriveConfig | Mapping[str, Any] | None = None,
    traffic_provider: Generator | TrafficProvider | None = None,
    progress: bool | Callable[[int], None] = False,
) -> RolloutResult:
    """Run `agent` (an `Agent` or a registry name) once on every scene of `split` (or on `scenario_ids`), at most
    `limit` scenes. `progress`: a tqdm bar on stderr, or a callback called with 1 after each scene.

    `traffic_provider`: None drives the logged traffic. A `Generator` runs CAT's loop on each scene as `bench
    generation` runs a one-round method (CAT with `n_ego=1`: `cat1`): the logged-traffic episode, then the
    generator's plan against that rollout, seeds keyed by the generator's name; the row is the attacked episode's,
    and a scene the generator cannot attack is listed in `skipped`. Any other provider, `(scenario, rng) ->
    TrafficOverride | None`, gives each scene's traffic from the round's generator rng."""
    if isinstance(agent, str):
        agent = get_agent(agent)
    ids = list(scenario_ids) if scenario_ids is not None else bank.ids(split)
    if limit is not None:
        ids = ids[: max(limit, 0)]
    rows: list[EpisodeRow] = []
    skipped: list[str] = []
    if ids:
        env = CATDriveEnv(bank, split=None, config=config, ego_control=agent.ego_control, scenario_ids=ids)
        bar = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=len(ids), desc=f"{agent.name or 'agent'} rollout", unit="scene", leave=False)
        with one_torch_thread():
            for scenario_id in ids:
                try:
                    rows.append(_scene_row(env, agent, scenario_id, seed, traffic_provider))
                except CatbenchError as err:
                    skipped.append(f"{scenario_id}: {err}")
                if bar is not None:
                    bar.update(1)
                elif callable(progress):
                    progress(1)
        if bar is not None:
            bar.close()
        env.close()
    return RolloutResult(agent.name, split, seed, tuple(rows), summarize(rows), tuple(skipped))


def _scene_row(env: CATDriveEnv, agent: Agent, scenario_id: str, seed: int,
               provider: Generator | TrafficProvider | None) -> EpisodeRow:  # fmt: skip
    """One scene's row under `rollout`'s rules (its docstring)."""
    method = str(getattr(provider, "name", "provider"))
    seeds = GenerationSeeds(seed, scenario_id, agent.name, method)
    if provider is None:
        return run_episode(env, agent, scenario_id, seeds.log(), None).row
    scenario = env.load_scenario(scenario_id)
    if isinstance(provider, Generator):
        log = run_episode(env, agent, scenario_id, seeds.log(), None)
        attack = generation_attack(seed, scenario_id, agent.name, method, 1)
        (attacked,) = attack_rounds(env, agent, scenario, provider, attack, log)
        return attacked.episode.row
    rng, episode_seed = seeds.round(1)
    return run_episode(env, agent, scenario_id, episode_seed, provider(scenario, rng)).row


def write_rows_csv(rows: Sequence[EpisodeRow], path: str | Path) -> Path:
    """Write rows as CSV (columns `ROW_COLUMNS`), atomically: a temporary sibling renamed into place."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=ROW_COLUMNS)
    writer.writeheader()
    for row in rows:
        writer.writerow(row.as_record())
    return write_atomic(path, text.getvalue())
