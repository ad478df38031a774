"""Training pipelines by name: what traffic each training episode meets.

A pipeline turns a `PipelineContext` (bank, seed, total steps, and a live step counter) into the env's
`traffic_provider`: None drives every episode against the logged traffic ("replay", the pretrained agent's
pipeline). The adversarial pipelines of the paper's Table 2 ("rule", "open_loop", "closed_loop") plug in here: their
provider reads `context.progress.num_timesteps` to draw each episode adversarial with probability p(t)
(cat_notes.md, "Training loop as released"), from the rng the env passes it, so that the schedule is seeded too;
a closed-loop pipeline appends to `context.episode_listeners` to receive each finished episode's `info` (the
ego's driven trajectory, `info["ego_trajectory"]`) for its ego buffer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from catbench.env.drive import TrafficProvider
from catbench.scenario.bank import Bank


@dataclass
class TrainProgress:
    """Env steps taken so far in the run (updated by the trainer before every env step)."""

    num_timesteps: int = 0


EpisodeListener = Callable[[int, dict], None]
"""(env step at the episode's end, the episode's final info) -> None."""


@dataclass(frozen=True)
class PipelineContext:
    """What a pipeline may read: the bank, the run's seed and length, its live progress, and the listeners the
    trainer calls at every episode end."""

    bank: Bank
    seed: int
    total_steps: int
    progress: TrainProgress = field(default_factory=TrainProgress)
    episode_listeners: list[EpisodeListener] = field(default_factory=list)


@dataclass(frozen=True)
class Pipeline:
    """A named way to train.

    Attributes:
      name: the registry name (`--pipeline`).
      description: one line for `--help`.
      make_traffic_provider: context -> the env's traffic provider (None: logged traffic).
    """

    name: str
    description: str
    make_traffic_provider: Callable[[PipelineContext], TrafficProvider | None]


_PIPELINES: dict[str, Pipeline] = {}


def register_pipeline(pipeline: Pipeline) -> Pipeline:
    if pipeline.name in _PIPELINES:
        raise ValueError(f"pipeline {pipeline.name!r} is already registered")
    _PIPELINES[pipeline.name] = pipeline
    return pipeline


def pipeline_names() -> list[str]:
    return sorted(_PIPELINES)


def get_pipeline(name: str) -> Pipeline:
    try:
        return _PIPELINES[name]
    except KeyError:
        raise ValueError(f"unknown pipeline {name!r}; known: {', '.join(pipeline_names())}") from None


register_pipeline(
    Pipeline(
        name="replay",
        description="every episode against the logged traffic (the paper's pretrained agent / 'No Adv')",
        make_traffic_provider=lambda context: None,
    )
)
