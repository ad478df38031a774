"""CAT's loop, written once (Algorithm 1): the seeds, the per-scene ego buffer and its update, and the rounds.

Every user of the loop runs this module: `bench generation` (each method of each scene and agent), `eval` (the
safety-critical setting), `render` (the episode either of them judged), `strive attack` and `rollout` through
`attack_rounds`, which differ only by their `Attack` (seeds, rounds and two rules); the adversarial training
pipelines (`catbench.train.pipelines`) through one long-lived `AttackLoop`, which the env asks for traffic at
reset and a Stable-Baselines3 callback (`catbench.train.callbacks`) feeds with every finished training episode.

The ego buffer (`AttackLoop.observe`) keeps the last `buffer_size` rollouts of each scene. A scene's buffer starts
with `log_copies` copies of the logged SDC path (training: N copies, the release; `attack_rounds` without a logged
episode: one), or with the agent's logged-traffic rollout. With `hold_short` (eval) a rollout shorter than 1 s is
held at its last pose (`held_rollout`), otherwise it is dropped (`EgoRolloutBuffer.add_episode`).

The rounds (`attack_rounds`): before every round the latest new rollout joins the buffer; the first round attacks
the logged-traffic episode, or the logged SDC path. With `log_when_unchanged` (the benchmark) a plan that changes
nothing (`raw`) is not driven: its episode is the logged one, seed included. `generate` is timed here, and only
here (wall and CPU seconds). Driving is the caller's (`catbench.bench.runner.run_episode`), so this stage needs
no simulator.

Seeds, one derivation, `SeedSequence(root, spawn_key=keys)` (`seed_sequence`: a name key enters as its CRC-32, a
number as itself, so a seed depends on what it is for, never on the order of a loop or a `limit`), in four key
layouts, kept as published:
- `GenerationSeeds` (`bench generation`, `render`, `rollout`): `SeedSequence(seed, spawn_key=(crc32(scene),
  crc32(agent), crc32(method), round))` spawned into (generator rng, episode seed); the logged episode is method
  "log", round 0.
- `EvalSeeds` (`eval`, `render --protocol eval`): `SeedSequence(seed, spawn_key=(crc32(scene),))` spawned into
  (log episode, generator rng, safety-critical episode); round r > 1 keys (crc32(scene), r).
- `ListSeeds` (`strive attack`): the generator rng from `SeedSequence([seed, scene index, method index])`, every
  episode seeded with `seed`.
- `open_loop_rng` (the `open_loop` training pipeline's fixed plans): `SeedSequence(0, spawn_key=(crc32(scene),))`.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, Protocol, TypeVar

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, held_rollout
from catbench.adversary.plan import AdversarialPlan
from catbench.adversary.registry import Generator
from catbench.errors import CatbenchError
from catbench.scenario.traffic import TrafficOverride
from catbench.scenario.types import Scenario

BUFFER_SIZE = 5
"""Rollouts kept per scene by the benchmark (the paper's N = 5)."""


# ---------------------------------------------------------------------------------------------------- the seeds
def seed_key(key: str | int) -> int:
    """A spawn-key entry: the CRC-32 of a name, a number as it is."""
    return zlib.crc32(key.encode()) if isinstance(key, str) else int(key)


def seed_sequence(root: int | Sequence[int], *keys: str | int) -> np.random.SeedSequence:
    """`SeedSequence(root, spawn_key=keys)` with `seed_key` entries (no keys: the root alone)."""
    return np.random.SeedSequence(root, spawn_key=tuple(seed_key(k) for k in keys))


def episode_seed(ss: np.random.SeedSequence) -> int:
    """An env episode seed (a non-negative 31-bit int) from a seed sequence."""
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


class RoundSeeds(Protocol):
    """The seeds of one attacked scene: the logged episode's, and per round the generator rng and episode seed."""

    def log(self) -> int: ...

    def round(self, index: int) -> tuple[np.random.Generator, int]: ...


def unit_seeds(seed: int, scene_id: str, agent: str, method: str, round_: int) -> tuple[np.random.Generator, int]:
    """(generator rng, episode seed) of one round of one (scene, agent, method); round 0 is the logged rollout."""
    gen_ss, episode_ss = seed_sequence(seed, scene_id, agent, method, round_).spawn(2)
    return np.random.default_rng(gen_ss), episode_seed(episode_ss)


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


def scene_seeds(seed: int, scenario_id: str, round_: int = 1) -> tuple[int, np.random.Generator, int]:
    """(log-replay episode seed, generator rng, safety-critical episode seed) of one scene and attack round."""
    keys = (scenario_id,) if round_ == 1 else (scenario_id, int(round_))
    log_ss, gen_ss, sc_ss = seed_sequence(seed, *keys).spawn(3)
    return episode_seed(log_ss), np.random.default_rng(gen_ss), episode_seed(sc_ss)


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


@dataclass(frozen=True)
class ListSeeds:
    """`strive attack`'s seeds: the generator rng from `SeedSequence(list(root))`, every episode seeded `episode`."""

    root: Sequence[int]
    episode: int

    def log(self) -> int:
        return self.episode

    def round(self, index: int) -> tuple[np.random.Generator, int]:
        return np.random.default_rng(seed_sequence(list(self.root))), self.episode


def open_loop_rng(scenario_id: str) -> np.random.Generator:
    """The open-loop training plans' rng of a scene: fixed, not the run's seed (the plans are computed once)."""
    return np.random.default_rng(seed_sequence(0, scenario_id))


# ------------------------------------------------------------------------------------ the ego buffer and its update
def timed_generate(generator: Generator, scenario: Scenario, buffer: EgoRolloutBuffer | None,
                   rng: np.random.Generator) -> tuple[AdversarialPlan, float, float]:  # fmt: skip
    """(plan, wall s, CPU s) of one `generate` call: the one timing of a generator (prior inference included)."""
    start, cpu_start = time.perf_counter(), time.process_time()
    plan = generator.generate(scenario, buffer, rng)
    return plan, time.perf_counter() - start, time.process_time() - cpu_start


class AttackLoop:
    """One generator and the ego buffer it attacks (Algorithm 1's rollouts of pi), per scene id.

    Also the env's traffic provider (`loop(scenario, rng)`: the plan against the scene's buffer, as traffic).
    `scenes` finds a scene `observe` meets before any attack (training: `bank.load`), to start its buffer first.
    `save` / `load` write and restore the buffer (training checkpoints it).
    """

    def __init__(self, generator: Generator, buffer_size: int = BUFFER_SIZE, log_copies: int = 0,
                 hold_short: bool = False, scenes: Callable[[str], Scenario] | None = None):  # fmt: skip
        self.generator = generator
        self.buffer = EgoRolloutBuffer(buffer_size)
        self.log_copies = int(log_copies)
        self.hold_short = hold_short
        self.scenes = scenes
        self._started: set[str] = set()

    def start(self, scenario: Scenario) -> bool:
        """The first time a scene is met, put `log_copies` copies of its logged SDC path in its (empty) buffer, so
        driven rollouts always follow them; True when the scene's buffer holds a rollout."""
        sid = scenario.scenario_id
        if sid not in self._started:
            self._started.add(sid)
            if self.log_copies and sid not in self.buffer:
                self.buffer.seed_with_log(scenario, copies=self.log_copies)
        return sid in self.buffer

    def observe(self, scenario_id: str, trajectory: np.ndarray, log_likelihood: float | None = None) -> int:
        """The ego-buffer update: add an episode's driven trajectory ([T, 3] x, y, yaw of frames 0..T-1) and its
        summed action log-likelihood; returns its driven frames when held (`hold_short`), else -1."""
        if scenario_id not in self._started and self.scenes is not None:
            self.start(self.scenes(scenario_id))
        if self.hold_short:
            rollout, frames = held_rollout(trajectory, log_likelihood)
            self.buffer.add_rollout(scenario_id, rollout)
            return frames
        self.buffer.add_episode(scenario_id, trajectory, log_likelihood)
        return -1

    def plan(self, scenario: Scenario, rng: np.random.Generator) -> tuple[AdversarialPlan, float, float]:
        """(plan, wall s, CPU s): the generator against the scene's buffer."""
        return timed_generate(self.generator, scenario, self.buffer, rng)

    def __call__(self, scenario: Scenario, rng: np.random.Generator) -> TrafficOverride:
        self.start(scenario)
        return self.plan(scenario, rng)[0].to_traffic(scenario)

    def save(self, path: Path) -> None:
        self.buffer.save(path)

    def load(self, path: Path) -> None:
        """Restore the buffer saved by `save`; its scenes count as started (they are not seeded again)."""
        self.buffer = EgoRolloutBuffer.load(path)
        self._started = set(self.buffer.scenario_ids())


# ------------------------------------------------------------------------------------------------------ the rounds
class DrivenEpisode(Protocol):
    """What the rounds read of a driven episode: the ego's x, y, yaw of frames 0..F."""

    @property
    def trajectory(self) -> np.ndarray: ...


E = TypeVar("E", bound=DrivenEpisode)
Drive = Callable[[TrafficOverride, int], E]
"""(traffic, episode seed) -> the episode the agent drove against it."""


@dataclass(frozen=True)
class Attack:
    """How one scene is attacked: seeds, rounds, the ego buffer's size and the two rules of the module docstring."""

    seeds: RoundSeeds
    rounds: int
    buffer_size: int = BUFFER_SIZE
    hold_short: bool = False
    log_when_unchanged: bool = True


def generation_attack(seed: int, scenario_id: str, agent: str, method: str, rounds: int) -> Attack:
    """A benchmark method's attack (`bench generation`, `render`, `rollout`)."""
    return Attack(GenerationSeeds(seed, scenario_id, agent, method), rounds)


def eval_attack(seed: int, scenario_id: str, rounds: int = 1) -> Attack:
    """The safety-critical setting's attack (`eval`): a buffer of `rounds`, short rollouts held, every plan driven."""
    return Attack(EvalSeeds(seed, scenario_id), rounds, rounds, hold_short=True, log_when_unchanged=False)


SEED_LAYOUTS = ("generation", "eval")
"""Whose seeds an episode was run with: `bench generation`'s (per agent and method) or `eval`'s (per scene)."""


def layout_log_seed(layout: str, seed: int, scenario_id: str, agent: str) -> int:
    """The logged-traffic episode's seed in `layout` (`SEED_LAYOUTS`): what a video or a re-check rebuilds."""
    if layout == "eval":
        return EvalSeeds(seed, scenario_id).log()
    return unit_seeds(seed, scenario_id, agent, "log", 0)[1]


def layout_attack(layout: str, seed: int, scenario_id: str, agent: str, method: str, rounds: int) -> Attack:
    """A method's attack in `layout`: `eval`'s safety-critical one (one round) or the benchmark method's."""
    return eval_attack(seed, scenario_id) if layout == "eval" else generation_attack(seed, scenario_id, agent, method,
                                                                                     rounds)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Round(Generic[E]):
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
    episode: E
    n_buffered: int
    attacked_frames: int
    gen_time_s: float
    gen_cpu_s: float


def attack_rounds(drive: Drive[E], scenario: Scenario, generator: Generator, attack: Attack,
                  log: E | None) -> Iterator[Round[E]]:  # fmt: skip
    """Yield `attack.rounds` rounds of `generator` against the agent `drive` drives; `log` is the logged-traffic
    episode (seeded `attack.seeds.log()`) the first round attacks, or None to attack the logged SDC path
    (`CatbenchError` when it is under 1 s)."""
    sid = scenario.scenario_id
    loop = AttackLoop(generator, attack.buffer_size, log_copies=int(log is None), hold_short=attack.hold_short)
    if log is None and not loop.start(scenario):
        raise CatbenchError(f"{sid}: the logged SDC path is too short to attack")
    latest, frames = (None if log is None else log.trajectory), -1
    for index in range(1, attack.rounds + 1):
        if latest is not None:
            frames = loop.observe(sid, latest)
        rng, seed = attack.seeds.round(index)
        n_buffered = loop.buffer.count(sid)
        plan, gen_time_s, gen_cpu_s = loop.plan(scenario, rng)
        if attack.log_when_unchanged and plan.extra.get("unchanged") is True and log is not None:
            yield Round(index, plan, None, attack.seeds.log(), log, n_buffered, frames, gen_time_s, gen_cpu_s)
            latest = None
            continue
        traffic = plan.to_traffic(scenario)
        episode = drive(traffic, seed)
        yield Round(index, plan, traffic, seed, episode, n_buffered, frames, gen_time_s, gen_cpu_s)
        latest = episode.trajectory


__all__ = [
    "BUFFER_SIZE",
    "Attack",
    "AttackLoop",
    "Drive",
    "DrivenEpisode",
    "EvalSeeds",
    "GenerationSeeds",
    "ListSeeds",
    "Round",
    "RoundSeeds",
    "attack_rounds",
    "episode_seed",
    "eval_attack",
    "generation_attack",
    "open_loop_rng",
    "scene_seeds",
    "seed_key",
    "seed_sequence",
    "timed_generate",
    "unit_seeds",
]
