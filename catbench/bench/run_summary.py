"""What `python -m catbench run` reports beside the generation benchmark, computed here rather than in the CLI: the
bank's overview, the agents' logged-traffic rollouts (the `raw` episodes), the shipped policies in `eval`'s two
settings (a small Table 2), which default agents / methods can run, and how much of a resumed run is kept."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank
from catbench.scenario.types import AgentType

SHIPPED_POLICIES = ("pretrained", "closed_loop")
"""The trained agents `run` evaluates in both settings of `eval`, where their weights exist."""


def bank_overview(bank: Bank) -> dict[str, object]:
    """Splits, agents per type, map features, skipped files and duplicate scene ids of a bank."""
    agents = np.zeros(len(AgentType), np.int64)
    features = 0
    for scenario in bank.scenarios():
        agents += np.bincount(scenario.agent_type, minlength=len(AgentType))
        features += scenario.road_map.n_features
    info = bank.info()
    return {
        "splits": info["splits"],
        "agents": {t.name.lower(): int(agents[t]) for t in AgentType},
        "map_features": features,
        "skipped": len(info["skipped"]),
        "duplicates": len(info["duplicates"]),
    }


def raw_rollout_summaries(rows: Sequence[dict], agents: Sequence[str]) -> dict[str, dict]:
    """Each agent's rollout summary (`catbench.bench.metrics.summarize`) over its `raw` episode rows, as `rollout`
    reports it."""
    from catbench.bench.metrics import summarize
    from catbench.episode import from_records

    return {agent: summarize(from_records([r for r in rows if r["method"] == "raw" and r["agent"] == agent]))
            for agent in agents}  # fmt: skip


def drop_unavailable(config, agents: bool, methods: bool):
    """The config without the default agents / methods whose weights do not load, and a note for each dropped
    (an untrained checkout still runs the rest); raises when no agent is left."""
    from catbench.bench.generation import check_available

    notes, keep_agents, keep_methods = [], list(config.agents), list(config.methods)
    if agents:
        for agent in config.agents:
            try:
                check_available(dataclasses.replace(config, agents=(agent,), methods=("raw",)))
            except CatbenchError as err:
                keep_agents.remove(agent)
                notes.append(f"skipped {err}")
    if methods:
        for method in config.methods:
            try:
                check_available(dataclasses.replace(config, agents=("replay",), methods=(method,)))
            except CatbenchError as err:
                keep_methods.remove(method)
                notes.append(f"skipped method {method!r}: {err}")
    if not keep_agents:
        raise CatbenchError("; ".join(notes))
    return dataclasses.replace(config, agents=tuple(keep_agents), methods=tuple(keep_methods)), notes


def kept_results(out: Path, config, scenario_ids: Sequence[str]) -> tuple[int, int]:
    """(results already in `out` that this run keeps, results it needs): a resumed run reruns only the rest."""
    from catbench.bench.generation.config import RESULTS
    from catbench.bench.generation.records import iter_records

    wanted = {(sid, m, a) for sid in scenario_ids for a in config.agents for m in config.methods}
    done = {(r["scene_id"], r["method"], r["agent"]) for _, r in iter_records(out / RESULTS)}
    return len(wanted & done), len(wanted)


def shipped_policy_summaries(
    bank: Bank, split: str, seed: int, limit: int | None
) -> tuple[dict[str, dict], int, list[str]]:
    """`eval`'s summary of each of `SHIPPED_POLICIES` whose weights load, the number of scenes, and a note for each
    that does not (a checkout without that agent's weights)."""
    from catbench.agents import get_agent
    from catbench.bench.evaluate import evaluate

    summaries, n_scenes, notes = {}, 0, []
    for name in SHIPPED_POLICIES:
        try:
            agent = get_agent(name)
        except (ValueError, FileNotFoundError, CatbenchError) as err:
            notes.append(f"policy {name!r} not evaluated: {err}")
            continue
        result = evaluate(agent, bank, split, seed=seed, limit=limit)
        summaries[name] = result.summary
        n_scenes = len({e["scenario_id"] for e in result.episodes})
    return summaries, n_scenes, notes
