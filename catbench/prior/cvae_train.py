"""Training and evaluating the STRIVE-like CVAE (`catbench.prior.cvae`) on a bank split.

Targets: every vehicle valid at frame 10 with at least `MIN_FUTURE` valid frames among 11..90; the reconstruction
loss is masked on the invalid ones. Targets that travel less than 1 m are weighted by `static_weight` (parked cars
are half of WOMD's vehicles and would otherwise dominate). Each step rotates every target's frame by a uniform angle
in +-`rotation` (the traffic prior's `rotate_batch`), samples the posterior once, and minimises the negative ELBO
recon + beta * KL, with beta ramped linearly from 0 over the first `kl_warmup_epochs` (so the decoder learns to use z
before the KL pulls q onto p).

Reproducibility: every draw (order, rotation, posterior noise, the parameter initialisation) comes from one
`torch.Generator` seeded by `seed` (the initialisation through `torch.random.fork_rng`, leaving the global state
alone); deterministic algorithms and a fixed thread count give the same weights bit for bit for a seed.

Evaluation (`evaluate_cvae`): on a split's vehicles valid over all 80 future frames (the prior's `eval_agents`),
minADE / minFDE of the decoded prior mean (K = 1) and of the mean plus K - 1 prior samples, beside constant velocity.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.io import write_atomic
from catbench.prior.cvae import CVAEConfig, CVAEModel, TrajectoryCVAE
from catbench.prior.evaluate import eval_agents, is_moving
from catbench.prior.features import map_chunks, stack, target_features, to_scene
from catbench.prior.metrics import min_ade, min_fde
from catbench.prior.predictor import batch_to_torch
from catbench.prior.reference import constant_velocity
from catbench.prior.train import StepFn, adamw_schedule, rotate_batch, run_epoch
from catbench.scenario.bank import Bank
from catbench.scenario.types import AgentType, Scenario

MIN_FUTURE = 30
"""Valid future frames (of 80) a training target needs."""

STATIC_TRAVEL = 1.0
"""Metres of travel over the future below which a target counts as static (weighted by `static_weight`)."""

WEIGHTS = "cvae.pt"
HISTORY = "history.json"


@dataclass(frozen=True)
class CVAETrainConfig:
    """Schedule of `strive train` (the defaults are the shipped model's).

    Attributes:
      epochs, batch_size: passes over the targets and targets per step.
      lr, weight_decay: AdamW; the rate warms up over 100 steps, then decays on a cosine to `lr * final_lr_fraction`.
      rotation: half-width (rad) of the uniform rotation augmentation.
      beta: weight of KL(q || p) in the loss; `kl_warmup_epochs` ramps it from 0.
      static_weight: loss weight of static targets.
      threads: torch threads during training (part of what makes a run reproducible; one is fastest on a shared
        2-core machine).
    """

    epochs: int = 40
    batch_size: int = 128
    lr: float = 3e-3
    weight_decay: float = 1e-4
    final_lr_fraction: float = 0.05
    rotation: float = 0.4
    beta: float = 1.0
    kl_warmup_epochs: int = 3
    static_weight: float = 0.3
    threads: int = 1

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def default_train_config() -> CVAETrainConfig:
    return CVAETrainConfig()


def is_cvae_target(scenario: Scenario, agent: int) -> bool:
    """A vehicle valid at frame 10 with at least `MIN_FUTURE` valid future frames."""
    return (
        scenario.agent_type[agent] == AgentType.VEHICLE
        and bool(scenario.valid[agent, CURRENT_INDEX])
        and int(scenario.valid[agent, CURRENT_INDEX + 1 : N_FRAMES].sum()) >= MIN_FUTURE
    )


def build_cvae_targets(
    scenarios: Iterable[Scenario], config: CVAEConfig, progress: bool = False
) -> tuple[dict[str, np.ndarray], list[str]]:
    """Stacked features of every target (`catbench.prior.features.FEATURE_KEYS`) and the scene id of each."""
    feature_config = config.features()
    records, ids = [], []
    for scenario in tqdm(scenarios, desc="targets", unit="scene", disable=not progress):
        chunks = map_chunks(scenario.road_map, feature_config)
        for agent in range(scenario.n_agents):
            if is_cvae_target(scenario, agent):
                records.append(target_features(scenario, agent, chunks, feature_config))
                ids.append(scenario.scenario_id)
    if not records:
        raise ValueError(f"no CVAE training targets: no vehicle is valid at frame 10 with {MIN_FUTURE} future frames")
    return stack(records), ids


def train_cvae(
    batch: dict[str, np.ndarray],
    out: str | Path | None,
    seed: int,
    config: CVAEConfig,
    train: CVAETrainConfig,
    progress: bool = True,
    meta: dict[str, object] | None = None,
) -> CVAEModel:
    """Train on stacked target features; write `cvae.pt` and `history.json` under `out` (None: write nothing)."""
    torch.set_num_threads(train.threads)
    torch.use_deterministic_algorithms(True)
    gen = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = TrajectoryCVAE(config)
    tensors = batch_to_torch(batch)
    n = tensors["agent"].shape[0]
    travel = tensors["future"][:, -1].norm(dim=-1) * tensors["future_mask"][:, -1]
    weight = torch.where(travel < STATIC_TRAVEL, train.static_weight, 1.0)
    steps_per_epoch = math.ceil(n / train.batch_size)
    total = steps_per_epoch * train.epochs
    opt, sched = adamw_schedule(net, train.lr, train.weight_decay, total, train.final_lr_fraction,
                                max(1, min(100, total // 10)))  # fmt: skip
    history: list[dict[str, float]] = []
    start = time.perf_counter()
    net.train()
    for epoch in range(train.epochs):
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{train.epochs}", disable=not progress)
        step = _cvae_step(net, tensors, weight, train, gen, epoch * steps_per_epoch, steps_per_epoch)
        sums = run_epoch(net, opt, sched, n, train.batch_size, gen, step, bar)
        history.append(
            {k: v / steps_per_epoch for k, v in sums.items()}
            | {"epoch": epoch + 1, "elapsed_s": round(time.perf_counter() - start, 1)}
        )
    model = CVAEModel(net.eval())
    record = dict(meta or {})
    record.update(
        seed=seed,
        train=train.to_dict(),
        n_targets=int(n),
        train_wall_s=round(time.perf_counter() - start, 1),
        history=history,
    )
    model.meta = record
    if out is not None:
        out = Path(out)
        model.save(out / WEIGHTS, record)
        write_atomic(out / HISTORY, json.dumps(history, indent=1) + "\n")
    return model


def _cvae_step(net: TrajectoryCVAE, tensors: dict[str, torch.Tensor], weight: torch.Tensor, train: CVAETrainConfig,
               gen: torch.Generator, first_step: int, steps_per_epoch: int) -> StepFn:  # fmt: skip
    """The CVAE's step: a rotated batch, the weighted reconstruction and KL (its weight ramped over
    `kl_warmup_epochs`); `first_step` is the epoch's first global step."""

    def step(idx: torch.Tensor, i: int) -> tuple[torch.Tensor, dict[str, float]]:
        angle = (torch.rand(len(idx), generator=gen) * 2 - 1) * train.rotation
        sub = rotate_batch({k: v[idx] for k, v in tensors.items()}, angle)
        beta = train.beta * min(1.0, (first_step + i) / max(1, train.kl_warmup_epochs * steps_per_epoch))
        terms = net.loss_terms(sub, gen)
        w = weight[idx]
        recon = (terms["recon"] * w).sum() / w.sum()
        kl = (terms["kl"] * w).sum() / w.sum()
        loss = recon + beta * kl
        return loss, {"recon": float(recon.detach()), "kl": float(kl.detach()), "loss": float(loss.detach())}

    return step


