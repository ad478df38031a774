"""CAT: factorized safety-critical resampling (the paper's Algorithm 1), and `open_loop` (CAT against the log only).

score_i = P^Op_i * sum_j P^Ego_j * P^Coll_ij, argmax over the M prior candidates of the opponent, where
- P^Op comes from the traffic prior; with `clamp_modes` (the release) the probabilities of the modes ranked 7..M are
  set to the 7th's before normalising, which lifts the tail of unlikely modes;
- P^Ego weights the scenario's buffered ego rollouts: `uniform` (the release, which never computed it) or `policy`
  (the paper: the rollouts' summed action log-likelihoods normalised over the buffer in log space, i.e. a softmax);
  agents without a likelihood (replay, IDM) get uniform weights;
- P^Coll_ij = alpha ** (k * check_every * dt / 0.5 s) at the first check k (1-based) where the two boxes overlap,
  else 0. Check k tests future sample (k - 1) * check_every (frame 11 + that). With check_every = 1 the exponent is
  t / 0.5 s with t the time after frame 10 of the first overlapping frame; with check_every = 5 it is k, the
  release's 0.99 ** k over its 16 checks at frames 11, 16, ..., 86.
Self-collisions: a candidate that overlaps a non-target agent (deeper than `SELF_COLLISION_TOLERANCE`) before its
first overlap with the ego is discarded. If every colliding candidate is discarded, the colliding candidate whose
blockers are fewest, all moving vehicles (never parked ones, pedestrians or cyclists), is used and those vehicles
are removed from the episode (ties: the higher score). Fallback when no candidate is usable: as the release, the
candidate that comes closest (centre distance) to any rollout, preferring candidates that hit no other agent.
Kinematic tracking (`kinematic_tracking`, on): every prior candidate is first driven by a car with bounded
acceleration, yaw rate and curvature (`catbench.adversary.tracking`), so CAT scores and plays paths a car can drive;
off scores the prior's raw decoded positions, as the release does.
On-road preference (`prefer_onroad`, on): among the usable colliding candidates, the best-scoring one whose box
never crosses a road edge is chosen when there is one; otherwise the choice is made as if the rule were off, so the
preference never turns an attack into a miss (the traffic prior's lane routing makes such candidates common; see
`catbench.prior.routing`). Optional filters (`filter_offroad`, `filter_infeasible`, both off) reject candidates before
the choice, falling back to the closest rejected-free candidate when none of the rest collides; when every candidate
is rejected the filters are ignored.
"""

from __future__ import annotations

import functools
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, EgoRollouts, logged_ego_rollout
from catbench.adversary.collision import (
    SELF_COLLISION_TOLERANCE,
    blockers,
    box_size,
    closest_approach,
    first_overlap_checks,
    moving_vehicles,
)
from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.adversary.plausibility import THRESHOLDS, crossing_mask, kinematic_peaks, road_edge_segments
from catbench.adversary.prior import TrafficPrior, default_prior
from catbench.adversary.tracking import TrackingConfig, track_candidates
from catbench.constants import CURRENT_INDEX, DT, N_FUTURE
from catbench.scenario.types import Scenario, ScenarioError

COLLISION_TIME_UNIT = 0.5
"""Seconds per factor alpha in P^Coll = alpha ** (t / 0.5 s): the release's 0.5 s check interval."""

CLAMP_RANK = 7
"""With `clamp_modes`, modes ranked CLAMP_RANK..M get the CLAMP_RANK-th probability (the release: 7 of 32)."""

EGO_WEIGHTINGS = ("uniform", "policy")


