"""Box-overlap queries the generators share: first ego overlap per candidate, blockers, closest approach.

All overlap tests go through the simulator's separating-axis check (`catbench.geometry`), batched so that the
32 candidates x N rollouts x 80 frames of a CAT call are one vectorised call. Boxes use the logged length and width
of each track (the release, the authors' code, used simulator vehicle classes: docs/paper_vs_release.md).
"""

from __future__ import annotations

import numpy as np

from catbench.geometry import boxes_overlap
from catbench.scenario.types import AgentType, Scenario

SELF_COLLISION_TOLERANCE = 0.2
"""Metres shaved off every side of both boxes when testing a candidate against non-target agents.

Logged boxes of neighbouring cars touch or overlap by a few decimetres in dense traffic (label noise), and prior
candidates graze them the same way; only overlaps deeper than ~2 x 0.2 m count as self-collisions."""

PARKED_DISPLACEMENT = 1.0
"""A vehicle whose valid logged positions all stay within this distance (m) of its first is parked: never removed."""


def box_size(scenario: Scenario, agent: int) -> np.ndarray:
    """[2] float32 (length, width) of an agent's box: its logged size, the one every overlap test uses."""
    return np.array([scenario.length[agent], scenario.width[agent]], np.float32)


def _boxes(xyyaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """[..., 5] float32 boxes (x, y, yaw, length, width) from [..., 3] poses and broadcastable [..., 2] sizes."""
    xyyaw = np.asarray(xyyaw, np.float32)
    size = np.asarray(size, np.float32)
    shape = np.broadcast_shapes(xyyaw.shape[:-1], size.shape[:-1])
    return np.concatenate(
        [np.broadcast_to(xyyaw, shape + (3,)), np.broadcast_to(size, shape + (2,))], axis=-1, dtype=np.float32
    )


def overlap(a_xyyaw: np.ndarray, a_size: np.ndarray, b_xyyaw: np.ndarray, b_size: np.ndarray) -> np.ndarray:
    """Broadcast separating-axis overlap of boxes a and b: bool [...]; boxes that only touch do not overlap."""
    return boxes_overlap(_boxes(a_xyyaw, a_size), _boxes(b_xyyaw, b_size))


def check_samples(n_frames: int, check_every: int) -> np.ndarray:
    """Future sample indices (0 = frame 11) that are checked: 0, c, 2c, ... (the release: c = 5, 16 checks)."""
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    return np.arange(0, n_frames, check_every)


def first_overlap_checks(
    cand_xyyaw: np.ndarray,
    cand_size: np.ndarray,
    ego_xyyaw: np.ndarray,
    ego_valid: np.ndarray,
    ego_size: np.ndarray,
    check_every: int = 1,
    paired: bool = False,
) -> np.ndarray:
    """[M, N] int: 1-based index k of the first check where candidate i's box overlaps rollout j's, 0 for none.

    cand_xyyaw [M, F, 3], ego_xyyaw [N, F, 3] with ego_valid [N, F]; check k (1-based) tests future sample
    (k - 1) * check_every. Frames where the rollout is not valid (it ended early) are never checked. With
    `paired`, N = M and candidate i is tested against rollout i only: the result is [M].
    """
    samples = check_samples(cand_xyyaw.shape[1], check_every)
    cand = cand_xyyaw[:, samples]
    ego = np.nan_to_num(ego_xyyaw[:, samples])
    valid = ego_valid[:, samples]
    if not paired:
        cand, ego, valid = cand[:, None], ego[None], valid[None]
    hit = overlap(cand, cand_size, ego, ego_size) & valid  # [M, (N,) K]
    first = np.argmax(hit, axis=-1) + 1
    return np.where(hit.any(axis=-1), first, 0)


def closest_approach(
    cand_xyyaw: np.ndarray, ego_xyyaw: np.ndarray, ego_valid: np.ndarray, check_every: int = 1, paired: bool = False
) -> np.ndarray:
    """[M] smallest centre distance (m) between each candidate and any rollout (its own one when `paired`)."""
    samples = check_samples(cand_xyyaw.shape[1], check_every)
    cand, ego, valid = cand_xyyaw[:, samples], ego_xyyaw[:, samples], ego_valid[:, samples]
    if not paired:
        cand, ego, valid = cand[:, None], ego[None], valid[None]
    d = np.where(valid, np.hypot(cand[..., 0] - ego[..., 0], cand[..., 1] - ego[..., 1]), np.inf)
    return d.reshape(d.shape[0], -1).min(axis=-1, initial=np.inf)


def moving_vehicles(scenario: Scenario) -> np.ndarray:
    """[N] bool: vehicles whose logged positions leave a `PARKED_DISPLACEMENT` circle round their first valid one."""
    out = np.zeros(scenario.n_agents, np.bool_)
    for a in np.flatnonzero(scenario.agent_type == AgentType.VEHICLE):
        v = scenario.valid[a]
        if v.sum() < 2:
            continue
        x, y = scenario.x[a, v], scenario.y[a, v]
        out[a] = bool(np.max(np.hypot(x - x[0], y - y[0])) > PARKED_DISPLACEMENT)
    return out


def blockers(
    scenario: Scenario,
    cand_xyyaw: np.ndarray,
    cand_size: np.ndarray,
    before: np.ndarray,
    tolerance: float = SELF_COLLISION_TOLERANCE,
    opponent: int | None = None,
) -> np.ndarray:
    """[M, N_agents] bool: candidate i overlaps agent a (logged, frames 11..) at a future sample < before[i].

    The ego and the opponent (`opponent`, default the scenario's adversary) are never blockers. Both boxes are shrunk
    by `tolerance` on every side. Agents are first culled by centre distance, so the separating-axis test runs only
    on pairs that can touch.
    """
    m, f = cand_xyyaw.shape[:2]
    now = scenario.current_index
    n = scenario.n_agents
    out = np.zeros((m, n), np.bool_)
    opp = scenario.adversary if opponent is None else int(opponent)
    others = np.array([a for a in range(n) if a not in (scenario.sdc, opp)], np.int64)
    if others.size == 0 or m == 0:
        return out
    fut = slice(now + 1, now + 1 + f)
    ox, oy, oyaw = scenario.x[others, fut], scenario.y[others, fut], scenario.yaw[others, fut]
    ovalid = scenario.valid[others, fut]
    osize = np.stack([scenario.length[others], scenario.width[others]], axis=-1) - 2.0 * tolerance
    osize = np.maximum(osize, 0.1)
    csize = np.maximum(np.asarray(cand_size, np.float32) - 2.0 * tolerance, 0.1)
    reach = 0.5 * (np.hypot(*csize) + np.hypot(osize[:, 0], osize[:, 1]))  # [A]
    # Cull: agents never within reach of the candidates' bounding rectangle.
    lo = cand_xyyaw[..., :2].reshape(-1, 2).min(axis=0)
    hi = cand_xyyaw[..., :2].reshape(-1, 2).max(axis=0)
    near_box = (
        ovalid
        & (ox > lo[0] - reach[:, None])
        & (ox < hi[0] + reach[:, None])
        & (oy > lo[1] - reach[:, None])
        & (oy < hi[1] + reach[:, None])
    ).any(axis=1)
    keep = np.flatnonzero(near_box)
    if keep.size == 0:
        return out
    ox, oy, oyaw, ovalid, osize, reach = ox[keep], oy[keep], oyaw[keep], ovalid[keep], osize[keep], reach[keep]
    frames = np.arange(f)
    before_mask = frames[None, :] < np.asarray(before)[:, None]  # [M, F]
    d = np.hypot(cand_xyyaw[:, None, :, 0] - ox[None], cand_xyyaw[:, None, :, 1] - oy[None])  # [M, A', F]
    pairs = (d <= reach[None, :, None]) & ovalid[None] & before_mask[:, None, :]
    ci, ai, fi = np.nonzero(pairs)
    if ci.size == 0:
        return out
    hit = overlap(
        cand_xyyaw[ci, fi],
        csize,
        np.stack([ox[ai, fi], oy[ai, fi], oyaw[ai, fi]], axis=-1),
        osize[ai],
    )
    out[ci[hit], others[keep][ai[hit]]] = True
    return out
