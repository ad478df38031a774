"""The prior's network: a goal-based, map-aware, multi-agent forecaster (DenseTNT-like, small enough for a CPU).

Encoder: an MLP over each map chunk's resampled points (fixed count, in order), an MLP over each agent's flattened
history, an MLP over the influencer's future (the conditional input; absent for marginal prediction), then a pre-norm
transformer over all tokens. Heads: (1) a goal head that scores every dense goal candidate (lane-chunk points and
kinematic endpoints) and regresses an offset from it; (2) a decoder that completes a trajectory (80 steps, Laplace
location and scale per axis) towards a given goal. Training teacher-forces the decoder with the logged endpoint;
inference decodes towards the goals that non-maximum suppression keeps.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from catbench.constants import N_FUTURE
from catbench.prior.config import PriorConfig
from catbench.prior.features import AGENT_FEATURES, HISTORY, N_MAP_TYPES, STEP_FEATURES

POS_SCALE = 20.0
"""Metres per unit of every position fed to the network (keeps inputs near unit scale)."""

VEL_SCALE = 10.0
"""m/s per unit of every velocity fed to the network."""

MIN_SCALE = 0.02
"""Smallest Laplace scale (m), so that the density stays bounded."""


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LayerNorm(hidden), nn.ReLU(), nn.Linear(hidden, n_out))


def _agent_scale() -> torch.Tensor:
    step = torch.tensor([POS_SCALE, POS_SCALE, 1.0, 1.0, VEL_SCALE, VEL_SCALE, 1.0])
    return torch.cat(
        [step.repeat(HISTORY), torch.ones(AGENT_FEATURES - HISTORY * STEP_FEATURES - 2), torch.tensor([5.0, 5.0])]
    )


class PriorNet(nn.Module):
    """Scene encoder plus goal and trajectory heads; inputs are batches from `catbench.prior.features`."""

    def __init__(self, config: PriorConfig):
        super().__init__()
        d = config.hidden
        self.config = config
        self.register_buffer("agent_scale", _agent_scale(), persistent=False)
        self.agent_enc = _mlp(AGENT_FEATURES, d, d)
        self.role = nn.Embedding(4, d)  # target, neighbour, influencer, map
        self.chunk_enc = _mlp(config.chunk_points * 5, d, d)
        self.map_type = nn.Embedding(N_MAP_TYPES, d)
        n_infl = (N_FUTURE // config.influencer_stride) * 3
        self.infl_enc = _mlp(n_infl, d, d)
        layer = nn.TransformerEncoderLayer(d, config.heads, 2 * d, dropout=0.0, batch_first=True, norm_first=True)
        self.fusion = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.goal_ctx = nn.Linear(d, d)
        self.goal_chunk = nn.Linear(d, d, bias=False)
        self.goal_feat = nn.Linear(5, d)
        self.kin_token = nn.Parameter(torch.zeros(d))
        self.goal_out = nn.Sequential(nn.ReLU(), nn.Linear(d, d // 2), nn.ReLU(), nn.Linear(d // 2, 3))
        self.goal_emb = _mlp(2, d, d)
        h = config.decoder_hidden
        self.decoder = nn.Sequential(
            nn.Linear(2 * d, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, N_FUTURE * 4)
        )
        self.register_buffer(
            "time_frac", torch.arange(1, N_FUTURE + 1, dtype=torch.float32) / N_FUTURE, persistent=False
        )

    def _chunks(self, pts: torch.Tensor, mask: torch.Tensor, types: torch.Tensor) -> torch.Tensor:
        """Chunk tokens [B, C, D]: the chunk's resampled points are in order, so one MLP over them flattened."""
        x = torch.cat([pts[..., :2] / POS_SCALE, pts[..., 2:], mask[..., None].float()], dim=-1)
        return self.chunk_enc(x.flatten(-2)) + self.map_type(types)

    def encode(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Context [B, D] of each target and the fused tokens [B, L, D] of its lane chunks."""
        b = batch["agent"].shape[0]
        target = self.agent_enc(batch["agent"] / self.agent_scale)[:, None] + self.role.weight[0]
        nbr = self.agent_enc(batch["nbr"] / self.agent_scale) + self.role.weight[1]
        infl_x = batch["infl"].clone()
        infl_x[..., :2] = infl_x[..., :2] / POS_SCALE
        infl = self.infl_enc(infl_x.reshape(b, -1))[:, None] + self.role.weight[2]
        lane = self._chunks(batch["lane"], batch["lane_mask"], batch["lane_type"]) + self.role.weight[3]
        edge = self._chunks(batch["edge"], batch["edge_mask"], batch["edge_type"]) + self.role.weight[3]
        tokens = torch.cat([target, nbr, infl, lane, edge], dim=1)
        present = torch.cat(
            [
                torch.ones(b, 1, dtype=torch.bool),
                batch["nbr_mask"],
                batch["infl_mask"].reshape(b, 1),
                batch["lane_mask"].any(-1),
                batch["edge_mask"].any(-1),
            ],
            dim=1,
        )
        fused = self.norm(self.fusion(tokens, src_key_padding_mask=~present))
        n_lane = batch["lane"].shape[1]
        start = 2 + batch["nbr"].shape[1]
        return fused[:, 0], fused[:, start : start + n_lane]

    def goals(
        self, ctx: torch.Tensor, lane_tok: torch.Tensor, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Scores [B, G], offsets [B, G, 2], candidate positions [B, G, 2] and mask [B, G] of the goal candidates."""
        b, n_lane, n_pts, _ = batch["lane"].shape
        lane_xy = batch["lane"][..., :2].reshape(b, n_lane * n_pts, 2)
        lane_dir = batch["lane"][..., 2:].reshape(b, n_lane * n_pts, 2)
        kin = batch["kin"]
        xy = torch.cat([lane_xy, kin[..., :2]], dim=1)
        direction = torch.cat([lane_dir, kin[..., 2:]], dim=1)
        is_kin = torch.cat([torch.zeros(b, n_lane * n_pts), torch.ones(b, kin.shape[1])], dim=1)
        mask = torch.cat([batch["lane_mask"].reshape(b, -1), batch["kin_mask"]], dim=1)
        feat = self.goal_feat(torch.cat([xy / POS_SCALE, direction, is_kin[..., None]], dim=-1))
        base = self.goal_ctx(ctx)[:, None]  # [B, 1, D]
        lane_h = feat[:, : n_lane * n_pts].view(b, n_lane, n_pts, -1) + (base + self.goal_chunk(lane_tok))[:, :, None]
        kin_h = feat[:, n_lane * n_pts :] + base + self.goal_chunk(self.kin_token)
        h = torch.cat([lane_h.flatten(1, 2), kin_h], dim=1)
        out = self.goal_out(h)
        scores = out[..., 0].masked_fill(~mask, float("-inf"))
        return scores, out[..., 1:] * 2.0, xy, mask

    def decode(self, ctx: torch.Tensor, goals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Laplace locations and scales [B, M, 80, 2] (m) of the trajectories towards goals [B, M, 2]."""
        b, m, _ = goals.shape
        h = torch.cat([ctx[:, None].expand(b, m, ctx.shape[-1]), self.goal_emb(goals / POS_SCALE)], dim=-1)
        out = self.decoder(h).reshape(b, m, N_FUTURE, 4)
        mean = goals[:, :, None] * self.time_frac[:, None] + out[..., :2] * 5.0
        scale = F.softplus(out[..., 2:]) + MIN_SCALE
        return mean, scale
