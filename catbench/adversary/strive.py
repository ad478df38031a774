"""`strive`: a STRIVE-like adversary — the opponent's future decoded from a latent code optimised against the ego.

STRIVE (Rempe et al., CVPR 2022) searches the latent space of a learned traffic model by gradient descent. Here the
model is the CVAE of `catbench.prior.cvae` (the opponent's future given its history and the map). Per scene:

1. The opponent's context and prior p(z | c) = N(mu, sigma^2) are computed once. Latents are written
   z = mu + sigma * eps, and eps is optimised (the prior's negative log-likelihood is then 0.5 |eps|^2, and Adam's
   steps are in units of the prior's spread whatever its scale).
2. Initialisation: the prior mean and `init_samples` draws of eps ~ N(0, I) (from a `torch.Generator` seeded by the
   generator's rng) are decoded and scored with the full loss; the `restarts` lowest (ties: lower index) start the
   optimisation, all in one batch.
3. Adam (`iterations` = 200 steps, `lr` = 0.05: STRIVE's configs) minimises, per restart, the weighted sum of
   - attack: soft-min over frames 11..90 (time-aligned, the ego rollout's valid frames only) of the centre distance
     between opponent and ego, -tau log sum_t exp(-d_t / tau);
   - prior: 0.5 |eps|^2, the latent's negative log-likelihood under p(z | c) (up to a constant): plausibility;
   - agents: squared penetration of three-disc approximations of the opponent and of every other agent's logged
     boxes (discs of radius width / 2 along the length), frames where that agent is logged;
   - edges: squared penetration of the opponent's discs into road-edge segments (exact point-segment distances);
   - lanes: squared distance beyond `lane_tolerance` from the nearest lane centreline (never less than the
     opponent's own frame-10 distance + 0.5 m, so an opponent starting in a parking lot is not dragged onto a lane);
   - accel: squared excess of the decoded accelerations over `accel_limit` (the decoder's knots).
   Headings for the discs come from the decoded velocity (held below 0.5 m/s) and carry no gradient.
4. Selection: every optimised restart is converted to poses with the shared estimator and checked against the
   ego rollout with the separating-axis test (logged sizes). Among restarts whose boxes overlap the ego, the lowest
   final loss wins (score exp(-(loss - min loss))); the self-collision rule, blocker removal and closest-approach
   fallback are CAT's (`catbench.adversary.cat.select_candidate`).
The plan is built with `plan_from_positions` (the shared heading / speed estimator). The ego is the buffer's
latest rollout, or the logged SDC path when the buffer has none for the scene. Same rng state => same plan.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.cat import candidate_poses, ego_samples, select_candidate
from catbench.adversary.collision import SELF_COLLISION_TOLERANCE, closest_approach, first_overlap_checks
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.constants import CURRENT_INDEX, N_FUTURE, SLOW_SPEED
from catbench.prior.cvae import AgentContext, CVAEModel, load_default_cvae
from catbench.prior.features import to_scene
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, Scenario
from catbench.sim.geometry import douglas_peucker

REGION_MARGIN = 30.0
"""Metres around the initial candidates and the ego rollout within which agents and map segments are considered."""

NEAREST_SEGMENTS = 6
"""Road-edge and lane segments per decoded frame that the penalties look at (the nearest, from `refresh`)."""

NEAREST_AGENTS = 3
"""Other agents per decoded frame that the collision penalty looks at (the nearest at that frame)."""

SIMPLIFY_TOLERANCE = 0.1
"""Douglas-Peucker tolerance (m) applied to road edges and lane centrelines before the distance queries."""

TERMS = ("attack", "prior", "agents", "edges", "lanes", "accel")
"""Names of the loss terms, as reported in a plan's `extra["terms"]`."""


