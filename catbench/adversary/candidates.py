"""The candidates every prior-based generator chooses among, and the shared rule that chooses.

CAT (`catbench.adversary.cat`), M2I (`catbench.adversary.m2i`) and STRIVE (`catbench.adversary.strive`) differ in how
they score an opponent's candidate futures; they share what comes before and after the score:
- `prior_candidates` / `candidate_poses`: the traffic prior's M candidates, optionally driven by the bounded tracker
  (`catbench.adversary.tracking`), with the heading the env will show, and P^Op (`opponent_probs`);
- `ego_samples`: the ego rollouts to attack (the buffer's latest, or the logged SDC path);
- `candidate_filter`: the optional off-road / infeasible rejections;
- `select_candidate`: the self-collision rule, the blocker removal and the closest-approach fallback
  (docs/paper_vs_release.md explains where each rule comes from).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, EgoRollouts, logged_ego_rollout
from catbench.adversary.collision import SELF_COLLISION_TOLERANCE, blockers, moving_vehicles
from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.adversary.plausibility import THRESHOLDS, crossing_mask, kinematic_peaks
from catbench.adversary.prior import TrafficPrior
from catbench.adversary.tracking import TrackingConfig, track_candidates
from catbench.constants import N_FUTURE
from catbench.errors import CatbenchError
from catbench.scenario.types import Scenario

CLAMP_RANK = 7
"""With `clamp_modes`, modes ranked CLAMP_RANK..M get the CLAMP_RANK-th probability (the release: 7 of 32)."""


def opponent_probs(probs: np.ndarray, clamp_modes: bool, clamp_rank: int = CLAMP_RANK) -> np.ndarray:
    """[M] P^Op: the prior's probabilities, optionally clamped by rank (ranks >= clamp_rank get its value), normalised.

    The release clamps log-scores sorted by rank and soft-maxes them; clamping probabilities and normalising is the
    same thing. Ties in rank are broken by index (stable sort), so the result is deterministic.
    """
    p = np.asarray(probs, np.float64).copy()
    if p.ndim != 1 or p.size == 0 or np.any(~np.isfinite(p)) or np.any(p < 0):
        raise ValueError("opponent_probs: probabilities must be a non-empty finite non-negative [M] vector")
    if clamp_modes and p.size > clamp_rank:
        order = np.argsort(-p, kind="stable")
        p[order[clamp_rank - 1 :]] = p[order[clamp_rank - 1]]
    total = p.sum()
    return p / total if total > 0 else np.full(p.size, 1.0 / p.size)


@dataclass(frozen=True)
class Selection:
    """The outcome of choosing among scored candidates (pure, testable without a prior).

    Attributes:
      index: chosen candidate.
      score: its score (0 for a fallback).
      removed: agents to remove so the candidate is not blocked.
      fallback: True when no candidate collided usably and the closest approach decided.
      n_discarded: colliding candidates discarded for self-collisions.
    """

    index: int
    score: float
    removed: tuple[int, ...]
    fallback: bool
    n_discarded: int


def selection_rules(cfg: Any) -> dict[str, Any]:
    """A generator config's rules for `select_candidate` (its `self_collision`, `allow_removal`, `tolerance`)."""
    return {"self_collision": cfg.self_collision, "allow_removal": cfg.allow_removal, "tolerance": cfg.tolerance}


def select_by_first_check(
    scenario: Scenario, cand: np.ndarray, cand_size: np.ndarray, scores: np.ndarray, first: np.ndarray,
    fallback_distance: np.ndarray, cfg: Any,
) -> tuple[Selection, np.ndarray]:  # fmt: skip
    """`select_candidate` under `cfg`'s rules for candidates whose first colliding check is `first` (1-based
    checks every `cfg.check_every` samples; 0: none), and that first colliding sample (`N_FUTURE`: none)."""
    first_sample = np.where(first > 0, (first - 1) * cfg.check_every, N_FUTURE)
    sel = select_candidate(scenario, cand, cand_size, scores, first_sample, fallback_distance, **selection_rules(cfg))
    return sel, first_sample


