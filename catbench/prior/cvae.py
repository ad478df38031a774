"""A conditional VAE over one agent's 8 s future: the learned generative traffic model of the STRIVE-like adversary.

STRIVE (Rempe et al., CVPR 2022) attacks a driver by optimising the latent codes of a learned traffic model; this
is that model, reduced to one agent (the opponent) and to what a CPU trains in minutes:

- context c = encode(history, neighbours, map): the traffic prior's agent-centric features
  (`catbench.prior.features.target_features`, a smaller window: `CVAEConfig.features`), one MLP per token kind, then
  `layers` pre-norm blocks in which the target token alone attends to all tokens (linear in the token count, so a
  CPU trains it in minutes); c is the final target token;
- prior p(z | c) = N(mu_p, sigma_p^2) (diagonal, learned), posterior q(z | c, future) = N(mu_q, sigma_q^2);
- decoder future = f(z, c): accelerations at `knots` evenly spaced times over the 8 s (target frame), linearly
  interpolated per frame and integrated twice from the logged frame-10 velocity. Positions are therefore a linear
  map of the decoder's output (`integration_matrices`): smooth, continuous in position and velocity at frame 10,
  and cheap to differentiate in the adversary's latent optimisation;
- likelihood: independent Laplace axes with a learned scale per future frame; the loss is the negative ELBO
  (masked reconstruction NLL + beta * KL(q || p)) per target.

`CVAEModel` wraps a trained network with its config (load / save, scene-frame sampling, the per-scene context the
adversary optimises against). Shipped weights: `assets/strive/cvae.pt` (WOMD-derived: Waymo's non-commercial
terms, see `assets/strive/MODEL_CARD.md`); `$CATBENCH_STRIVE_WEIGHTS` overrides the path.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from catbench.constants import DT, N_FUTURE
from catbench.prior.config import PriorConfig
from catbench.prior.features import (
    AGENT_FEATURES,
    HISTORY,
    N_MAP_TYPES,
    STEP_FEATURES,
    map_chunks,
    stack,
    target_features,
    to_scene,
)
from catbench.prior.model import POS_SCALE, VEL_SCALE
from catbench.prior.optim import laplace_nll
from catbench.prior.predictor import batch_to_torch
from catbench.prior.weights import load_record, save_record
from catbench.scenario.types import Scenario

WEIGHTS_FORMAT = "catbench-strive-cvae/1"
WEIGHTS_ENV_VAR = "CATBENCH_STRIVE_WEIGHTS"
"""Environment variable naming a CVAE weights file to use instead of the shipped one."""

ACC_SCALE = 2.0
"""m/s^2 per unit of the decoder's acceleration output."""

MIN_SCALE = 0.05
"""Smallest Laplace scale of the reconstruction likelihood (m)."""

LOGSTD_RANGE = (-6.0, 2.0)
"""Clamp of the Gaussians' log standard deviations, so the KL stays finite."""

VELOCITY_INDEX = (HISTORY - 1) * STEP_FEATURES + 4
"""Position of the frame-10 vx (then vy) in the target-frame agent features."""


@dataclass(frozen=True)
class CVAEConfig:
    """Network size and the feature window of the CVAE (stored with the weights).

    Attributes:
      hidden: token width D.
      heads, layers: attention heads and attention blocks (target query over all tokens) of the context encoder.
      latent: dimension of z.
      knots: acceleration knots over the 8 s (17: one every 0.5 s, both ends included).
      decoder_hidden: width of the decoder's and the future encoder's MLPs.
      max_lane_chunks, max_edge_chunks, max_neighbours: tokens kept per target (nearest first).
      chunk_points, point_spacing, map_radius, neighbour_radius: the map and neighbour window (see `PriorConfig`).
    """

    hidden: int = 64
    heads: int = 4
    layers: int = 2
    latent: int = 32
    knots: int = 17
    decoder_hidden: int = 384
    max_lane_chunks: int = 48
    max_edge_chunks: int = 24
    max_neighbours: int = 16
    chunk_points: int = 10
    point_spacing: float = 2.0
    map_radius: float = 60.0
    neighbour_radius: float = 60.0

    def validate(self) -> CVAEConfig:
        if min(self.hidden, self.heads, self.layers, self.latent, self.decoder_hidden) < 1 or self.knots < 2:
            raise ValueError("cvae config: sizes must be >= 1 and knots >= 2")
        if self.hidden % self.heads:
            raise ValueError("cvae config: hidden must be a multiple of heads")
        return self

    def features(self) -> PriorConfig:
        """The traffic prior's feature config with this window (the prior's own defaults elsewhere)."""
        return PriorConfig(
            hidden=self.hidden,
            max_lane_chunks=self.max_lane_chunks,
            max_edge_chunks=self.max_edge_chunks,
            max_neighbours=self.max_neighbours,
            chunk_points=self.chunk_points,
            point_spacing=self.point_spacing,
            map_radius=self.map_radius,
            neighbour_radius=self.neighbour_radius,
        )

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, record: dict[str, object]) -> CVAEConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(record) - names
        if unknown:
            raise ValueError(f"cvae config: unknown fields {sorted(unknown)}")
        return cls(**record).validate()  # type: ignore[arg-type]


