"""The attack protocol, written once: drive the log, then generate -> drive -> add to the ego buffer -> next round.

`bench generation` (each method of each scene and agent), `evaluate` (the safety-critical setting), `render`
(the episode either of them judged) and `strive attack` all run `attack_rounds`, which differ only by their
`Attack`: its seeds, its rounds, its buffer and two rules.

- The ego buffer keeps the last `buffer_size` rollouts; before every round the latest new rollout joins it. With
  `hold_short` (eval) a rollout shorter than 1 s is held at its last pose (`held_rollout`), otherwise it is dropped
  (`EgoRolloutBuffer.add_episode`). The first round attacks the logged-traffic episode, or the logged SDC path.
- With `log_when_unchanged` (the benchmark) a plan that changes nothing (`raw`) is not driven: its episode is the
  logged one, seed included.
- `generate` is timed here, and only here (wall and CPU seconds).

Seeds, one derivation (`catbench.adversary.seeds.seed_sequence`) in three key layouts, kept as published:
- `GenerationSeeds` (`bench generation`, `render`): `SeedSequence(seed, spawn_key=(crc32(scene), crc32(agent),
  crc32(method), round))` spawned into (generator rng, episode seed); the logged episode is method "log", round 0.
- `EvalSeeds` (`eval`, `render --protocol eval`): `SeedSequence(seed, spawn_key=(crc32(scene),))` spawned into
  (log episode, generator rng, safety-critical episode); round r > 1 keys (crc32(scene), r).
- `ListSeeds` (`strive attack`): the generator rng from `SeedSequence([seed, scene index, method index])`, every
  episode seeded with `seed`.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from catbench.adversary import AdversarialPlan, EgoRolloutBuffer
from catbench.adversary.buffer import held_rollout
from catbench.adversary.seeds import episode_seed, seed_sequence
from catbench.agents import Agent
from catbench.bench.metrics import EpisodeRow
from catbench.env.drive import CATDriveEnv
from catbench.scenario.traffic import TrafficOverride
from catbench.scenario.types import Scenario, ScenarioError

BUFFER_SIZE = 5
"""Rollouts kept per scene by the benchmark (the paper's N = 5)."""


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


class RoundSeeds(Protocol):
    """The seeds of one attacked scene: the logged episode's, and per round the generator rng and episode seed."""

    def log(self) -> int: ...

    def round(self, index: int) -> tuple[np.random.Generator, int]: ...


@dataclass(frozen=True)
class GenerationSeeds:
    """`bench generation`'s seeds of one (scene, agent, method); see the module docstring."""

    seed: int
    scenario_id: str
    agent: str
    method: str

    def log(self) -> int:
        return unit_seeds(self.seed, self.scenario_id, self.agent, "log", 0)[1]

    def round(self, index: int) -> tuple[np.random.Generator, int]:
        return unit_seeds(self.seed, self.scenario_id, self.agent, self.method, index)


def unit_seeds(seed: int, scene_id: str, agent: str, method: str, round_: int) -> tuple[np.random.Generator, int]:
    """(generator rng, episode seed) of one round of one (scene, agent, method); round 0 is the logged rollout."""
    gen_ss, episode_ss = seed_sequence(seed, scene_id, agent, method, round_).spawn(2)
    return np.random.default_rng(gen_ss), episode_seed(episode_ss)


@dataclass(frozen=True)
class EvalSeeds:
    """`evaluate`'s seeds of one scene; see the module docstring."""

    seed: int
    scenario_id: str

    def log(self) -> int:
        return scene_seeds(self.seed, self.scenario_id)[0]

    def round(self, index: int) -> tuple[np.random.Generator, int]:
        _, rng, sc_seed = scene_seeds(self.seed, self.scenario_id, index)
        return rng, sc_seed


def scene_seeds(seed: int, scenario_id: str, round_: int = 1) -> tuple[int, np.random.Generator, int]:
    """(log-replay episode seed, generator rng, safety-critical episode seed) of one scene and attack round."""
    keys = (scenario_id,) if round_ == 1 else (scenario_id, int(round_))
    log_ss, gen_ss, sc_ss = seed_sequence(seed, *keys).spawn(3)
    return episode_seed(log_ss), np.random.default_rng(gen_ss), episode_seed(sc_ss)


@dataclass(frozen=True)
class ListSeeds:
    """`strive attack`'s seeds: the generator rng from `SeedSequence(list(root))`, every episode seeded `episode`."""

    root: Sequence[int]
    episode: int

    def log(self) -> int:
        return self.episode

    def round(self, index: int) -> tuple[np.random.Generator, int]:
        return np.random.default_rng(seed_sequence(list(self.root))), self.episode


@dataclass(frozen=True)
class Attack:
    """How one scene is attacked: seeds, rounds, the ego buffer's size and the two rules of the module docstring."""

    seeds: RoundSeeds
    rounds: int
    buffer_size: int = BUFFER_SIZE
    hold_short: bool = False
    log_when_unchanged: bool = True


def generation_attack(seed: int, scenario_id: str, agent: str, method: str, rounds: int) -> Attack:
    """A benchmark method's attack (`bench generation`, `render`)."""
    return Attack(GenerationSeeds(seed, scenario_id, agent, method), rounds)


def eval_attack(seed: int, scenario_id: str, rounds: int = 1) -> Attack:
    """The safety-critical setting's attack (`eval`): a buffer of `rounds`, short rollouts held, every plan driven."""
    return Attack(EvalSeeds(seed, scenario_id), rounds, rounds, hold_short=True, log_when_unchanged=False)


@dataclass(frozen=True, eq=False)
class Round:
    """One attack round.

    Attributes:
      index: 1..rounds.
      plan: the generator's plan.
      traffic: what the episode played (None: the log, for an unchanged plan under `log_when_unchanged`).
      seed: the episode's seed.
      episode: the episode driven against the plan.
      n_buffered: rollouts in the buffer the plan attacked.
      attacked_frames: driven frames of the rollout added before this round (held rollouts only; else -1).
      gen_time_s, gen_cpu_s: wall and CPU seconds of the `generate` call.
    """

    index: int
    plan: AdversarialPlan
    traffic: TrafficOverride | None
    seed: int
    episode: Episode
    n_buffered: int
    attacked_frames: int
    gen_time_s: float
    gen_cpu_s: float


def attack_rounds(
    env: CATDriveEnv, agent: Agent, scenario: Scenario, generator: Any, attack: Attack, log: Episode | None
) -> Iterator[Round]:
    """Yield `attack.rounds` rounds against `agent`; `log` is the logged-traffic episode (seeded `seeds.log()`)
    the first round attacks, or None to attack the logged SDC path (`ScenarioError` when it is under 1 s)."""
    sid = scenario.scenario_id
    buffer = EgoRolloutBuffer(attack.buffer_size)
    if log is None and not buffer.seed_with_log(scenario):
        raise ScenarioError(f"{sid}: the logged SDC path is too short to attack")
    latest, frames = (None if log is None else log.trajectory), -1
    for index in range(1, attack.rounds + 1):
        if latest is not None and attack.hold_short:
            rollout, frames = held_rollout(latest)
            buffer.add_rollout(sid, rollout)
        elif latest is not None:
            buffer.add_episode(sid, latest)
        rng, seed = attack.seeds.round(index)
        n_buffered = buffer.count(sid)
        plan, gen_time_s, gen_cpu_s = timed_generate(generator, scenario, buffer, rng)
        if attack.log_when_unchanged and plan.extra.get("unchanged") is True and log is not None:
            yield Round(index, plan, None, attack.seeds.log(), log, n_buffered, frames, gen_time_s, gen_cpu_s)
            latest = None
            continue
        traffic = plan.to_traffic(scenario)
        episode = run_episode(env, agent, sid, seed, traffic)
        yield Round(index, plan, traffic, seed, episode, n_buffered, frames, gen_time_s, gen_cpu_s)
        latest = episode.trajectory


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


def timed_generate(generator: Any, scenario: Scenario, buffer: EgoRolloutBuffer | None,
                   rng: np.random.Generator) -> tuple[AdversarialPlan, float, float]:  # fmt: skip
    """(plan, wall s, CPU s) of one `generate` call: the one timing of a generator (prior inference included)."""
    start, cpu_start = time.perf_counter(), time.process_time()
    plan = generator.generate(scenario, buffer, rng)
    return plan, time.perf_counter() - start, time.process_time() - cpu_start


__all__ = [
    "BUFFER_SIZE",
    "Attack",
    "Episode",
    "EvalSeeds",
    "GenerationSeeds",
    "ListSeeds",
    "Round",
    "RoundSeeds",
    "attack_rounds",
    "eval_attack",
    "one_torch_thread",
    "generation_attack",
    "run_episode",
    "scene_seeds",
    "timed_generate",
    "unit_seeds",
]
