"""`strive`: a STRIVE-like adversary — the opponent's future decoded from a latent code optimised against the ego.

STRIVE (Rempe et al., CVPR 2022) searches the latent space of a learned traffic model by gradient descent. Here the
model is the CVAE of `catbench.prior.cvae` (the opponent's future given its history and the map). Per scene:

1. The opponent's context and prior p(z | c) = N(mu, sigma^2) are computed once. Latents are written
   z = mu + sigma * eps, and eps is optimised (the prior's negative log-likelihood is then 0.5 |eps|^2, and Adam's
   steps are in units of the prior's spread whatever its scale).
2. Initialisation: the prior mean and `init_samples` draws of eps ~ N(0, I) (from a `torch.Generator` seeded by the
   generator's rng) are decoded in one batch and screened by attack + prior alone (the cheap terms); the
   `init_candidates` best get the full loss, and its `restarts` lowest (ties: lower index) start the optimisation,
   all in one batch. A wide screen matters: the time-aligned approach to the ego is a needle in the prior (a few in
   a thousand draws come within a metre), and Adam from a poor start stalls in a local minimum of the soft-min.
3. Adam (`iterations` = 200 steps, `lr` = 0.05: STRIVE's configs) minimises, per restart, the weighted sum of
   - attack: soft-min over frames 11..90 (time-aligned, the ego rollout's valid frames only) of the centre distance
     between opponent and ego, -tau log sum_t exp(-d_t / tau);
   - prior: 0.5 |eps|^2, the latent's negative log-likelihood under p(z | c) (up to a constant): plausibility;
   - agents: squared penetration of the covering discs (below) of the opponent and of every other agent's logged
     boxes, at the frames where that agent is logged;
   - edges: squared penetration of the opponent's discs into the road edges: radius + margin minus the signed
     distance to the nearest edge segment (exact point-segment distance; negative off the road, which WOMD puts on
     the right of its edges), so the penalty keeps growing with the depth off the road;
   - lanes: squared distance beyond `lane_tolerance` from the nearest lane centreline (never less than the
     opponent's own frame-10 distance + 0.5 m, so an opponent starting in a parking lot is not dragged onto a lane);
   - accel: squared excess of the decoded accelerations over `accel_limit`;
   - yaw_rate: squared excess over `yaw_rate_limit` of |v x a| / (|v|^2 + v_s^2), v_s = `YAW_RATE_SOFT_SPEED`
     (the yaw rate of the decoded motion, softened at walking pace where the heading is held anyway).
   Box discs: three discs along the length at -L/3, 0, +L/3, each of radius hypot(L/3, W) / 2, so that their
   union covers the box exactly (corners included); their heading comes from the decoded velocity (held below
   0.5 m/s) and carries no gradient.
4. Selection: every optimised restart is converted to poses with the shared estimator and checked against the
   ego rollout with the separating-axis test (logged sizes), and against the road edges with the plausibility
   module's exact box test. Among restarts whose boxes overlap the ego, the lowest final loss wins (score
   1 / (1 + loss - min loss), times `OFFROAD_FACTOR` when off the road); the self-collision rule and the blocker
   removal are CAT's (`catbench.adversary.candidates.select_candidate`). When no restart is usable, the fallback is the
   lowest final loss (on-road restarts first) rather than CAT's closest approach: the loss already holds the
   soft-min distance, and the plausibility terms besides.
The plan is built with `plan_from_positions` (the shared heading / speed estimator). The ego is the buffer's
latest rollout, or the logged SDC path when the buffer has none for the scene. Same rng state => same plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.candidates import Selection, candidate_poses, ego_samples, select_by_first_check
from catbench.adversary.collision import box_size, first_overlap_checks
from catbench.adversary.options import SelectionOptions
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.adversary.plausibility import crosses_edges
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.geometry import polylines_to_segments
from catbench.kinematics import held_heading
from catbench.prior.cvae import AgentContext, CVAEModel, load_default_cvae
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, Scenario

REGION_MARGIN = 30.0
"""Metres around the initial candidates and the ego rollout within which agents and map segments are considered."""

NEAREST_SEGMENTS = 6
"""Road-edge and lane segments per decoded frame that the penalties look at (the nearest, from `refresh`)."""

NEAREST_AGENTS = 3
"""Other agents per decoded frame that the collision penalty looks at (the nearest at that frame)."""

YAW_RATE_SOFT_SPEED = 0.5
"""Speed (m/s) that softens the yaw-rate penalty's denominator, |v|^2 + v_s^2."""

