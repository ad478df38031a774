"""Training pipelines by name: what traffic each training episode meets (the paper's Table 2).

A pipeline turns a `PipelineContext` (bank, seed, total steps, a live step counter, its options) into the env's
`traffic_provider`: None drives every episode against the logged traffic (`replay`, the pretrained agent's
pipeline). The adversarial pipelines make an episode adversarial with probability p(t) = min(1.8 t / T, 0.9) at env
step t of T (the release's schedule, docs/paper_vs_release.md "Training loop": 0 -> 0.9 over the first half, then
flat), drawn from the rng the env passes at reset, so the schedule is seeded with the run:
- `rule`: the rule-based generator against the scene's latest training rollout (the logged path until it has one);
- `open_loop`: CAT against the logged ego path, computed once per train scene before training and then fixed
  (cached on disk, keyed by the bank's sha256, the prior weights' sha256 and the generator options);
- `closed_loop`: CAT (N = 5) against the scene's `EgoRolloutBuffer`, seeded with five copies of the logged path
  (the release) and updated after every finished training episode with the driven trajectory and its summed
  action log-likelihood under the exploration noise (`info["action_log_likelihood"]`, clip-aware; NaN for warm-up
  episodes of uniformly random actions). Rollouts under 10 steps are dropped by the buffer. Option
  `ego_weighting`: "uniform" (default, the release) or "policy" (the paper).
`rule` and `closed_loop` run CAT's loop (`catbench.adversary.loop.AttackLoop`, the benchmark's code): the env asks
it for traffic at reset, and a Stable-Baselines3 callback the pipeline adds to `context.callbacks`
(`catbench.train.callbacks.EgoBufferCallback`) feeds it every finished training episode. A pipeline with state
(the ego buffers) registers it in `context.state`, which the trainer saves with every checkpoint and restores on
resume.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from catbench.adversary.cat import CATGenerator
from catbench.adversary.loop import open_loop_rng
from catbench.adversary.registry import Generator
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError
from catbench.io import file_sha256
from catbench.registry import Entry, Registry
from catbench.scenario.bank import Bank
from catbench.scenario.traffic import AgentFuture, TrafficOverride
from catbench.scenario.types import Scenario

if TYPE_CHECKING:  # the env (MuJoCo) and SB3 (torch) are imported where training runs, not by `train --help`
    from stable_baselines3.common.callbacks import BaseCallback

    from catbench.env.drive import TrafficProvider

ADVERSARIAL_RAMP = 1.8
"""p(t) = min(ADVERSARIAL_RAMP * t / T, ADVERSARIAL_MAX): 0.9 reached at half the run (the release)."""
ADVERSARIAL_MAX = 0.9
CLOSED_LOOP_N = 5
"""Rollouts per scene in the closed-loop buffer, and the logged copies that seed it (the release's N = 5)."""
OPEN_LOOP_FORMAT = "catbench-open-loop/1"


@dataclass
class TrainProgress:
    """Env steps taken so far in the run (updated by the trainer before every env step)."""

    num_timesteps: int = 0


class PipelineState(Protocol):
    """State a pipeline keeps across episodes, saved with every checkpoint and restored on resume."""

    def save(self, path: Path) -> None: ...

    def load(self, path: Path) -> None: ...


@dataclass(frozen=True)
class PipelineContext:
    """What a pipeline may read: the bank, the run's seed and length, its live progress, its options, the
    Stable-Baselines3 callbacks the trainer adds to every `model.learn` (a pipeline hears its episodes there), and
    the state the trainer checkpoints (name -> state)."""

    bank: Bank
    seed: int
    total_steps: int
    progress: TrainProgress = field(default_factory=TrainProgress)
    callbacks: list[BaseCallback] = field(default_factory=list)
    options: Mapping[str, Any] = field(default_factory=dict)
    state: dict[str, PipelineState] = field(default_factory=dict)


@dataclass(frozen=True)
class Pipeline(Entry):
    """A named way to train: a `catbench.registry.Entry` whose factory is context -> the env's traffic provider
    (None: logged traffic), whose options are those the pipeline accepts with their defaults, and whose label
    names it in the sweep's tables."""

    @property
    def make_traffic_provider(self) -> Callable[[PipelineContext], TrafficProvider | None]:
        return self.load()

    def resolve_options(self, options: Mapping[str, Any] | None) -> dict[str, Any]:
        """The defaults updated with `options`; an unknown option raises naming it and the known ones."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            known = ", ".join(sorted(self.options)) or "none"
            raise CatbenchError(f"pipeline {self.name!r}: unknown option(s) {', '.join(unknown)}; known: {known}")
        return {**self.options, **options}


PIPELINES: Registry[Pipeline] = Registry("pipeline")
"""Pipelines by name; add with `register_pipeline`."""


def register_pipeline(pipeline: Pipeline) -> Pipeline:
    return PIPELINES.register(pipeline)


def pipeline_names() -> list[str]:
    return sorted(PIPELINES)


def get_pipeline(name: str) -> Pipeline:
    return PIPELINES.entry(name)


def adversarial_probability(step: int, total_steps: int) -> float:
    """p(t) = min(1.8 t / T, 0.9): the chance that the episode starting at env step t is adversarial."""
    if total_steps < 1:
        raise ValueError(f"total_steps must be >= 1, got {total_steps}")
    return min(ADVERSARIAL_RAMP * max(step, 0) / total_steps, ADVERSARIAL_MAX)


class AdversarialProvider:
    """The env's traffic provider for the adversarial pipelines: at each reset one uniform draw from the env's rng
    decides (p(t)) whether the episode is adversarial; then `attack(scenario, rng)` gives its traffic."""

    def __init__(self, context: PipelineContext, attack: Callable[[Scenario, np.random.Generator], Any]):
        self.context = context
        self.attack = attack
        self.n_adversarial = 0
        self.n_failed = 0

    def __call__(self, scenario: Scenario, rng: np.random.Generator) -> TrafficOverride | None:
        p = adversarial_probability(self.context.progress.num_timesteps, self.context.total_steps)
        if rng.random() >= p:
            return None
        try:
            traffic = self.attack(scenario, rng)
        except CatbenchError:  # a scene the generator cannot attack trains on its log
            self.n_failed += 1
            return None
        self.n_adversarial += traffic is not None
        return traffic


def _buffer_attack_provider(context: PipelineContext, generator: Generator, maxlen: int, copies: int,
                            likelihood: bool = False) -> TrafficProvider:  # fmt: skip
    """The adversarial pipelines' loop (`catbench.adversary.loop.AttackLoop`): the env asks it for traffic at reset
    (through p(t)); an SB3 callback feeds it every finished training episode; its buffer is checkpointed."""
    from catbench.adversary.loop import AttackLoop
    from catbench.train.callbacks import EgoBufferCallback

    loop = AttackLoop(generator, maxlen, log_copies=copies, scenes=context.bank.load)
    context.state["ego_buffer"] = loop
    context.callbacks.append(EgoBufferCallback(loop, likelihood))
    return AdversarialProvider(context, loop)


def _rule_provider(context: PipelineContext) -> TrafficProvider:
    from catbench.adversary import get_generator

    return _buffer_attack_provider(context, get_generator("rule"), maxlen=1, copies=1)


def _closed_loop_provider(context: PipelineContext) -> TrafficProvider:
    try:
        generator = CATGenerator(n_ego=CLOSED_LOOP_N, ego_weighting=context.options["ego_weighting"])
    except ValueError as err:
        raise CatbenchError(f"pipeline 'closed_loop': {err}") from None
    return _buffer_attack_provider(context, generator, maxlen=CLOSED_LOOP_N, copies=CLOSED_LOOP_N, likelihood=True)


# ---------------------------------------------------------------------- open loop: plans computed once, cached
def open_loop_cache_path(bank: Bank, prior_sha256: str, options: Mapping[str, Any]) -> Path:
    """Where the open-loop plans of `bank`'s train split live: keyed by the bank, the prior weights and the
    generator options, so a change of any of them computes them anew."""
    from catbench.scenario.default import cache_dir

    key = json.dumps({"bank": bank.sha256, "prior": prior_sha256, "options": dict(options)}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:24]
    return cache_dir() / "open_loop" / f"{digest}.npz"


def compute_open_loop_plans(bank: Bank, generator: Any) -> dict[str, np.ndarray]:
    """CAT against the logged ego path for every train scene, as arrays (scenes it cannot attack are skipped and
    listed in `skipped`)."""
    ids, opp, xyyaw, valid, removed, skipped = [], [], [], [], [], []
    for scenario_id in bank.ids("train"):
        scenario = bank.load(scenario_id)
        try:
            plan = generator.generate(scenario, None, open_loop_rng(scenario_id))
        except CatbenchError as err:
            skipped.append(f"{scenario_id}: {err}")
            continue
        ids.append(scenario_id)
        opp.append(plan.opponent)
        xyyaw.append(np.stack([plan.x, plan.y, plan.yaw], axis=-1))
        valid.append(plan.valid)
        removed.append(";".join(str(a) for a in plan.removed))
    return {
        "format": np.array(OPEN_LOOP_FORMAT),
        "scenario_id": np.array(ids, dtype=np.str_),
        "opponent": np.array(opp, np.int64),
        "xyyaw": np.stack(xyyaw) if xyyaw else np.zeros((0, N_FUTURE, 3), np.float32),
        "valid": np.stack(valid) if valid else np.zeros((0, N_FUTURE), bool),
        "removed": np.array(removed, dtype=np.str_),
        "skipped": np.array(skipped, dtype=np.str_),
    }


def load_open_loop_plans(path: Path) -> dict[str, np.ndarray] | None:
    """The cached arrays, or None when the file is missing or unreadable (it is then computed again)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError):
        return None
    return arrays if str(arrays.get("format")) == OPEN_LOOP_FORMAT else None