def select_candidate(
    scenario: Scenario,
    cand_xyyaw: np.ndarray,
    cand_size: np.ndarray,
    scores: np.ndarray,
    first_sample: np.ndarray,
    fallback_distance: np.ndarray,
    *,
    rejected: np.ndarray | None = None,
    self_collision: bool = True,
    allow_removal: bool = True,
    tolerance: float = SELF_COLLISION_TOLERANCE,
    opponent: int | None = None,
) -> Selection:
    """Apply the self-collision rule, the removal rule and the fallback to scored candidates.

    first_sample [M]: future sample index of each candidate's first overlap with any weighted rollout (F if none);
    blockers are searched over the samples before it. fallback_distance [M]: closest approach to the ego (m), which
    decides when no candidate is usable. rejected [M]: candidates an option filters out (off-road, infeasible);
    they are never chosen unless every candidate is rejected. opponent: the agent whose candidates these are (default
    the scenario's adversary; CAT-VRU's is a pedestrian or cyclist), never its own blocker.
    """
    m = cand_xyyaw.shape[0]
    rejected = np.zeros(m, np.bool_) if rejected is None else np.asarray(rejected, np.bool_)
    if rejected.all():
        rejected = np.zeros(m, np.bool_)
    colliding = (scores > 0) & ~rejected
    if self_collision:
        block = blockers(scenario, cand_xyyaw, cand_size, first_sample, tolerance, opponent)  # [M, A]
    else:
        block = np.zeros((m, scenario.n_agents), np.bool_)
    blocked = block.any(axis=1)
    usable = colliding & ~blocked
    if usable.any():
        best = int(np.argmax(np.where(usable, scores, -1.0)))
        return Selection(best, float(scores[best]), (), False, int((colliding & blocked).sum()))
    n_discarded = int(colliding.sum())
    if colliding.any() and allow_removal:
        movable = moving_vehicles(scenario)
        counts = block.sum(axis=1)
        removable = colliding & ~np.any(block & ~movable[None, :], axis=1)
        if removable.any():
            # Fewest removals first, then the higher score, then the lower index.
            order = np.lexsort((np.arange(m), -scores, np.where(removable, counts, np.iinfo(np.int64).max)))
            best = int(order[0])
            removed = tuple(int(a) for a in np.flatnonzero(block[best]))
            return Selection(best, float(scores[best]), removed, False, n_discarded)
    dist = np.asarray(fallback_distance, np.float64)
    clear = ~rejected
    if self_collision:
        full = np.full(m, cand_xyyaw.shape[1])
        clear &= ~blockers(scenario, cand_xyyaw, cand_size, full, tolerance, opponent).any(axis=1)
    if clear.any():
        dist = np.where(clear, dist, np.inf)
    best = int(np.argmin(dist))
    return Selection(best, 0.0, (), True, n_discarded)


def candidate_poses(
    scenario: Scenario, opponent: int, trajectories: np.ndarray, tracking: TrackingConfig | None = None
) -> np.ndarray:
    """[M, F, 3] float32 candidate poses with the plan estimator's heading (the yaw the env will show).

    With `tracking`, the positions are those of the bounded tracker following each trajectory from the opponent's
    logged frame-10 state; without it, the trajectories' own positions.
    """
    traj = np.asarray(trajectories)
    if traj.ndim != 3 or traj.shape[1:] != (N_FUTURE, 3) or not np.all(np.isfinite(traj)):
        raise CatbenchError(f"{scenario.scenario_id}: prior trajectories must be finite [M, {N_FUTURE}, 3]")
    xy = traj[..., :2] if tracking is None else track_candidates(scenario, opponent, traj[..., :2], tracking)
    context_xy, context_yaw = logged_context(scenario, opponent)
    kin = future_kinematics(context_xy, context_yaw, xy, scenario.dt)
    return np.concatenate([xy, kin.yaw[..., 1:, None]], axis=-1).astype(np.float32)


def prior_candidates(
    prior: TrafficPrior, scenario: Scenario, opponent: int, num_modes: int, clamp_modes: bool, kinematic_tracking: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The opponent's prior candidates as CAT and M2I use them: poses [M, F, 3] (tracked when `kinematic_tracking`),
    the prior's probabilities [M] and P^Op [M] (`opponent_probs`)."""
    trajectories, probs = prior.predict(scenario, opponent, num_modes=num_modes)
    cand = candidate_poses(scenario, opponent, trajectories, TrackingConfig() if kinematic_tracking else None)
    return cand, np.asarray(probs), opponent_probs(probs, clamp_modes)


def candidate_filter(
    scenario: Scenario, opponent: int, cand_xyyaw: np.ndarray, offroad: bool, infeasible: bool
) -> np.ndarray:
    """[M] bool: candidates rejected by the optional filters (off-road boxes; peaks over `THRESHOLDS`)."""
    rejected = np.zeros(cand_xyyaw.shape[0], np.bool_)
    if offroad:
        size = float(scenario.length[opponent]), float(scenario.width[opponent])
        rejected |= crossing_mask(cand_xyyaw, *size, scenario.road_map.edge_segments())
    if infeasible:
        context_xy, context_yaw = logged_context(scenario, opponent)
        accel, yaw_rate, curvature = kinematic_peaks(context_xy, context_yaw, cand_xyyaw[..., :2], scenario.dt)
        th = THRESHOLDS
        rejected |= (accel > th.accel) | (yaw_rate > th.yaw_rate) | (curvature > th.curvature)
    return rejected


def ego_samples(
    scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, n_ego: int, open_loop: bool
) -> tuple[EgoRollouts, str]:
    """The rollouts to attack: the buffer's latest `n_ego`, or the logged SDC path when open-loop or empty."""
    if not open_loop and ego_buffer is not None and scenario.scenario_id in ego_buffer:
        return ego_buffer.rollouts(scenario.scenario_id, n_ego), "buffer"
    log = logged_ego_rollout(scenario)
    if log is None:
        raise CatbenchError(f"{scenario.scenario_id}: the logged ego path has under 1 s of valid future to attack")
    return EgoRollouts(log.xyyaw[None], log.valid[None], np.array([np.nan])), "log"