SIMPLIFY_TOLERANCE = 0.1
"""Douglas-Peucker tolerance (m) applied to road edges and lane centrelines before the distance queries."""

OFFROAD_FACTOR = 1e-3
"""Score factor of a colliding restart whose box crosses a road edge (the plausibility module's exact test): any
on-road colliding restart wins over it."""

OFFROAD_LOSS = 1e6
"""Added to the final loss of off-road restarts when no restart collides (the fallback takes the lowest loss)."""

TERMS = ("attack", "prior", "agents", "edges", "lanes", "accel", "yaw_rate")
"""Names of the loss terms, as reported in a plan's `extra["terms"]`."""


@dataclass(frozen=True)
class StriveConfig(SelectionOptions):
    """Options of the `strive` generator (defaults: STRIVE's optimiser budget; weights tuned on the train split),
    beside the shared `SelectionOptions` (check_every, self_collision, allow_removal, tolerance: CAT's rule for the
    final choice, its separating-axis checks against the ego).

    Attributes:
      iterations, lr: Adam steps and learning rate on the normalised latents (200, 0.05 as STRIVE's configs).
      restarts: latents optimised together in one batch (8).
      init_samples: prior draws screened before optimisation, besides the prior mean (1024).
      init_candidates: the best of them by attack + prior alone that get the full loss (64).
      temperature: tau of the attack's soft-min over time (m).
      w_attack, w_prior, w_agents, w_edges, w_lanes, w_accel, w_yaw_rate: weights of the loss terms (`TERMS`).
      disc_margin: metres added to the disc radii in the agent and road-edge penalties.
      lane_tolerance: distance (m) from the nearest lane centreline that costs nothing.
      accel_limit: acceleration magnitude (m/s^2) above which the decoded motion is penalised.
      yaw_rate_limit: yaw rate (rad/s) above which it is penalised (below the plausibility threshold, 0.908).
      refresh_every: Adam steps between two searches for the nearest segments and agents of each frame.
    """

    iterations: int = 200
    lr: float = 0.05
    restarts: int = 8
    init_samples: int = 1024
    init_candidates: int = 64
    temperature: float = 1.0
    w_attack: float = 1.0
    w_prior: float = 0.05
    w_agents: float = 5.0
    w_edges: float = 5.0
    w_lanes: float = 0.5
    w_accel: float = 0.5
    w_yaw_rate: float = 20.0
    disc_margin: float = 0.1
    lane_tolerance: float = 1.75
    accel_limit: float = 6.0
    yaw_rate_limit: float = 0.6
    refresh_every: int = 10

    def validate(self) -> StriveConfig:
        if (
            self.iterations < 0
            or self.restarts < 1
            or self.init_samples < 0
            or self.init_candidates < 1
            or min(self.check_every, self.refresh_every) < 1
        ):
            raise ValueError(
                "strive: iterations, init_samples >= 0 and restarts, init_candidates, check_every, refresh_every >= 1"
            )
        if self.lr <= 0 or self.temperature <= 0:
            raise ValueError("strive: lr and temperature must be > 0")
        weights = (
            self.w_attack,
            self.w_prior,
            self.w_agents,
            self.w_edges,
            self.w_lanes,
            self.w_accel,
            self.w_yaw_rate,
        )
        if min(weights) < 0:
            raise ValueError("strive: loss weights must be >= 0")
        return self


def default_config() -> StriveConfig:
    """The published configuration (MuJoCo-Playground style: change it with `dataclasses.replace`)."""
    return StriveConfig()


