"""Training the traffic prior on a bank's train split: targets, interacting pairs, losses, the seeded loop.

Targets are every vehicle valid at frame 10 and at frame 90 with at least `MIN_FUTURE` valid future frames; the
trajectory loss is masked on the invalid ones. Each target keeps up to `MAX_PARTNERS` interacting partners (agents
whose future paths come within `interact_distance` of its own and that move at least `PARTNER_MIN_TRAVEL`); in a
fraction of the steps it is given one partner's true future as the conditional input, so one network serves both
marginal and conditional (M2I-style) prediction.

Losses (per target, weighted down for static ones): goal classification as the cross-entropy to a soft target
(a Gaussian of width `goal_sigma` around the logged endpoint over the candidates), the candidates' offset
regression weighted by the same target, and the Laplace negative log-likelihood of the logged future under the
decoder teacher-forced with the (noised) logged endpoint.

Reproducibility: every random draw (order, rotation, partner choice, goal noise) comes from one `torch.Generator`
seeded by `seed`; `torch.use_deterministic_algorithms(True)` and a fixed thread count make the same seed give the
same weights bit for bit. Checkpoints after every epoch carry the generator state, so `resume` continues exactly.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from catbench.constants import CURRENT_INDEX, N_FRAMES, N_FUTURE
from catbench.io import atomic_path, write_atomic
from catbench.prior.config import PriorConfig, TrainConfig
from catbench.prior.features import influencer_input, map_chunks, stack, target_features, target_frame
from catbench.prior.model import PriorNet
from catbench.prior.optim import laplace_nll, warmup_cosine
from catbench.prior.predictor import TrafficPrior, batch_to_torch
from catbench.scenario.types import AgentType, Scenario

MIN_FUTURE = 40
"""Valid future frames a training target needs (besides frames 10 and 90)."""

MAX_PARTNERS = 4
"""Interacting partners kept per target (nearest first)."""

PARTNER_MIN_TRAVEL = 2.0
"""Metres an agent must travel over the future to count as an interacting partner (not a parked car)."""

CHECKPOINT = "checkpoint.pt"
WEIGHTS = "prior.pt"


def is_target(scenario: Scenario, agent: int) -> bool:
    """A training target: a vehicle valid at frames 10 and 90 with `MIN_FUTURE` valid future frames."""
    return (
        scenario.agent_type[agent] == AgentType.VEHICLE
        and bool(scenario.valid[agent, CURRENT_INDEX])
        and bool(scenario.valid[agent, N_FRAMES - 1])
        and int(scenario.valid[agent, CURRENT_INDEX + 1 :].sum()) >= MIN_FUTURE
    )


def interacting_partners(scenario: Scenario, agent: int, distance: float) -> list[int]:
    """Agents valid at frame 10 that move and whose valid future positions come within `distance` of the agent's."""
    fut = slice(CURRENT_INDEX + 1, N_FRAMES)
    mine = np.stack([scenario.x[agent, fut], scenario.y[agent, fut]], -1)[scenario.valid[agent, fut]]
    found: list[tuple[float, int]] = []
    for j in np.flatnonzero(scenario.valid[:, CURRENT_INDEX]):
        if j == agent:
            continue
        ok = scenario.valid[j, fut]
        theirs = np.stack([scenario.x[j, fut], scenario.y[j, fut]], -1)[ok]
        if len(theirs) < 2 or np.linalg.norm(theirs[-1] - theirs[0]) < PARTNER_MIN_TRAVEL:
            continue
        d = np.sqrt(((mine[::2, None] - theirs[None, ::2]) ** 2).sum(-1)).min()
        if d < distance:
            found.append((float(d), int(j)))
    return [j for _, j in sorted(found)[:MAX_PARTNERS]]


