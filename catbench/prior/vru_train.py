"""Training the VRU prior on a bank's train split: the joint model (type as an input) or one model per type.

The loop, losses and checkpoints are the traffic prior's (`catbench.prior.train.train_prior`); only the targets
(`catbench.prior.vru.is_vru_target`) and the configuration differ. `holdout` splits the train split into a fitting
part and a validation fold (every `HOLDOUT_EVERY`-th train scene), on which the two variants are compared: the test
split never chooses between them.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

from catbench.prior.config import PriorConfig, TrainConfig
from catbench.prior.predictor import TrafficPrior
from catbench.prior.train import TargetSet, build_targets, train_prior
from catbench.prior.vru import TYPE_NAMES, VARIANTS, VRU_TYPES, VRUPrior, is_vru_target
from catbench.scenario.bank import Bank
from catbench.scenario.types import AgentType

HOLDOUT_EVERY = 5
"""Every 5th train scene (in the bank's order) is the validation fold of the variant comparison."""


def holdout(ids: Sequence[str], every: int = HOLDOUT_EVERY) -> tuple[list[str], list[str]]:
    """(fitting scenes, validation scenes) of a train split: scene i is held out when i % every == every - 1."""
    fit = [s for i, s in enumerate(ids) if i % every != every - 1]
    val = [s for i, s in enumerate(ids) if i % every == every - 1]
    return fit, val


def vru_targets(bank: Bank, ids: Sequence[str], config: PriorConfig, train: TrainConfig,
                types: tuple[AgentType, ...] = VRU_TYPES, progress: bool = False) -> TargetSet:  # fmt: skip
    """Features of the `types` targets of the scenes `ids`."""
    target = functools.partial(is_vru_target, types=types)
    scenes = (bank.load(i) for i in ids)
    return build_targets(scenes, config, train.interact_distance, progress, total=len(ids), target=target)


def train_vru(bank: Bank, ids: Sequence[str], out: str | Path, seed: int, variant: str, config: PriorConfig,
              train: TrainConfig, meta: dict[str, object], progress: bool = False,
              resume: bool = False) -> VRUPrior:  # fmt: skip
    """Train the `variant` on the scenes `ids`: `joint` in OUT/joint, `per_type` in OUT/pedestrian and OUT/cyclist
    (each with its checkpoints, so `resume` continues an interrupted run)."""
    if variant not in VARIANTS:
        raise ValueError(f"VRU prior: variant must be one of {VARIANTS}, got {variant!r}")
    out = Path(out)
    groups = {"joint": VRU_TYPES} if variant == "joint" else {TYPE_NAMES[t]: (t,) for t in VRU_TYPES}
    trained: dict[str, TrafficPrior] = {}
    counts: dict[str, int] = {}
    for name, types in groups.items():
        targets = vru_targets(bank, ids, config, train, types, progress)
        counts[name] = len(targets)
        prior = train_prior(targets, out / name, seed, config, train, resume, progress, meta | {"types": name})
        assert prior is not None  # no stop_after: the run ends with the weights
        trained[name] = prior
    models = {TYPE_NAMES[t]: trained["joint" if variant == "joint" else TYPE_NAMES[t]] for t in VRU_TYPES}
    return VRUPrior(models, variant, meta | {"n_targets": counts, "seed": seed}).validate()