@dataclass(frozen=True)
class CATConfig:
    """Options of the `cat` generator (defaults: the paper's M, N, alpha; the release's clamp and weighting).

    Attributes:
      num_modes: M, prior candidates of the opponent (32).
      n_ego: N, the latest buffered rollouts used (5).
      alpha: decay per 0.5 s of the collision likelihood (0.99).
      check_every: frames between overlap checks; 1 checks every frame, 5 reproduces the release's 0.5 s checks.
      clamp_modes: give modes ranked 7..M the 7th's probability before normalising (the release: on).
      ego_weighting: "uniform" (the release) or "policy" (the paper).
      self_collision: discard candidates that hit other agents first (and remove blockers if all are discarded).
      allow_removal: when every colliding candidate is discarded, remove the fewest moving blocking vehicles.
      tolerance: metres shaved off each side of both boxes in the self-collision test.
      open_loop: ignore the buffer and attack the logged ego path (the `open_loop` generator).
      kinematic_tracking: drive each prior candidate with the bounded tracker before scoring (on; off = the release).
      prefer_onroad: choose an on-road colliding candidate over a better-scoring one whose box crosses a road edge,
        when there is one (on).
      filter_offroad: discard candidates whose box crosses a road edge (off by default: measured, not filtered).
      filter_infeasible: discard candidates over the plausibility thresholds (off by default).
    """

    num_modes: int = 32
    n_ego: int = 5
    alpha: float = 0.99
    check_every: int = 1
    clamp_modes: bool = True
    ego_weighting: str = "uniform"
    self_collision: bool = True
    allow_removal: bool = True
    tolerance: float = SELF_COLLISION_TOLERANCE
    open_loop: bool = False
    kinematic_tracking: bool = True
    prefer_onroad: bool = True
    filter_offroad: bool = False
    filter_infeasible: bool = False

    def validate(self) -> CATConfig:
        if self.num_modes < 1 or self.n_ego < 1 or self.check_every < 1:
            raise ValueError("cat: num_modes, n_ego and check_every must be >= 1")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"cat: alpha must be in (0, 1], got {self.alpha}")
        if self.ego_weighting not in EGO_WEIGHTINGS:
            raise ValueError(f"cat: ego_weighting must be one of {EGO_WEIGHTINGS}, got {self.ego_weighting!r}")
        if self.tolerance < 0:
            raise ValueError("cat: tolerance must be >= 0")
        return self


def default_config() -> dict[str, Any]:
    return asdict(CATConfig())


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


def ego_weights(log_likelihood: np.ndarray, weighting: str = "uniform") -> np.ndarray:
    """[N] P^Ego, summing to 1: uniform, or (policy) softmax of the summed action log-likelihoods.

    The softmax subtracts the largest log-likelihood first, so sums of thousands of log-densities do not underflow.
    Any missing (NaN) likelihood makes the weights uniform: rollouts of agents without one are not comparable.
    """
    ll = np.asarray(log_likelihood, np.float64)
    n = ll.shape[0]
    if n == 0:
        return np.zeros(0)
    if weighting == "uniform" or np.any(np.isnan(ll)):
        return np.full(n, 1.0 / n)
    if weighting != "policy":
        raise ValueError(f"ego_weighting must be one of {EGO_WEIGHTINGS}, got {weighting!r}")
    if np.any(np.isposinf(ll)):
        w = np.isposinf(ll).astype(np.float64)
        return w / w.sum()
    z = np.exp(ll - ll.max())
    return z / z.sum()


def collision_likelihood(first_check: np.ndarray, alpha: float, check_every: int, dt: float = DT) -> np.ndarray:
    """P^Coll from first-overlap check indices (1-based, 0 = none): alpha ** (k * check_every * dt / 0.5 s)."""
    k = np.asarray(first_check, np.float64)
    p = np.power(alpha, k * check_every * dt / COLLISION_TIME_UNIT)
    return np.where(k > 0, p, 0.0)


def _as_rollouts(ego: EgoRollouts | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(ego, EgoRollouts):
        return ego.xyyaw, ego.valid
    xyyaw = np.asarray(ego, np.float32)
    return xyyaw, np.all(np.isfinite(xyyaw), axis=-1)


def cat_scores(
    cand_xyyaw: np.ndarray,
    cand_probs: np.ndarray,
    ego_rollouts: EgoRollouts | np.ndarray,
    ego_weights: np.ndarray,
    sizes: tuple[tuple[float, float], tuple[float, float]],
    alpha: float = 0.99,
    check_every: int = 1,
) -> np.ndarray:
    """[M] CAT scores P^Op_i * sum_j P^Ego_j * P^Coll_ij (the weights are used as given, not renormalised).

    Args:
      cand_xyyaw: [M, F, 3] candidate poses of frames 11..10+F.
      cand_probs: [M] P^Op (use `opponent_probs` for the clamp and normalisation).
      ego_rollouts: `EgoRollouts`, or [N, F, 3] poses with NaN rows past each rollout's end.
      ego_weights: [N] P^Ego (see `ego_weights`).
      sizes: ((opponent length, width), (ego length, width)) in metres.
      alpha, check_every: see `collision_likelihood`.
    """
    ego_xyyaw, ego_valid = _as_rollouts(ego_rollouts)
    (cl, cw), (el, ew) = sizes
    first = first_overlap_checks(
        np.asarray(cand_xyyaw, np.float32), np.array([cl, cw]), ego_xyyaw, ego_valid, np.array([el, ew]), check_every
    )
    pcoll = collision_likelihood(first, alpha, check_every)
    return np.asarray(cand_probs, np.float64) * (pcoll @ np.asarray(ego_weights, np.float64))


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
) -> Selection:
    """Apply the self-collision rule, the removal rule and the fallback to scored candidates.

    first_sample [M]: future sample index of each candidate's first overlap with any weighted rollout (F if none);
    blockers are searched over the samples before it. fallback_distance [M]: closest approach to the ego (m), which
    decides when no candidate is usable. rejected [M]: candidates an option filters out (off-road, infeasible);
    they are never chosen unless every candidate is rejected.
    """
    m = cand_xyyaw.shape[0]
    rejected = np.zeros(m, np.bool_) if rejected is None else np.asarray(rejected, np.bool_)
    if rejected.all():
        rejected = np.zeros(m, np.bool_)
    colliding = (scores > 0) & ~rejected
    if self_collision:
        block = blockers(scenario, cand_xyyaw, cand_size, first_sample, tolerance)  # [M, A]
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
        clear &= ~blockers(scenario, cand_xyyaw, cand_size, np.full(m, cand_xyyaw.shape[1]), tolerance).any(axis=1)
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
        raise ScenarioError(f"{scenario.scenario_id}: prior trajectories must be finite [M, {N_FUTURE}, 3]")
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
        rejected |= crossing_mask(cand_xyyaw, *size, road_edge_segments(scenario))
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
        raise ScenarioError(f"{scenario.scenario_id}: the logged ego path has under 1 s of valid future to attack")
    return EgoRollouts(log.xyyaw[None], log.valid[None], np.array([np.nan])), "log"