@dataclass
class TargetSet:
    """Stacked features of all training targets plus their partners' futures.

    Attributes:
      batch: the `stack` of every target's features (B targets).
      partners: [B, MAX_PARTNERS, S, 3] influencer inputs of each partner (target frame).
      n_partners: [B] int64.
      scene_ids: [B] the scenario id of each target.
    """

    batch: dict[str, np.ndarray]
    partners: np.ndarray
    n_partners: np.ndarray
    scene_ids: list[str]

    def __len__(self) -> int:
        return len(self.scene_ids)


def build_targets(
    scenarios: Iterable[Scenario],
    config: PriorConfig,
    interact_distance: float,
    progress: bool = False,
    total: int | None = None,
    target: Callable[[Scenario, int], bool] = is_target,
) -> TargetSet:
    """Features of every `target` agent of `scenarios` (`total` only sizes the progress bar; the VRU prior passes
    its own predicate, `catbench.prior.vru.is_vru_target`)."""
    records, partners, n_partners, ids = [], [], [], []
    n_samples = N_FUTURE // config.influencer_stride
    for scenario in tqdm(scenarios, desc="targets", unit="scene", total=total, disable=not progress):
        chunks = map_chunks(scenario.road_map, config)
        for agent in range(scenario.n_agents):
            if not target(scenario, agent):
                continue
            records.append(target_features(scenario, agent, chunks, config))
            origin, heading = target_frame(scenario, agent)
            pins = np.zeros((MAX_PARTNERS, n_samples, 3), np.float32)
            found = interacting_partners(scenario, agent, interact_distance)
            for k, j in enumerate(found):
                pins[k] = influencer_input(scenario, j, origin, heading, config)
            partners.append(pins)
            n_partners.append(len(found))
            ids.append(scenario.scenario_id)
    if not records:
        raise ValueError("no training targets: no target agent is valid at frames 10 and 90")
    return TargetSet(stack(records), np.stack(partners), np.array(n_partners, np.int64), ids)


def rotate_batch(batch: dict[str, torch.Tensor], angle: torch.Tensor) -> dict[str, torch.Tensor]:
    """Rotate every target-frame vector of a batch by `angle` [B] (rad): the rotation augmentation."""
    c, s = torch.cos(angle), torch.sin(angle)

    def rot(x: torch.Tensor, pairs: tuple[tuple[int, int], ...]) -> torch.Tensor:
        shape = (-1,) + (1,) * (x.dim() - 2)
        cc, ss = c.view(shape), s.view(shape)
        x = x.clone()
        for i, j in pairs:
            a, b = x[..., i].clone(), x[..., j].clone()
            x[..., i], x[..., j] = cc * a - ss * b, ss * a + cc * b
        return x

    out = dict(batch)
    hist_pairs = ((0, 1), (2, 3), (4, 5))
    for key in ("agent", "nbr"):
        x = batch[key]
        n_hist = CURRENT_INDEX + 1
        steps = x[..., : n_hist * 7].reshape(*x.shape[:-1], n_hist, 7)
        steps = rot(steps.reshape(x.shape[0], -1, 7), hist_pairs).reshape(*x.shape[:-1], n_hist * 7)
        out[key] = torch.cat([steps, x[..., n_hist * 7 :]], dim=-1)
    for key in ("lane", "edge"):
        x = batch[key]
        out[key] = rot(x.reshape(x.shape[0], -1, 4), ((0, 1), (2, 3))).reshape(x.shape)
    out["kin"] = rot(batch["kin"], ((0, 1), (2, 3)))
    out["infl"] = rot(batch["infl"], ((0, 1),))
    out["future"] = rot(batch["future"], ((0, 1),))
    return out


