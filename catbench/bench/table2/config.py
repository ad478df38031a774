"""The Table-2 sweep's settings: the presets (`PROTOCOLS`, the training budgets and evaluation schedules that
`bench training --protocol` names), the figures' definitions and `SweepConfig`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank

SWEEP_FORMAT = "catbench-training-sweep/1"
PROTOCOLS: dict[str, dict[str, int]] = {
    "paper": {"steps": 1_000_000, "eval_every": 25_000},
    "cpu": {"steps": 150_000, "eval_every": 10_000},
    "cpu-long": {"steps": 500_000, "eval_every": 25_000},
    "cpu-v2": {"steps": 150_000, "eval_every": 10_000, "dense_from": 100_000, "dense_every": 5_000, "last_evals": 5},
}
"""`paper`: the paper's 1M steps, evaluated every 25k (a GPU or a large machine); `cpu`: the five-seed sweep, sized
for two cores (the authors' released curves separate after ~150k steps, docs/paper_vs_release.md;
docs/measured.md holds its measured cost); `cpu-long`: 500k steps, evaluated every 25k — the schedule's full T,
to see whether the gap grows with training (`leaderboard/results/table2_long/`); `cpu-v2`: `cpu`'s runs evaluated
every 10k up to 100k and every 5k after it, each run's figure the mean of its last 5 evaluations (130k-150k): the
headline Table 2 (`leaderboard/results/table2_v2/`, README "Table 2"), whose power comes from more (seed, scene,
evaluation) cells (docs/training.md, "Power")."""
DESIGNS: dict[str, dict[str, tuple[int, ...]]] = {
    "cpu-v2": {"replay": tuple(range(12)), "closed_loop": tuple(range(12)), "rule": tuple(range(6)),
               "open_loop": tuple(range(6))},
}
"""The runs a protocol's table is pre-registered on (README, "Table 2 v2"): a pipeline's seeds outside its design are
neither trained nor listed as missing. A protocol without a design runs every pipeline x seed."""
DEFAULT_PIPELINES = ("replay", "rule", "open_loop", "closed_loop")
LAST_EVALS = 3
"""A run's figure is the mean of its last 3 evaluations (single evaluations swing by about +-5 points), unless its
protocol says otherwise (`cpu-v2`: 5)."""
PROGRESS_LOG = "progress.log"
"""One line per evaluation of every run of a sweep, in the sweep folder: `tail -f OUT/progress.log` watches it."""
METRICS = ("route_completion", "crash_rate", "out_of_road_rate", "success_rate")
PAPER_TABLE2 = {
    "replay": {"log_replay": (72.91, 19.89), "safety_critical": (63.48, 43.33)},
    "rule": {"log_replay": (62.42, 15.61), "safety_critical": (56.68, 30.31)},
    "open_loop": {"log_replay": (68.89, 17.15), "safety_critical": (63.48, 36.96)},
    "closed_loop": {"log_replay": (72.47, 13.43), "safety_critical": (67.62, 28.15)},
}
"""The paper's Table 2, (route completion %, crash rate %) per setting, as the paper prints them."""
@dataclass(frozen=True)
class SweepConfig:
    """One sweep.

    Attributes:
      pipelines, seeds: the runs are their product.
      steps: env steps per run; eval_every: steps between evaluations (and checkpoints).
      protocol: the preset the defaults came from ("paper", "cpu" or "custom").
      eval_limit: evaluate on the first N scenes of `eval_split` only (None: all).
      workers: runs at once; executor: "local" (processes) or "ray".
      update: the TD3 update path; loop: the training-loop preset (`catbench.train.config.LOOP_PRESETS`).
      dense_from, dense_every: past `dense_from` steps, evaluate every `dense_every` (None: every `eval_every`).
      last_evals: how many of a run's last evaluations its figure averages.
    """

    pipelines: tuple[str, ...] = DEFAULT_PIPELINES
    seeds: tuple[int, ...] = (0, 1, 2)
    steps: int = PROTOCOLS["cpu"]["steps"]
    eval_every: int = PROTOCOLS["cpu"]["eval_every"]
    protocol: str = "cpu"
    eval_split: str = "test"
    eval_limit: int | None = None
    workers: int = 2
    executor: str = "local"
    update: str = "lean"
    loop: str = "paper"
    dense_from: int | None = None
    dense_every: int | None = None
    last_evals: int = LAST_EVALS

    def eval_steps(self) -> tuple[int, ...]:
        """The steps a run is evaluated at, the last one `steps` (the final policy)."""
        every = range(self.eval_every, self.steps, self.eval_every)
        if self.dense_from is None or self.dense_every is None:
            return (*every, self.steps)
        sparse = [s for s in every if s <= self.dense_from]
        dense = range(self.dense_from + self.dense_every, self.steps, self.dense_every)
        return tuple(sorted({*sparse, *dense, self.steps}))

    def design(self) -> dict[str, tuple[int, ...]] | None:
        """The protocol's pre-registered runs (`DESIGNS`; a "+custom" protocol keeps its preset's), else None."""
        return DESIGNS.get(self.protocol.split("+")[0])

    def runs(self) -> list[tuple[str, int]]:
        """The (pipeline, seed) runs asked for: `pipelines` x `seeds`, within the protocol's design."""
        design = self.design() or {}
        return [(p, s) for p in self.pipelines for s in self.seeds if p not in design or s in design[p]]

    def checkpoint_every(self) -> int:
        """Steps between checkpoints: every evaluation step falls on one."""
        return math.gcd(self.eval_every, self.dense_every) if self.dense_every else self.eval_every

    def validate(self) -> SweepConfig:
        from catbench.train.config import LOOP_PRESETS
        from catbench.train.pipelines import pipeline_names

        unknown = [p for p in self.pipelines if p not in pipeline_names()]
        if unknown or not self.pipelines:
            raise CatbenchError(f"--pipelines: unknown or none {unknown}; known: {', '.join(pipeline_names())}")
        if not self.seeds:
            raise CatbenchError("--seeds: at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds) or len(set(self.pipelines)) != len(self.pipelines):
            raise CatbenchError("--pipelines / --seeds: must not repeat")
        if self.steps < 1:
            raise CatbenchError(f"--steps: must be >= 1, got {self.steps}")
        if not 1 <= self.eval_every <= self.steps:
            raise CatbenchError(f"--eval-every: must be in [1, steps = {self.steps}], got {self.eval_every}")
        if self.workers < 1:
            raise CatbenchError(f"--workers: must be >= 1, got {self.workers}")
        if self.executor not in ("local", "ray"):
            raise CatbenchError(f"--executor: must be local or ray, got {self.executor!r}")
        if self.eval_limit is not None and self.eval_limit < 1:
            raise CatbenchError(f"--eval-limit: must be >= 1, got {self.eval_limit}")
        if self.loop not in LOOP_PRESETS:
            raise CatbenchError(f"--loop: must be one of {', '.join(LOOP_PRESETS)}, got {self.loop!r}")
        if (self.dense_from is None) != (self.dense_every is None) or (self.dense_every or 1) < 1:
            raise CatbenchError("protocol: dense_from and dense_every go together, dense_every >= 1")
        if self.last_evals < 1:
            raise CatbenchError(f"protocol: last_evals must be >= 1, got {self.last_evals}")
        return self

    def manifest(self, bank: Bank) -> dict[str, Any]:
        """What must match for a rerun to resume (pipelines and seeds may change between reruns)."""
        keys = ("steps", "eval_every", "eval_split", "eval_limit", "update", "loop")
        if self.dense_from is not None:  # sweeps of the older protocols keep their manifests
            keys += ("dense_from", "dense_every", "last_evals")
        return {"format": SWEEP_FORMAT, "bank_sha256": bank.sha256, **{k: getattr(self, k) for k in keys}}
