"""The benchmark's methods, its configuration and the folder's file names (the seeds: `catbench.bench.runner`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from catbench.adversary.registry import MethodSpec, MethodTable

RESULTS = "results.jsonl"
RUN_MANIFEST = "run.json"
EPISODES = "episodes.csv"
SUMMARY = "summary.json"
TABLE = "table.md"
PLOTS = "plots"
TRAJECTORIES = "trajectories"
RUN_FORMAT = "catbench-generation/5"
"""Version 5: each row carries its opponent's type and each judged plan the reference type it is judged against
(version 4: the plan's physical gate measures; 3: the realism and fault columns and the plan's features); a folder
of an earlier version is refused (use a fresh --out)."""

METHODS: Mapping[str, MethodSpec] = MethodTable()
"""The benchmark's methods by name, live from the generator registry (`catbench.adversary.registry`): Table 1's
(rule-based is the paper's Table 2 baseline, here measured the same way), CAT's variants `cat5_untracked` and
`cat5_onroad` (not run by default) and every registered generator without methods of its own."""

DEFAULT_METHODS = ("raw", "rule", "m2i", "strive", "cat1", "cat5")
DEFAULT_AGENTS = ("replay", "idm", "pretrained")


@dataclass(frozen=True)
class GenerationConfig:
    """What one benchmark run covers.

    Attributes:
      split: the bank split ("test").
      agents: agent registry names.
      methods: names of `METHODS`.
      seed: root of every seed.
      limit: the first `limit` scenes of the split (None: all).
      workers: processes; 1 runs in this process (and gives meaningful generation times).
      plots: write a bird's-eye PNG per scene.
      generator_options: per method, extra generator keyword options on top of `METHODS` (e.g. a test double
        `prior=`); must be picklable for `workers > 1`.
      drive: changes to the env's `default_config()` (e.g. {"terminate_on_arrival": False}); none by default, so
        episodes end as in training and evaluation: at a crash, off-road or arrival.
      custom_methods: methods beyond `METHODS` by name (a leaderboard entry's generator: `leaderboard verify`
        re-runs it); its generator must be registered in every worker, so only with `workers=1`.
    """

    split: str = "test"
    agents: tuple[str, ...] = DEFAULT_AGENTS
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0
    limit: int | None = None
    workers: int = 1
    plots: bool = False
    generator_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    drive: Mapping[str, Any] = field(default_factory=dict)
    custom_methods: Mapping[str, MethodSpec] = field(default_factory=dict)

    def validate(self) -> GenerationConfig:
        from catbench.agents import agent_names

        unknown = [m for m in self.methods if m not in METHODS and m not in self.custom_methods]
        if unknown:
            raise ValueError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
        if self.custom_methods and self.workers != 1:
            raise ValueError("custom methods run with workers=1 only")
        known_agents = agent_names()
        unknown = [a for a in self.agents if a not in known_agents]
        if unknown:
            raise ValueError(f"unknown agent(s) {', '.join(unknown)}; known: {', '.join(known_agents)}")
        if not self.methods or not self.agents:
            raise ValueError("at least one method and one agent are needed")
        if len(set(self.methods)) != len(self.methods) or len(set(self.agents)) != len(self.agents):
            raise ValueError("methods and agents must not repeat")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.limit is not None and self.limit < 0:
            raise ValueError(f"limit must be >= 0, got {self.limit}")
        if self.drive:
            from catbench.env.drive import default_config

            default_config().replace(**self.drive)  # raises on an unknown field
        return self

    def spec(self, method: str) -> MethodSpec:
        base = self.custom_methods.get(method) or METHODS[method]
        extra = dict(self.generator_options.get(method, {}))
        return dataclasses.replace(base, options={**base.options, **extra}) if extra else base