def loss_terms(
    net: PriorNet, batch: dict[str, torch.Tensor], train: TrainConfig, generator: torch.Generator
) -> dict[str, torch.Tensor]:
    """The per-target losses (goal, offset, trajectory) of a (rotated) batch, each [B]."""
    ctx, lane_tok = net.encode(batch)
    scores, offsets, xy, mask = net.goals(ctx, lane_tok, batch)
    gt = batch["future"][:, -1]
    d2 = ((xy - gt[:, None]) ** 2).sum(-1)
    soft = torch.softmax((-d2 / (2 * train.goal_sigma**2)).masked_fill(~mask, float("-inf")), dim=-1)
    logp = torch.log_softmax(scores, dim=-1).masked_fill(~mask, 0.0)
    goal = -(soft * logp).sum(-1)
    offset = (soft * F.smooth_l1_loss(offsets, gt[:, None] - xy, reduction="none").sum(-1)).sum(-1)
    noise = torch.randn(gt.shape, generator=generator) * train.goal_noise
    mean, scale = net.decode(ctx, (gt + noise)[:, None])
    fmask = batch["future_mask"].float()
    nll = laplace_nll(mean[:, 0], scale[:, 0], batch["future"])
    traj = (nll * fmask).sum(-1) / fmask.sum(-1).clamp(min=1.0) / 2.0
    return {"goal": goal, "offset": offset, "traj": traj}


def _sample_batch(
    targets: TargetSet, tensors: dict[str, torch.Tensor], idx: torch.Tensor, train: TrainConfig, gen: torch.Generator
) -> dict[str, torch.Tensor]:
    batch = {k: v[idx] for k, v in tensors.items()}
    n_part = tensors["n_partners"][idx]
    use = (torch.rand(len(idx), generator=gen) < train.conditional_fraction) & (n_part > 0)
    pick = (torch.rand(len(idx), generator=gen) * n_part.clamp(min=1).float()).long().clamp(max=MAX_PARTNERS - 1)
    infl = tensors["partners"][idx, pick]
    batch["infl"] = torch.where(use[:, None, None], infl, torch.zeros_like(infl))
    batch["infl_mask"] = use
    angle = (torch.rand(len(idx), generator=gen) * 2 - 1) * train.rotation
    return rotate_batch(batch, angle)


def train_prior(
    targets: TargetSet,
    out: str | Path,
    seed: int,
    config: PriorConfig,
    train: TrainConfig,
    resume: bool = False,
    progress: bool = True,
    meta: dict[str, object] | None = None,
    stop_after: int | None = None,
) -> TrafficPrior | None:
    """Train on `targets`, writing `checkpoint.pt` after every epoch and `prior.pt` (the weights) at the end.

    `stop_after` ends this run after that many epochs (the schedule still spans `train.epochs`), leaving only the
    checkpoint for a later `resume`; it then returns None.
    """
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(train.threads)
    torch.use_deterministic_algorithms(True)
    try:
        return _train(targets, Path(out), seed, config, train, resume, progress, meta, stop_after)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def _training_tensors(targets: TargetSet, train: TrainConfig) -> dict[str, torch.Tensor]:
    """The targets as tensors, with their partners and a loss weight (`static_weight` for targets that stay put)."""
    tensors = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch_to_torch(targets.batch).items()}
    tensors["partners"] = torch.from_numpy(targets.partners)
    tensors["n_partners"] = torch.from_numpy(targets.n_partners)
    travel = (tensors["future"][:, -1]).norm(dim=-1)
    tensors["weight"] = torch.where(travel < 1.0, train.static_weight, 1.0)
    return tensors


StepFn = Callable[[torch.Tensor, int], tuple[torch.Tensor, dict[str, float]]]
"""(batch indices, step within the epoch) -> (the loss to minimise, the terms to log as floats)."""


def adamw_schedule(net: torch.nn.Module, lr: float, weight_decay: float, total: int, final_lr_fraction: float,
                   warmup: int) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:  # fmt: skip
    """AdamW with the learning rate warmed up over `warmup` steps, then cosine-decayed to `lr * final_lr_fraction`
    at step `total` (both learned models' schedule)."""
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, total, final_lr_fraction, warmup))
    return opt, sched


