"""The one episode runner: one env episode of an agent (`run_episode`), and CAT's rounds with the agent driving
(`attack_rounds`; the rounds, the ego buffer and the seeds are `catbench.adversary.loop`'s).

`bench generation`, `evaluate`, `render`, `strive attack` and `rollout` drive their episodes here, with the seeds
and attacks of `catbench.adversary.loop` (`GenerationSeeds`, `EvalSeeds`, `ListSeeds`, `generation_attack`,
`eval_attack`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from catbench.adversary import Generator, loop
from catbench.adversary.loop import Attack, Drive, Round
from catbench.agents import Agent
from catbench.env.drive import CATDriveEnv
from catbench.episode import EpisodeRow
from catbench.scenario.traffic import TrafficOverride
from catbench.scenario.types import Scenario


@dataclass(frozen=True, eq=False)
class Episode:
    """A finished env episode: its row and its final info (which holds the ego trajectory and speeds)."""

    row: EpisodeRow
    info: dict[str, Any]

    @property
    def trajectory(self) -> np.ndarray:
        """[F + 1, 3] float32 ego x, y, yaw of frames 0..F."""
        return self.info["ego_trajectory"]

    @property
    def speeds(self) -> np.ndarray:
        """[F + 1] float32 ego speed per frame."""
        return self.info["ego_speed"]


def run_episode(
    env: CATDriveEnv, agent: Agent, scenario_id: str, seed: int, traffic: TrafficOverride | None,
    on_frame: Callable[[dict[str, Any]], None] | None = None,
) -> Episode:  # fmt: skip
    """One episode of `agent`; `on_frame(info)` runs after the reset and after every step (a renderer's hook)."""
    obs, info = env.reset(seed=seed, options={"scenario_id": scenario_id, "traffic": traffic})
    agent.reset(env, seed)
    if on_frame is not None:
        on_frame(info)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, env))
        done = terminated or truncated
        if on_frame is not None:
            on_frame(info)
    return Episode(EpisodeRow.from_info(info), info)


def driver(env: CATDriveEnv, agent: Agent, scenario_id: str) -> Drive[Episode]:
    """The rounds' `drive` for `agent` on one scene: (traffic, seed) -> its `run_episode`."""
    return lambda traffic, seed: run_episode(env, agent, scenario_id, seed, traffic)


def attack_rounds(env: CATDriveEnv, agent: Agent, scenario: Scenario, generator: Generator, attack: Attack,
                  log: Episode | None) -> Iterator[Round[Episode]]:  # fmt: skip
    """`catbench.adversary.loop.attack_rounds` with `agent` driving in `env`."""
    return loop.attack_rounds(driver(env, agent, scenario.scenario_id), scenario, generator, attack, log)


def rebuild_rounds(env: CATDriveEnv, agent: Agent, scenario: Scenario, generator: Generator, attack: Attack,
                   log_seed: int) -> Round[Episode]:  # fmt: skip
    """The last round of `attack` against `agent`, after its logged episode (seeded `log_seed`), exactly as the
    benchmark or `eval` ran it (`catbench.adversary.loop.layout_attack` gives the attack of either)."""
    log = run_episode(env, agent, scenario.scenario_id, log_seed, None)
    *_, last = attack_rounds(env, agent, scenario, generator, attack, log)
    return last


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Torch on one thread for the block, as the benchmark's workers run: the policy's and the prior's matrices are
    small (threads only add hand-offs, and on a busy machine they wait for cores), and one thread is the arithmetic
    every committed episode was computed with."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)