def open_loop_plans(bank: Bank, generator: Any, prior_sha256: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """The fixed open-loop traffic per train scene, from the cache or computed (and cached atomically)."""
    from catbench.io import write_atomic

    path = open_loop_cache_path(bank, prior_sha256, options)
    arrays = load_open_loop_plans(path)
    if arrays is None:
        import io

        arrays = compute_open_loop_plans(bank, generator)
        blob = io.BytesIO()
        np.savez(blob, **arrays)
        write_atomic(path, blob.getvalue())
    frames = np.arange(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    plans = {}
    for i, scenario_id in enumerate(arrays["scenario_id"]):
        x, y, yaw = arrays["xyyaw"][i].T
        future = AgentFuture.create(int(arrays["opponent"][i]), frames, x, y, yaw, arrays["valid"][i])
        remove = tuple(int(a) for a in str(arrays["removed"][i]).split(";") if a)
        plans[str(scenario_id)] = TrafficOverride(futures=(future,), remove=remove, label="open_loop")
    return plans


def _logged_traffic(context: PipelineContext) -> None:
    """`replay`: no traffic provider, every episode against the log."""
    return None


def _open_loop_provider(context: PipelineContext) -> TrafficProvider:
    from catbench.adversary import get_generator
    from catbench.prior.predictor import default_weights_path

    generator = get_generator("open_loop")
    options = dataclasses.asdict(generator.config)
    plans = open_loop_plans(context.bank, generator, file_sha256(default_weights_path()), options)

    def attack(scenario: Scenario, rng: np.random.Generator) -> TrafficOverride | None:
        return plans.get(scenario.scenario_id)

    return AdversarialProvider(context, attack)


register_pipeline(
    Pipeline(
        name="replay",
        factory=_logged_traffic,
        label="No Adv (replay)",
        description="every episode against the logged traffic (the paper's pretrained agent / 'No Adv')",
    )
)
register_pipeline(
    Pipeline(
        name="rule",
        factory=_rule_provider,
        label="Rule-based",
        description="rule-based attacks (appendix F) against the scene's latest training rollout, p(t) of episodes",
    )
)
register_pipeline(
    Pipeline(
        name="open_loop",
        factory=_open_loop_provider,
        label="Open-loop",
        description="CAT against the logged ego path, computed once per train scene and fixed, p(t) of episodes",
    )
)
register_pipeline(
    Pipeline(
        name="closed_loop",
        factory=_closed_loop_provider,
        label="Closed-loop",
        description="CAT (N=5) against the scene's latest training rollouts (the paper's CAT), p(t) of episodes",
        options={"ego_weighting": "uniform"},
    )
)