def run_epoch(
    net: torch.nn.Module,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    n: int,
    batch_size: int,
    gen: torch.Generator,
    step: StepFn,
    bar: tqdm,
) -> dict[str, float]:
    """One pass over `n` samples in `gen`'s order, one clipped optimiser step per batch of `bar` (the loop both
    learned models train with); returns the summed logged terms."""
    perm = torch.randperm(n, generator=gen)
    sums: dict[str, float] = {}
    for i in bar:
        loss, terms = step(perm[i * batch_size : (i + 1) * batch_size], i)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        sched.step()
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + v
        bar.set_postfix({k: f"{v / (i + 1):.3f}" for k, v in sums.items()})
    return sums


def _prior_step(net: PriorNet, targets: TargetSet, tensors: dict[str, torch.Tensor], train: TrainConfig,
                gen: torch.Generator) -> StepFn:  # fmt: skip
    """The prior's step: sampled partners and rotation, the weighted goal, offset and trajectory losses."""

    def step(idx: torch.Tensor, i: int) -> tuple[torch.Tensor, dict[str, float]]:
        batch = _sample_batch(targets, tensors, idx, train, gen)
        terms = loss_terms(net, batch, train, gen)
        w = batch["weight"]
        loss = sum(((t * w).sum() / w.sum()) for t in terms.values())
        return loss, {k: float((t.detach() * w).sum() / w.sum()) for k, t in terms.items()}

    return step


def _train(
    targets: TargetSet,
    out: Path,
    seed: int,
    config: PriorConfig,
    train: TrainConfig,
    resume: bool,
    progress: bool,
    meta: dict[str, object] | None,
    stop_after: int | None,
) -> TrafficPrior | None:
    out.mkdir(parents=True, exist_ok=True)
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # only for the parameter initialisation below; training draws come from `gen`
    net = PriorNet(config)
    steps_per_epoch = math.ceil(len(targets) / train.batch_size)
    total = steps_per_epoch * train.epochs
    opt, sched = adamw_schedule(net, train.lr, train.weight_decay, total, train.final_lr_fraction,
                                max(1, min(200, total // 20)))  # fmt: skip
    history: list[dict[str, float]] = []
    start_epoch, elapsed = 0, 0.0
    ckpt_path = out / CHECKPOINT
    if resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if ckpt["seed"] != seed or ckpt["config"] != config.to_dict() or ckpt["train"] != train.to_dict():
            raise ValueError(f"{ckpt_path}: checkpoint was written with another seed or configuration")
        net.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        gen.set_state(ckpt["generator"])
        start_epoch, history, elapsed = int(ckpt["epoch"]), list(ckpt["history"]), float(ckpt["elapsed_s"])
    step = _prior_step(net, targets, _training_tensors(targets, train), train, gen)
    net.train()
    end_epoch = train.epochs if stop_after is None else min(train.epochs, start_epoch + stop_after)
    for epoch in range(start_epoch, end_epoch):
        t0 = time.perf_counter()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{train.epochs}", disable=not progress)
        sums = run_epoch(net, opt, sched, len(targets), train.batch_size, gen, step, bar)
        elapsed += time.perf_counter() - t0
        history.append({k: v / steps_per_epoch for k, v in sums.items()} | {"epoch": epoch + 1, "elapsed_s": elapsed})
        ckpt = {
            "seed": seed,
            "config": config.to_dict(),
            "train": train.to_dict(),
            "model": net.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "generator": gen.get_state(),
            "epoch": epoch + 1,
            "history": history,
            "elapsed_s": elapsed,
        }
        with atomic_path(ckpt_path) as tmp:
            torch.save(ckpt, tmp)
        write_atomic(out / "history.json", json.dumps(history, indent=1) + "\n")
    if end_epoch < train.epochs:
        return None
    prior = TrafficPrior(net.eval())
    record = dict(meta or {})
    record.update(
        seed=seed,
        train=train.to_dict(),
        n_targets=len(targets),
        n_conditional_targets=int((targets.n_partners > 0).sum()),
        train_wall_s=round(elapsed, 1),
        history=history,
    )
    prior.save(out / WEIGHTS, record)
    return prior