class CATGenerator:
    """The `cat` generator (and `open_loop` with `open_loop=True`); see the module docstring."""

    def __init__(self, prior: TrafficPrior | None = None, name: str = "cat", **options: Any):
        self.config = CATConfig(**options).validate()
        self.prior = prior if prior is not None else default_prior()
        self.name = name

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        start = time.perf_counter()
        cfg = self.config
        opp, sdc = scenario.adversary, scenario.sdc
        ego, ego_source = ego_samples(scenario, ego_buffer, cfg.n_ego, cfg.open_loop)
        cand, probs, p_op = prior_candidates(
            self.prior, scenario, opp, cfg.num_modes, cfg.clamp_modes, cfg.kinematic_tracking
        )
        w = ego_weights(ego.log_likelihood, cfg.ego_weighting)
        cand_size, ego_size = box_size(scenario, opp), box_size(scenario, sdc)
        first = first_overlap_checks(cand, cand_size, ego.xyyaw, ego.valid, ego_size, cfg.check_every)
        scores = p_op * (collision_likelihood(first, cfg.alpha, cfg.check_every, scenario.dt) @ w)
        weighted = np.where((first > 0) & (w[None, :] > 0), first, np.iinfo(np.int64).max)
        first_k = weighted.min(axis=1)
        first_sample = np.where(first_k < np.iinfo(np.int64).max, (first_k - 1) * cfg.check_every, N_FUTURE)
        rejected = candidate_filter(scenario, opp, cand, cfg.filter_offroad, cfg.filter_infeasible)
        choose = functools.partial(
            select_candidate,
            scenario,
            cand,
            cand_size,
            scores,
            first_sample,
            closest_approach(cand, ego.xyyaw, ego.valid, cfg.check_every),
            self_collision=cfg.self_collision,
            allow_removal=cfg.allow_removal,
            tolerance=cfg.tolerance,
        )
        sel = choose(rejected=rejected)
        if cfg.prefer_onroad and not sel.fallback:
            offroad = candidate_filter(scenario, opp, cand, True, False)
            if offroad[sel.index]:
                onroad = choose(rejected=rejected | offroad)
                sel = sel if onroad.fallback else onroad
        extra = {
            "fallback": sel.fallback,
            "ego_source": ego_source,
            "n_ego": len(ego),
            "n_candidates": int(cand.shape[0]),
            "n_colliding": int((scores > 0).sum()),
            "n_discarded": sel.n_discarded,
            "n_rejected": int(rejected.sum()),
            "first_overlap_frame": int(CURRENT_INDEX + 1 + first_sample[sel.index])
            if first_sample[sel.index] < N_FUTURE
            else -1,
            "prior_prob": float(probs[sel.index]),
        }
        plan = plan_from_positions(
            scenario,
            opp,
            cand[sel.index, :, :2],
            method=self.name,
            candidate=sel.index,
            score=sel.score,
            removed=sel.removed,
            extra=extra,
        )
        return plan.replace(wall_time_s=time.perf_counter() - start)