def default_config() -> CVAEConfig:
    return CVAEConfig()


def integration_matrices(
    knots: int, n_frames: int = N_FUTURE, dt: float = DT
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, V, A) [T, K]: positions, velocities and accelerations of frames 1..T from K knot accelerations.

    Knot k sits at frame k * T / (K - 1) after frame 10; the acceleration of frame t is the linear interpolation of
    the knots (a = A @ knots), velocity v_t = v_0 + dt * sum_{s<=t} a_s and position p_t = t dt v_0 + dt *
    sum_{s<=t} v_s (the v_0 terms are added by the caller), so p = t dt v_0 + P @ knots and v = v_0 + V @ knots.
    """
    t = np.arange(1, n_frames + 1, dtype=np.float64)
    knot_t = np.linspace(0.0, n_frames, knots)
    hat = np.zeros((n_frames, knots))
    for k in range(knots):
        basis = np.zeros(knots)
        basis[k] = 1.0
        hat[:, k] = np.interp(t, knot_t, basis)
    lower = np.tril(np.ones((n_frames, n_frames)))
    vel = dt * lower @ hat
    pos = dt * lower @ vel
    return pos, vel, hat


def gaussian_kl(mu_q: torch.Tensor, logstd_q: torch.Tensor, mu_p: torch.Tensor, logstd_p: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_q, sigma_q^2) || N(mu_p, sigma_p^2)) of diagonal Gaussians, summed over the last axis (>= 0)."""
    var_ratio = torch.exp(2.0 * (logstd_q - logstd_p))
    mahal = ((mu_q - mu_p) * torch.exp(-logstd_p)) ** 2
    return 0.5 * (var_ratio + mahal - 1.0 - 2.0 * (logstd_q - logstd_p)).sum(-1)


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LayerNorm(hidden), nn.ReLU(), nn.Linear(hidden, n_out))


def _agent_scale() -> torch.Tensor:
    step = torch.tensor([POS_SCALE, POS_SCALE, 1.0, 1.0, VEL_SCALE, VEL_SCALE, 1.0])
    n_rest = AGENT_FEATURES - HISTORY * STEP_FEATURES - 2
    return torch.cat([step.repeat(HISTORY), torch.ones(n_rest), torch.tensor([5.0, 5.0])])


def current_velocity(agent: torch.Tensor) -> torch.Tensor:
    """[B, 2] target-frame velocity at frame 10 from agent features [B, AGENT_FEATURES] (m/s)."""
    return agent[:, VELOCITY_INDEX : VELOCITY_INDEX + 2]