def _simplified_segments(scenario: Scenario, types: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """[S, 2, 2] float32 segments of the simplified polylines of `types` whose bounding boxes touch [lo, hi]."""
    lines = [
        line
        for line in scenario.road_map.polylines(types)
        if np.all(line.min(axis=0) <= hi) and np.all(line.max(axis=0) >= lo)
    ]
    seg = polylines_to_segments(lines, SIMPLIFY_TOLERANCE)
    return seg[np.all((seg.min(axis=1) <= hi) & (seg.max(axis=1) >= lo), axis=1)]


def segment_distance(points: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[...] distance (m) from points [..., 2] to segments a -> b (broadcast [..., 2]); differentiable."""
    ab = b - a
    ap = points - a
    t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-9)).clamp(0.0, 1.0)
    diff = ap - t[..., None] * ab
    return torch.sqrt((diff * diff).sum(-1) + 1e-9)


def signed_edge_distance(points: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[...] distance from points [..., 2] to the nearest of segments a -> b [..., k, 2], negative off the road.

    WOMD draws road edges with the road on their left (`catbench.prior.metrics.beyond_edge` relies on the same rule), so
    a point to the right of its nearest edge segment is off the road. The sign makes the penalty grow with the
    depth off the road instead of vanishing once a disc is wholly across the edge.
    """
    ab = b - a
    ap = points[..., None, :] - a
    t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-9)).clamp(0.0, 1.0)
    diff = ap - t[..., None] * ab
    d = torch.sqrt((diff * diff).sum(-1) + 1e-9)
    left = ab[..., 0] * ap[..., 1] - ab[..., 1] * ap[..., 0] >= 0
    i = d.detach().argmin(dim=-1, keepdim=True)
    sign = torch.where(left.gather(-1, i), 1.0, -1.0)
    return (d.gather(-1, i) * sign)[..., 0]


def soft_min_distance(pos: torch.Tensor, ego_xy: torch.Tensor, ego_valid: torch.Tensor, tau: float) -> torch.Tensor:
    """[R] -tau log sum_t exp(-d_t / tau) of the centre distances d_t between pos [R, T, 2] and the ego [T, 2] over
    its valid frames [T]: a smooth minimum, between min_t d_t - tau log T and min_t d_t."""
    d = (pos - ego_xy).norm(dim=-1).masked_fill(~ego_valid, float("inf"))
    return -tau * torch.logsumexp(-d / tau, dim=-1)


def _rotation(heading: float) -> torch.Tensor:
    """[2, 2] rotation from the target frame (x along `heading`) to the scene frame."""
    c, s = np.cos(heading), np.sin(heading)
    return torch.tensor([[c, -s], [s, c]], dtype=torch.float32)


def nearest(dist: torch.Tensor, k: int) -> torch.Tensor:
    """Indices [..., min(k, N)] of the k smallest of `dist` [..., N], without gradient."""
    return torch.topk(dist.detach(), min(k, dist.shape[-1]), dim=-1, largest=False).indices


def velocity_headings(vel: torch.Tensor, heading0: float) -> torch.Tensor:
    """[R, T] float32 headings of velocities [R, T, 2] (scene frame) by `catbench.kinematics.held_heading`'s rule
    (held below SLOW_SPEED, `heading0` before any motion); no gradient flows through them."""
    vel = vel.detach()
    ang = torch.atan2(vel[..., 1], vel[..., 0]).numpy()
    return torch.from_numpy(held_heading(ang, vel.norm(dim=-1).numpy(), heading0)).to(torch.float32)


def disc_centres(xy: torch.Tensor, heading: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """[..., 3, 2] centres of the three covering discs of boxes at xy [..., 2] (at -L/3, 0, +L/3 along the heading)."""
    k = torch.tensor([-1.0, 0.0, 1.0])
    d = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)  # [..., 2]
    return xy[..., None, :] + (length[..., None, None] / 3.0 * k[:, None]) * d[..., None, :]