@dataclass(frozen=True)
class StriveConfig:
    """Options of the `strive` generator (defaults: STRIVE's optimiser budget; weights tuned on the train split).

    Attributes:
      iterations, lr: Adam steps and learning rate on the normalised latents (200, 0.05 as STRIVE's configs).
      restarts: latents optimised together in one batch (8).
      init_samples: prior draws scored before optimisation, besides the prior mean (64).
      temperature: tau of the attack's soft-min over time (m).
      w_attack, w_prior, w_agents, w_edges, w_lanes, w_accel: weights of the loss terms (`TERMS`).
      disc_margin: metres added to the disc radii in the agent and road-edge penalties.
      lane_tolerance: distance (m) from the nearest lane centreline that costs nothing.
      accel_limit: acceleration magnitude (m/s^2) above which the decoded knots are penalised.
      refresh_every: Adam steps between two searches for the nearest segments and agents of each frame.
      check_every: frames between the final separating-axis checks against the ego (1).
      self_collision, allow_removal, tolerance: CAT's self-collision rule for the final choice.
    """

    iterations: int = 200
    lr: float = 0.05
    restarts: int = 8
    init_samples: int = 64
    temperature: float = 1.0
    w_attack: float = 1.0
    w_prior: float = 0.05
    w_agents: float = 5.0
    w_edges: float = 5.0
    w_lanes: float = 0.5
    w_accel: float = 0.5
    disc_margin: float = 0.2
    lane_tolerance: float = 1.75
    accel_limit: float = 6.0
    refresh_every: int = 10
    check_every: int = 1
    self_collision: bool = True
    allow_removal: bool = True
    tolerance: float = SELF_COLLISION_TOLERANCE

    def validate(self) -> StriveConfig:
        if (
            self.iterations < 0
            or self.restarts < 1
            or self.init_samples < 0
            or min(self.check_every, self.refresh_every) < 1
        ):
            raise ValueError(
                "strive: iterations, init_samples >= 0 and restarts, check_every, refresh_every >= 1 required"
            )
        if self.lr <= 0 or self.temperature <= 0:
            raise ValueError("strive: lr and temperature must be > 0")
        weights = (self.w_attack, self.w_prior, self.w_agents, self.w_edges, self.w_lanes, self.w_accel)
        if min(weights) < 0:
            raise ValueError("strive: loss weights must be >= 0")
        return self


def default_config() -> dict[str, Any]:
    return asdict(StriveConfig())