class TrajectoryCVAE(nn.Module):
    """Context encoder, prior and posterior heads, and the integrating decoder (see the module docstring)."""

    def __init__(self, config: CVAEConfig):
        super().__init__()
        config.validate()
        d, h = config.hidden, config.decoder_hidden
        self.config = config
        self.register_buffer("agent_scale", _agent_scale(), persistent=False)
        self.agent_enc = _mlp(AGENT_FEATURES, d, d)
        self.chunk_enc = _mlp(config.chunk_points * 5, d, d)
        self.map_type = nn.Embedding(N_MAP_TYPES, d)
        self.role = nn.Embedding(3, d)  # target, neighbour, map
        self.token_norm = nn.LayerNorm(d)
        self.attend = nn.ModuleList(
            nn.MultiheadAttention(d, config.heads, batch_first=True) for _ in range(config.layers)
        )
        self.query_norm = nn.ModuleList(nn.LayerNorm(d) for _ in range(config.layers))
        self.ffn = nn.ModuleList(
            nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 2 * d), nn.ReLU(), nn.Linear(2 * d, d))
            for _ in range(config.layers)
        )
        self.norm = nn.LayerNorm(d)
        self.prior_head = _mlp(d, d, 2 * config.latent)
        self.future_enc = nn.Sequential(nn.Linear(N_FUTURE * 3, h), nn.ReLU(), nn.Linear(h, d))
        self.post_head = _mlp(2 * d, d, 2 * config.latent)
        self.decoder = nn.Sequential(
            nn.Linear(config.latent + d, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, config.knots * 2)
        )
        self.log_scale = nn.Parameter(torch.zeros(N_FUTURE))
        pos, vel, acc = integration_matrices(config.knots)
        self.register_buffer("pos_matrix", torch.from_numpy(pos).float(), persistent=False)
        self.register_buffer("vel_matrix", torch.from_numpy(vel).float(), persistent=False)
        self.register_buffer("acc_matrix", torch.from_numpy(acc).float(), persistent=False)
        self.register_buffer("time_s", torch.arange(1, N_FUTURE + 1, dtype=torch.float32) * DT, persistent=False)

    def _chunks(self, pts: torch.Tensor, mask: torch.Tensor, types: torch.Tensor) -> torch.Tensor:
        x = torch.cat([pts[..., :2] / POS_SCALE, pts[..., 2:], mask[..., None].float()], dim=-1)
        return self.chunk_enc(x.flatten(-2)) + self.map_type(types)

    def context(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """[B, D] context of each target from its feature batch (history, neighbours, lanes, road edges)."""
        b = batch["agent"].shape[0]
        target = self.agent_enc(batch["agent"] / self.agent_scale)[:, None] + self.role.weight[0]
        nbr = self.agent_enc(batch["nbr"] / self.agent_scale) + self.role.weight[1]
        lane = self._chunks(batch["lane"], batch["lane_mask"], batch["lane_type"]) + self.role.weight[2]
        edge = self._chunks(batch["edge"], batch["edge_mask"], batch["edge_type"]) + self.role.weight[2]
        tokens = torch.cat([target, nbr, lane, edge], dim=1)
        present = torch.cat(
            [
                torch.ones(b, 1, dtype=torch.bool),
                batch["nbr_mask"],
                batch["lane_mask"].any(-1),
                batch["edge_mask"].any(-1),
            ],
            dim=1,
        )
        keys = self.token_norm(tokens)
        query = tokens[:, :1]
        for attend, norm, ffn in zip(self.attend, self.query_norm, self.ffn, strict=True):
            query = query + attend(norm(query), keys, keys, key_padding_mask=~present, need_weights=False)[0]
            query = query + ffn(query)
        return self.norm(query[:, 0])

    def _gaussian(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logstd = out.chunk(2, dim=-1)
        return mu, logstd.clamp(*LOGSTD_RANGE)

    def prior(self, ctx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_p, log sigma_p) [B, Z] of p(z | context)."""
        return self._gaussian(self.prior_head(ctx))

    def posterior(
        self, ctx: torch.Tensor, future: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_q, log sigma_q) [B, Z] of q(z | context, future [B, 80, 2] target frame, mask [B, 80])."""
        m = mask.float()[..., None]
        x = torch.cat([future / POS_SCALE * m, m], dim=-1).flatten(1)
        return self._gaussian(self.post_head(torch.cat([ctx, self.future_enc(x)], dim=-1)))

    def decode(
        self, z: torch.Tensor, ctx: torch.Tensor, v0: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Positions, velocities and accelerations [B, R, 80, 2] of frames 11..90 (target frame) of z [B, R, Z].

        ctx [B, D] and v0 [B, 2] (frame-10 velocity) are shared by the R latents of a target.
        """
        b, r, _ = z.shape
        h = torch.cat([z, ctx[:, None].expand(b, r, ctx.shape[-1])], dim=-1)
        knots = self.decoder(h).reshape(b, r, self.config.knots, 2) * ACC_SCALE
        v0 = v0[:, None, None, :]
        pos = self.time_s[:, None] * v0 + torch.einsum("tk,brkc->brtc", self.pos_matrix, knots)
        vel = v0 + torch.einsum("tk,brkc->brtc", self.vel_matrix, knots)
        return pos, vel, torch.einsum("tk,brkc->brtc", self.acc_matrix, knots)

    def scale(self) -> torch.Tensor:
        """[80] Laplace scale of each future frame (m)."""
        return nn.functional.softplus(self.log_scale) + MIN_SCALE

    def loss_terms(self, batch: dict[str, torch.Tensor], generator: torch.Generator) -> dict[str, torch.Tensor]:
        """Per-target negative-ELBO terms [B]: masked reconstruction NLL (posterior sample) and KL(q || p)."""
        ctx = self.context(batch)
        mu_p, ls_p = self.prior(ctx)
        mu_q, ls_q = self.posterior(ctx, batch["future"], batch["future_mask"])
        eps = torch.randn(mu_q.shape, generator=generator)
        z = mu_q + torch.exp(ls_q) * eps
        pos, _, _ = self.decode(z[:, None], ctx, current_velocity(batch["agent"]))
        recon = laplace_nll(pos[:, 0], self.scale(), batch["future"], batch["future_mask"])
        return {"recon": recon, "kl": gaussian_kl(mu_q, ls_q, mu_p, ls_p)}


@dataclass(frozen=True, eq=False)
class AgentContext:
    """What the CVAE knows of one agent of one scene, computed once (no gradient) and reused for every decode.

    Attributes:
      ctx: [1, D] context; mu, logstd: [Z] its prior p(z | context); v0: [1, 2] frame-10 velocity (target frame).
      origin: [2] float64 frame-10 position, heading: frame-10 yaw (the target frame in the scene).
    """

    ctx: torch.Tensor
    mu: torch.Tensor
    logstd: torch.Tensor
    v0: torch.Tensor
    origin: np.ndarray
    heading: float


class CVAEModel:
    """A trained `TrajectoryCVAE` in evaluation mode, with scene-frame sampling; torch threads are the caller's."""

    def __init__(self, net: TrajectoryCVAE, meta: dict[str, object] | None = None):
        self.net = net.eval()
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.meta = dict(meta or {})
        self.feature_config = net.config.features()

    @property
    def config(self) -> CVAEConfig:
        return self.net.config

    @classmethod
    def load(cls, path: str | Path) -> CVAEModel:
        """Load weights written by `save` (tensors and plain data only: `torch.load(weights_only=True)`)."""
        record = load_record(path, WEIGHTS_FORMAT, "CVAE")
        net = TrajectoryCVAE(CVAEConfig.from_dict(record["config"]))
        net.load_state_dict(record["state_dict"])
        return cls(net, record.get("meta"))

    def save(self, path: str | Path, meta: dict[str, object] | None = None) -> Path:
        """Write the weights, config and `meta` atomically."""
        return save_record(
            path, WEIGHTS_FORMAT, self.config.to_dict(), self.net, meta if meta is not None else self.meta
        )

    def contexts(self, scenario: Scenario, agents: list[int]) -> list[AgentContext]:
        """The contexts and priors of several agents of one scene (one network call; the map resampled once)."""
        chunks = map_chunks(scenario.road_map, self.feature_config)
        records = [target_features(scenario, int(a), chunks, self.feature_config) for a in agents]
        batch = stack(records)
        inputs = batch_to_torch(batch)
        with torch.no_grad():
            ctx = self.net.context(inputs)
            mu, logstd = self.net.prior(ctx)
            v0 = current_velocity(inputs["agent"])
        return [
            AgentContext(
                ctx[i : i + 1], mu[i], logstd[i], v0[i : i + 1], batch["origin"][i], float(batch["heading"][i])
            )
            for i in range(len(agents))
        ]

    def context(self, scenario: Scenario, agent: int) -> AgentContext:
        return self.contexts(scenario, [agent])[0]

    def decode_local(self, context: AgentContext, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Target-frame positions, velocities and accelerations [R, 80, 2] of latents z [R, Z]."""
        pos, vel, acc = self.net.decode(z[None], context.ctx, context.v0)
        return pos[0], vel[0], acc[0]

    def sample(self, scenario: Scenario, agent: int, n: int, generator: torch.Generator | None = None) -> np.ndarray:
        """[n, 80, 2] float64 scene-frame futures (frames 11..90): the prior mean first, then n - 1 prior samples."""
        ctx = self.context(scenario, agent)
        eps = torch.zeros(n, self.config.latent)
        if n > 1:
            eps[1:] = torch.randn(n - 1, self.config.latent, generator=generator)
        with torch.no_grad():
            pos, _, _ = self.decode_local(ctx, ctx.mu + torch.exp(ctx.logstd) * eps)
        return to_scene(pos.numpy().astype(np.float64), ctx.origin, ctx.heading)


def default_weights_path() -> Path:
    """`$CATBENCH_STRIVE_WEIGHTS`, else `assets/strive/cvae.pt` beside the `catbench` package (a checkout)."""
    env = os.environ.get(WEIGHTS_ENV_VAR)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "assets" / "strive" / "cvae.pt"


@functools.lru_cache(maxsize=1)
def _load_cached(path: str, mtime_ns: int) -> CVAEModel:
    return CVAEModel.load(path)


def load_default_cvae() -> CVAEModel:
    """The shipped CVAE (loaded once per process and weights file); needs no WOMD data."""
    path = default_weights_path()
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: STRIVE CVAE weights not found; set ${WEIGHTS_ENV_VAR} or run `python -m catbench strive train`"
        )
    return _load_cached(str(path), path.stat().st_mtime_ns)


__all__ = [
    "AgentContext",
    "CVAEConfig",
    "CVAEModel",
    "TrajectoryCVAE",
    "default_weights_path",
    "gaussian_kl",
    "integration_matrices",
    "load_default_cvae",
]