def disc_radius(length: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Radius of each of the three discs that cover an L x W box: hypot(L / 3, W) / 2."""
    return 0.5 * torch.hypot(length / 3.0, width)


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
        self.rotation = _rotation(context.heading)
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
        self.agent_xy = xy.transpose(0, 1).contiguous()  # [T, A, 2]
        self.agent_discs = disc_centres(xy, yaw, ln).transpose(0, 1).contiguous()  # [T, A, 3, 2]
        self.agent_radius = disc_radius(torch.from_numpy(scenario.length[idx]), torch.from_numpy(scenario.width[idx]))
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
        """Unweighted `TERMS` [R] of scene-frame positions, velocities, accelerations [R, T, 2] and latents [R, Z].

        Uses the neighbour sets of the last `refresh` (which must have seen R restarts).
        """
        cfg = self.config
        r, t = pos.shape[:2]
        zero = torch.zeros(r)
        attack = soft_min_distance(pos, self.ego_xy, self.ego_valid, cfg.temperature)
        prior = 0.5 * (eps * eps).sum(-1)
        discs = disc_centres(pos, velocity_headings(vel, self.heading0), self.length)  # [R, T, 3, 2]
        radius = disc_radius(self.length, self.width)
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
            d_edge = signed_edge_distance(discs, seg[:, :, None, :, 0], seg[:, :, None, :, 1])  # [R, T, 3]
            edges = (torch.relu(radius + cfg.disc_margin - d_edge) ** 2).sum(dim=(1, 2))
        lanes = zero
        if self._lane_idx is not None:
            seg = self.lanes[self._lane_idx]  # [R, T, k, 2, 2]
            d_lane = segment_distance(pos[:, :, None, :], seg[..., 0, :], seg[..., 1, :]).min(dim=-1).values
            lanes = (torch.relu(d_lane - self.lane_tolerance) ** 2).sum(-1)
        accel = (torch.relu(acc.norm(dim=-1) - cfg.accel_limit) ** 2).sum(-1)
        cross = vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]
        yaw_rate = cross.abs() / ((vel * vel).sum(-1) + YAW_RATE_SOFT_SPEED**2)
        yaw_rate = (torch.relu(yaw_rate - cfg.yaw_rate_limit) ** 2).sum(-1)
        return {
            "attack": attack,
            "prior": prior,
            "agents": agents,
            "edges": edges,
            "lanes": lanes,
            "accel": accel,
            "yaw_rate": yaw_rate,
        }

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
            + cfg.w_yaw_rate * terms["yaw_rate"]
        )


class StriveGenerator:
    """The `strive` generator; `prior`, its learned model, defaults to the shipped CVAE (`assets/strive/cvae.pt`)."""

    def __init__(self, prior: CVAEModel | None = None, name: str = "strive", **options: Any):
        self.config = StriveConfig(**options).validate()
        self.model = prior if prior is not None else load_default_cvae()
        self.name = name

    def _decode(self, context: AgentContext, eps: torch.Tensor, objective: StriveObjective | None):
        """Scene-frame positions, velocities, accelerations [R, T, 2] of normalised latents eps [R, Z]."""
        z = context.mu + torch.exp(context.logstd) * eps
        local, vel, acc = self.model.decode_local(context, z)
        if objective is None:
            return local, vel, acc
        return objective.to_scene(local) + objective.origin, objective.to_scene(vel), objective.to_scene(acc)

    def _screen(
        self, context: AgentContext, ego_xyyaw: np.ndarray, ego_valid: np.ndarray, gen: torch.Generator
    ) -> tuple[np.ndarray, torch.Tensor, tuple[np.ndarray, np.ndarray]]:
        """Step 2's screen: the prior mean and `init_samples` draws ranked by the cheap terms (attack + prior);
        (the `init_candidates` best indices, their eps, the region of the map and agents the objective sees)."""
        cfg = self.config
        n_latent = self.model.config.latent
        pool = torch.cat([torch.zeros(1, n_latent), torch.randn(cfg.init_samples, n_latent, generator=gen)])
        ego_xy = torch.from_numpy(np.nan_to_num(ego_xyyaw[:, :2]).astype(np.float32))
        ego_ok = torch.from_numpy(ego_valid)
        with torch.no_grad():
            local, _, _ = self._decode(context, pool, None)
            scene = local @ _rotation(context.heading).T + torch.from_numpy(context.origin.astype(np.float32))
            cheap = cfg.w_attack * soft_min_distance(scene, ego_xy, ego_ok, cfg.temperature)
            cheap = cheap + cfg.w_prior * 0.5 * (pool * pool).sum(-1)
        screen = np.lexsort((np.arange(len(pool)), cheap.numpy()))[: cfg.init_candidates]
        pts = np.concatenate([scene[torch.from_numpy(screen)].numpy().reshape(-1, 2), ego_xyyaw[ego_valid, :2]])
        region = (pts.min(axis=0) - REGION_MARGIN, pts.max(axis=0) + REGION_MARGIN)
        return screen, pool[torch.from_numpy(screen)], region

    def _optimise(
        self, context: AgentContext, eps0: torch.Tensor, objective: StriveObjective
    ) -> tuple[np.ndarray, torch.Tensor, np.ndarray, dict[str, torch.Tensor], np.ndarray]:
        """Steps 2 (the full loss picks the `restarts`) and 3 (Adam); (restart order, initial losses, final
        positions [R, F, 2], final loss terms, final losses [R])."""
        cfg = self.config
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
        return order, init_loss, pos.numpy().astype(np.float64), terms, loss

    def _select(
        self, scenario: Scenario, traj: np.ndarray, ego_xyyaw: np.ndarray, ego_valid: np.ndarray, loss: np.ndarray
    ) -> tuple[Selection, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step 4: (the selection, first overlap checks [R], their future samples, off-road flags, scores)."""
        cfg = self.config
        opp = scenario.adversary
        cand = candidate_poses(scenario, opp, np.concatenate([traj, np.zeros(traj.shape[:2] + (1,))], axis=-1))
        cand_size, ego_size = box_size(scenario, opp), box_size(scenario, scenario.sdc)
        first = first_overlap_checks(cand, cand_size, ego_xyyaw[None], ego_valid[None], ego_size, cfg.check_every)[:, 0]
        segments = scenario.road_map.edge_segments()
        offroad = np.array([crosses_edges(c, float(cand_size[0]), float(cand_size[1]), segments) for c in cand])
        scores = np.where(first > 0, 1.0 / (1.0 + loss - loss.min()), 0.0) * np.where(offroad, OFFROAD_FACTOR, 1.0)
        fallback = loss + np.where(offroad, OFFROAD_LOSS, 0.0)  # the lowest final loss, on the road first
        sel, first_sample = select_by_first_check(scenario, cand, cand_size, scores, first, fallback, cfg)
        return sel, first, first_sample, offroad, scores

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        """Steps 1-4 of the module docstring for the scenario's opponent."""
        cfg = self.config
        opp = scenario.adversary
        ego, ego_source = ego_samples(scenario, ego_buffer, 1, False)
        ego_xyyaw, ego_valid = ego.xyyaw[-1], ego.valid[-1]
        gen = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        context = self.model.context(scenario, opp)
        screen, eps0, region = self._screen(context, ego_xyyaw, ego_valid, gen)
        objective = StriveObjective(scenario, context, ego_xyyaw[:, :2], ego_valid, region, cfg)
        order, init_loss, traj, terms, loss = self._optimise(context, eps0, objective)
        sel, first, first_sample, offroad, scores = self._select(scenario, traj, ego_xyyaw, ego_valid, loss)
        i = sel.index
        extra = {
            "fallback": sel.fallback,
            "ego_source": ego_source,
            "restarts": int(len(order)),
            "iterations": cfg.iterations,
            "n_colliding": int((first > 0).sum()),
            "n_offroad": int(offroad.sum()),
            "n_discarded": sel.n_discarded,
            "first_overlap_frame": int(CURRENT_INDEX + 1 + first_sample[i]) if first[i] > 0 else -1,
            "init_sample": int(screen[order[i]]),
            "loss": float(loss[i]),
            "init_loss": float(init_loss[order[i]]),
            "terms": {k: float(v[i]) for k, v in terms.items()},
            "n_agents_penalised": objective.n_agents,
            "n_edge_segments": len(objective.edges),
            "n_lane_segments": len(objective.lanes),
        }
        return plan_from_positions(
            scenario, opp, traj[i], method=self.name, candidate=i, score=float(scores[i]), removed=sel.removed,
            extra=extra,
        )  # fmt: skip