def _subset_means(rows: list[dict[str, float]], keep: list[bool]) -> dict[str, float]:
    chosen = [r for r, k in zip(rows, keep, strict=True) if k]
    keys = rows[0].keys() if rows else ()
    return {k: float(np.mean([r[k] for r in chosen])) if chosen else float("nan") for k in keys} | {
        "n_agents": len(chosen)
    }


def evaluate_cvae(
    bank: Bank,
    split: str,
    model: CVAEModel,
    k: int = 6,
    seed: int = 0,
    limit: int | None = None,
    progress: bool = True,
) -> dict[str, object]:
    """minADE / minFDE on a split: the CVAE's prior mean (K = 1), its mean plus K - 1 samples, constant velocity."""
    gen = torch.Generator().manual_seed(seed)
    rows: list[dict[str, float]] = []
    moving: list[bool] = []
    ids = bank.ids(split)[:limit]
    fut = slice(CURRENT_INDEX + 1, N_FRAMES)
    for sid in tqdm(ids, desc="cvae eval", unit="scene", disable=not progress):
        scenario = bank.load(sid)
        agents = [int(a) for a in eval_agents(scenario)]
        if not agents:
            continue
        contexts = model.contexts(scenario, agents)
        for a, ctx in zip(agents, contexts, strict=True):
            eps = torch.zeros(k, model.config.latent)
            eps[1:] = torch.randn(k - 1, model.config.latent, generator=gen)
            with torch.no_grad():
                pos, _, _ = model.decode_local(ctx, ctx.mu + torch.exp(ctx.logstd) * eps)
            pred = to_scene(pos.numpy().astype(np.float64), ctx.origin, ctx.heading)
            gt = np.stack([scenario.x[a, fut], scenario.y[a, fut]], -1).astype(np.float64)
            cv = constant_velocity(scenario, a)[0]
            rows.append(
                {
                    "cvae_mean_minADE": min_ade(pred, gt, 1),
                    "cvae_mean_minFDE": min_fde(pred, gt, 1),
                    f"cvae_minADE{k}": min_ade(pred, gt, k),
                    f"cvae_minFDE{k}": min_fde(pred, gt, k),
                    "cv_ADE": min_ade(cv, gt, 1),
                    "cv_FDE": min_fde(cv, gt, 1),
                }
            )
            moving.append(is_moving(scenario, a))
    return {
        "split": split,
        "n_scenes": len(ids),
        "k": k,
        "seed": seed,
        "bank_sha256": bank.sha256,
        "all": _subset_means(rows, [True] * len(rows)),
        "moving": _subset_means(rows, moving),
    }


__all__ = [
    "CVAETrainConfig",
    "build_cvae_targets",
    "default_train_config",
    "evaluate_cvae",
    "is_cvae_target",
    "train_cvae",
]