def _simplified_segments(scenario: Scenario, types: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """[S, 2, 2] float32 segments of the simplified polylines of `types` that touch the box [lo, hi]."""
    road_map = scenario.road_map
    parts = []
    for f in road_map.features_of(types):
        line = road_map.polyline(int(f))
        if len(line) < 2:
            continue
        inside = np.all((line >= lo) & (line <= hi), axis=1)
        if not inside.any():
            continue
        line = douglas_peucker(line, SIMPLIFY_TOLERANCE)
        parts.append(np.stack([line[:-1], line[1:]], axis=1))
    if not parts:
        return np.zeros((0, 2, 2), np.float32)
    return np.concatenate(parts).astype(np.float32)


def segment_distance(points: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[...] distance (m) from points [..., 2] to segments a -> b (broadcast [..., 2]); differentiable."""
    ab = b - a
    ap = points - a
    t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-9)).clamp(0.0, 1.0)
    diff = ap - t[..., None] * ab
    return torch.sqrt((diff * diff).sum(-1) + 1e-9)


def nearest(dist: torch.Tensor, k: int) -> torch.Tensor:
    """Indices [..., min(k, N)] of the k smallest of `dist` [..., N], without gradient."""
    return torch.topk(dist.detach(), min(k, dist.shape[-1]), dim=-1, largest=False).indices


def held_heading(vel: torch.Tensor, heading0: float) -> torch.Tensor:
    """[R, T] headings of velocities [R, T, 2] (scene frame), held below SLOW_SPEED from `heading0`; no gradient."""
    vel = vel.detach()
    r, t = vel.shape[:2]
    ang = torch.cat([torch.full((r, 1), heading0), torch.atan2(vel[..., 1], vel[..., 0])], dim=1)
    moving = torch.cat([torch.ones(r, 1, dtype=torch.bool), vel.norm(dim=-1) >= SLOW_SPEED], dim=1)
    idx = torch.where(moving, torch.arange(t + 1).expand(r, t + 1), 0).cummax(dim=1).values
    return ang.gather(1, idx)[:, 1:]


def disc_centres(xy: torch.Tensor, heading: torch.Tensor, length: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """[..., 3, 2] centres of three discs of radius width / 2 spread along the box length (xy [..., 2])."""
    off = ((length - width) * 0.5).clamp(min=0.0)
    k = torch.tensor([-1.0, 0.0, 1.0])
    d = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)  # [..., 2]
    return xy[..., None, :] + (off[..., None, None] * k[:, None]) * d[..., None, :]


class StriveObjective:
    """The per-restart loss terms of one scene: tensors prepared once, then evaluated every Adam step.

    The penalties look only at the `NEAREST_SEGMENTS` road-edge and lane segments and the `NEAREST_AGENTS` other
    agents nearest to each decoded frame; those sets are found without gradient by `refresh` (every
    `StriveConfig.refresh_every` steps), so a step costs O(R T) instead of O(R T (S + A)).
    """

    def __init__(
        self,
        scenario: Scenario,
        context: AgentContext,
        ego_xy: np.ndarray,
        ego_valid: np.ndarray,
        region: tuple[np.ndarray, np.ndarray],
        config: StriveConfig,
    ):
        self.config = config
        opp = scenario.adversary
        self.length = torch.tensor(float(scenario.length[opp]))
        self.width = torch.tensor(float(scenario.width[opp]))
        self.origin = torch.tensor(context.origin, dtype=torch.float32)
        c, s = np.cos(context.heading), np.sin(context.heading)
        self.rotation = torch.tensor([[c, -s], [s, c]], dtype=torch.float32)
        self.heading0 = float(context.heading)
        self.ego_xy = torch.from_numpy(np.nan_to_num(ego_xy).astype(np.float32))  # [T, 2]
        self.ego_valid = torch.from_numpy(np.asarray(ego_valid, bool))
        lo, hi = region
        fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
        keep = []
        for a in range(scenario.n_agents):
            if a in (scenario.sdc, opp):
                continue
            v = scenario.valid[a, fut]
            xy = np.stack([scenario.x[a, fut], scenario.y[a, fut]], -1)[v]
            if len(xy) and np.any(np.all((xy >= lo) & (xy <= hi), axis=1)):
                keep.append(a)
        idx = np.array(keep, np.int64)
        self.n_agents = int(idx.size)
        xy = torch.from_numpy(np.stack([scenario.x[idx, fut], scenario.y[idx, fut]], -1).reshape(-1, N_FUTURE, 2))
        yaw = torch.from_numpy(scenario.yaw[idx, fut].reshape(-1, N_FUTURE))
        ln = torch.from_numpy(scenario.length[idx])[:, None].expand(-1, N_FUTURE)
        wd = torch.from_numpy(scenario.width[idx])[:, None].expand(-1, N_FUTURE)
        self.agent_xy = xy.transpose(0, 1).contiguous()  # [T, A, 2]
        self.agent_discs = disc_centres(xy, yaw, ln, wd).transpose(0, 1).contiguous()  # [T, A, 3, 2]
        self.agent_radius = torch.from_numpy(scenario.width[idx] * 0.5)  # [A]
        self.agent_valid = torch.from_numpy(scenario.valid[idx, fut].reshape(-1, N_FUTURE)).T.contiguous()  # [T, A]
        self.edges = torch.from_numpy(_simplified_segments(scenario, ROAD_EDGE_TYPES, lo, hi))  # [S, 2, 2]
        self.lanes = torch.from_numpy(_simplified_segments(scenario, LANE_TYPES, lo, hi))
        self.lane_tolerance = config.lane_tolerance
        if len(self.lanes):
            start = torch.from_numpy(np.asarray(context.origin, np.float32))
            d0 = float(segment_distance(start, self.lanes[:, 0], self.lanes[:, 1]).min())
            self.lane_tolerance = max(config.lane_tolerance, d0 + 0.5)
        self._edge_idx = self._lane_idx = self._agent_idx = None

    def refresh(self, pos: torch.Tensor) -> None:
        """Find, per restart and frame of positions [R, T, 2], the nearest edges, lanes and agents (no gradient)."""
        with torch.no_grad():
            p = pos.detach()[..., None, :]
            if len(self.edges):
                d = segment_distance(p, self.edges[:, 0], self.edges[:, 1])  # [R, T, S]
                self._edge_idx = nearest(d, NEAREST_SEGMENTS)
            if len(self.lanes):
                self._lane_idx = nearest(segment_distance(p, self.lanes[:, 0], self.lanes[:, 1]), NEAREST_SEGMENTS)
            if self.n_agents:
                d = (p - self.agent_xy[None]).norm(dim=-1).masked_fill(~self.agent_valid[None], float("inf"))
                self._agent_idx = nearest(d, NEAREST_AGENTS)  # [R, T, k]

    def to_scene(self, local: torch.Tensor) -> torch.Tensor:
        """Target-frame vectors [..., 2] rotated into the scene frame (positions also need `+ origin`)."""
        return local @ self.rotation.T

    def terms(
        self, pos: torch.Tensor, vel: torch.Tensor, acc: torch.Tensor, eps: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Unweighted `TERMS` [R] of scene-frame positions / velocities [R, T, 2], knots [R, K, 2], latents [R, Z].

        Uses the neighbour sets of the last `refresh` (which must have seen R restarts).
        """
        cfg = self.config
        r, t = pos.shape[:2]
        zero = torch.zeros(r)
        d_ego = (pos - self.ego_xy).norm(dim=-1).masked_fill(~self.ego_valid, float("inf"))  # [R, T]
        tau = cfg.temperature
        attack = -tau * torch.logsumexp(-d_ego / tau, dim=-1)
        prior = 0.5 * (eps * eps).sum(-1)
        discs = disc_centres(pos, held_heading(vel, self.heading0), self.length, self.width)  # [R, T, 3, 2]
        radius = self.width * 0.5
        agents = zero
        if self._agent_idx is not None:
            frames = torch.arange(t)[None, :, None]
            other = self.agent_discs[frames, self._agent_idx]  # [R, T, k, 3, 2]
            diff = discs[:, :, None, :, None, :] - other[:, :, :, None, :, :]  # [R, T, k, 3, 3, 2]
            dist = torch.sqrt((diff * diff).sum(-1) + 1e-9)
            reach = radius + self.agent_radius[self._agent_idx] + cfg.disc_margin  # [R, T, k]
            valid = self.agent_valid[frames, self._agent_idx]
            pen = torch.relu(reach[..., None, None] - dist) ** 2 * valid[..., None, None]
            agents = pen.sum(dim=(1, 2, 3, 4))
        edges = zero
        if self._edge_idx is not None:
            seg = self.edges[self._edge_idx]  # [R, T, k, 2, 2]
            d_edge = segment_distance(discs[:, :, :, None, :], seg[:, :, None, :, 0], seg[:, :, None, :, 1])
            edges = (torch.relu(radius + cfg.disc_margin - d_edge.min(dim=-1).values) ** 2).sum(dim=(1, 2))
        lanes = zero
        if self._lane_idx is not None:
            seg = self.lanes[self._lane_idx]  # [R, T, k, 2, 2]
            d_lane = segment_distance(pos[:, :, None, :], seg[..., 0, :], seg[..., 1, :]).min(dim=-1).values
            lanes = (torch.relu(d_lane - self.lane_tolerance) ** 2).sum(-1)
        accel = (torch.relu(acc.norm(dim=-1) - cfg.accel_limit) ** 2).sum(-1)
        return {"attack": attack, "prior": prior, "agents": agents, "edges": edges, "lanes": lanes, "accel": accel}

    def total(self, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        """[R] weighted sum of the terms."""
        cfg = self.config
        return (
            cfg.w_attack * terms["attack"]
            + cfg.w_prior * terms["prior"]
            + cfg.w_agents * terms["agents"]
            + cfg.w_edges * terms["edges"]
            + cfg.w_lanes * terms["lanes"]
            + cfg.w_accel * terms["accel"]
        )


class StriveGenerator:
    """The `strive` generator; `model` defaults to the shipped CVAE (`assets/strive/cvae.pt`)."""

    def __init__(self, model: CVAEModel | None = None, name: str = "strive", **options: Any):
        self.config = StriveConfig(**options).validate()
        self.model = model if model is not None else load_default_cvae()
        self.name = name

    def _decode(self, context: AgentContext, eps: torch.Tensor, objective: StriveObjective | None):
        """Scene-frame positions, velocities [R, T, 2] and knots [R, K, 2] of normalised latents eps [R, Z]."""
        z = context.mu + torch.exp(context.logstd) * eps
        local, vel, acc = self.model.decode_local(context, z)
        if objective is None:
            return local, vel, acc
        return objective.to_scene(local) + objective.origin, objective.to_scene(vel), acc

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        start = time.perf_counter()
        cfg = self.config
        opp, sdc = scenario.adversary, scenario.sdc
        ego, ego_source = ego_samples(scenario, ego_buffer, 1, False)
        ego_xyyaw, ego_valid = ego.xyyaw[-1], ego.valid[-1]
        gen = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        context = self.model.context(scenario, opp)
        n_latent = self.model.config.latent
        eps0 = torch.cat([torch.zeros(1, n_latent), torch.randn(cfg.init_samples, n_latent, generator=gen)])
        with torch.no_grad():
            local, _, _ = self._decode(context, eps0, None)
        scene0 = to_scene(local.numpy().astype(np.float64), context.origin, context.heading)
        pts = np.concatenate([scene0.reshape(-1, 2), ego_xyyaw[ego_valid, :2]])
        region = (pts.min(axis=0) - REGION_MARGIN, pts.max(axis=0) + REGION_MARGIN)
        objective = StriveObjective(scenario, context, ego_xyyaw[:, :2], ego_valid, region, cfg)
        with torch.no_grad():
            decoded = self._decode(context, eps0, objective)
            objective.refresh(decoded[0])
            init_loss = objective.total(objective.terms(*decoded, eps0))
        order = np.lexsort((np.arange(len(eps0)), init_loss.numpy()))[: cfg.restarts]
        eps = eps0[torch.from_numpy(order)].clone().requires_grad_(True)
        opt = torch.optim.Adam([eps], lr=cfg.lr)
        for step in range(cfg.iterations):
            pos, vel, acc = self._decode(context, eps, objective)
            if step % cfg.refresh_every == 0:
                objective.refresh(pos)
            loss = objective.total(objective.terms(pos, vel, acc, eps))
            opt.zero_grad(set_to_none=True)
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            final = eps.detach()
            pos, vel, acc = self._decode(context, final, objective)
            objective.refresh(pos)
            terms = objective.terms(pos, vel, acc, final)
            loss = objective.total(terms).numpy().astype(np.float64)
        traj = pos.numpy().astype(np.float64)
        cand = candidate_poses(scenario, opp, np.concatenate([traj, np.zeros(traj.shape[:2] + (1,))], axis=-1))
        cand_size = np.array([scenario.length[opp], scenario.width[opp]], np.float32)
        ego_size = np.array([scenario.length[sdc], scenario.width[sdc]], np.float32)
        first = first_overlap_checks(cand, cand_size, ego_xyyaw[None], ego_valid[None], ego_size, cfg.check_every)[:, 0]
        scores = np.where(first > 0, np.exp(-(loss - loss.min())), 0.0)
        first_sample = np.where(first > 0, (first - 1) * cfg.check_every, N_FUTURE)
        sel = select_candidate(
            scenario,
            cand,
            cand_size,
            scores,
            first_sample,
            closest_approach(cand, ego_xyyaw[None], ego_valid[None], cfg.check_every),
            self_collision=cfg.self_collision,
            allow_removal=cfg.allow_removal,
            tolerance=cfg.tolerance,
        )
        i = sel.index
        extra = {
            "fallback": sel.fallback,
            "ego_source": ego_source,
            "restarts": int(len(order)),
            "iterations": cfg.iterations,
            "n_colliding": int((first > 0).sum()),
            "n_discarded": sel.n_discarded,
            "first_overlap_frame": int(CURRENT_INDEX + 1 + first_sample[i]) if first[i] > 0 else -1,
            "init_sample": int(order[i]),
            "loss": float(loss[i]),
            "init_loss": float(init_loss[order[i]]),
            "terms": {k: float(v[i]) for k, v in terms.items()},
            "n_agents_penalised": objective.n_agents,
            "n_edge_segments": len(objective.edges),
            "n_lane_segments": len(objective.lanes),
        }
        plan = plan_from_positions(
            scenario,
            opp,
            traj[i],
            method=self.name,
            candidate=i,
            score=float(scores[i]),
            removed=sel.removed,
            extra=extra,
        )
        return plan.replace(wall_time_s=time.perf_counter() - start)
