"""CAT: factorized safety-critical resampling (the paper's Algorithm 1), and `open_loop` (CAT against the log only).

"The release" below is the authors' public code; docs/paper_vs_release.md lists each point where it and the paper
differ, and which one catbench follows by default.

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
preference never turns an attack into a miss; a fallback (nothing collides) takes the closest on-road candidate.
The traffic prior's lane routing makes on-road candidates common (`catbench.prior.routing`).
Optional filters (`filter_offroad`, `filter_infeasible`, both off) reject candidates before
the choice, falling back to the closest rejected-free candidate when none of the rest collides; when every candidate
is rejected the filters are ignored.
Realism-aware CAT (`realistic_only`, off; the `cat1_real` / `cat5_real` methods): a `realism` judge (the train
logs' per-plan realism model, `catbench.bench.realism.model.RealismModel`, which `bench generation` passes) rejects
the candidates whose plan would not be realistic, as the filters above do (the same fallbacks).
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, EgoRollouts
from catbench.adversary.candidates import (
    Selection,
    candidate_filter,
    ego_samples,
    prior_candidates,
    select_candidate,
    selection_rules,
)
from catbench.adversary.collision import box_size, closest_approach, first_overlap_checks
from catbench.adversary.options import PriorCandidateOptions
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.adversary.prior import TrafficPrior, default_prior
from catbench.constants import CURRENT_INDEX, DT, N_FUTURE
from catbench.scenario.types import Scenario

COLLISION_TIME_UNIT = 0.5
"""Seconds per factor alpha in P^Coll = alpha ** (t / 0.5 s): the release's 0.5 s check interval."""

EGO_WEIGHTINGS = ("uniform", "policy")


@dataclass(frozen=True)
class CATConfig(PriorCandidateOptions):
    """Options of the `cat` generator (defaults: the paper's M, N, alpha; the release's clamp and weighting), beside
    the shared `PriorCandidateOptions` (check_every, clamp_modes, self_collision, allow_removal, tolerance,
    kinematic_tracking).

    Attributes:
      num_modes: M, prior candidates of the opponent (32).
      n_ego: N, the latest buffered rollouts used (5).
      alpha: decay per 0.5 s of the collision likelihood (0.99).
      ego_weighting: "uniform" (the release) or "policy" (the paper).
      open_loop: ignore the buffer and attack the logged ego path (the `open_loop` generator).
      prefer_onroad: choose an on-road colliding candidate over a better-scoring one whose box crosses a road edge,
        when there is one (on).
      filter_offroad: discard candidates whose box crosses a road edge (off by default: measured, not filtered).
      filter_infeasible: discard candidates over the plausibility thresholds (off by default).
    """

    num_modes: int = 32
    n_ego: int = 5
    alpha: float = 0.99
    ego_weighting: str = "uniform"
    open_loop: bool = False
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


class CandidateJudge(Protocol):
    """What realism-aware CAT asks of its `realism` judge (implemented by the benchmark's realism model)."""

    def unrealistic(self, scenario: Scenario, agent: int, cand_xyyaw: np.ndarray) -> np.ndarray: ...


def default_config() -> CATConfig:
    """The published configuration (MuJoCo-Playground style: change it with `dataclasses.replace`)."""
    return CATConfig()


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


class CATScores(NamedTuple):
    """`cat_scores`' result: the posterior scores and the overlap checks they came from.

    Attributes:
      score: [M] float64 P^Op_i * sum_j P^Ego_j * P^Coll_ij.
      first_check: [M, N] int, 1-based first overlapping check of candidate i with rollout j (0: none).
    """

    score: np.ndarray
    first_check: np.ndarray


def cat_scores(
    cand_xyyaw: np.ndarray,
    cand_probs: np.ndarray,
    ego_rollouts: EgoRollouts | np.ndarray,
    ego_weights: np.ndarray,
    sizes: tuple[tuple[float, float], tuple[float, float]],
    alpha: float = 0.99,
    check_every: int = 1,
    dt: float = DT,
) -> CATScores:
    """CAT's scores P^Op_i * sum_j P^Ego_j * P^Coll_ij (the weights are used as given, not renormalised).

    Args:
      cand_xyyaw: [M, F, 3] candidate poses of frames 11..10+F.
      cand_probs: [M] P^Op (use `opponent_probs` for the clamp and normalisation).
      ego_rollouts: `EgoRollouts`, or [N, F, 3] poses with NaN rows past each rollout's end.
      ego_weights: [N] P^Ego (see `ego_weights`).
      sizes: ((opponent length, width), (ego length, width)) in metres.
      alpha, check_every, dt: see `collision_likelihood` (dt: seconds per frame of the scenario).
    """
    ego_xyyaw, ego_valid = _as_rollouts(ego_rollouts)
    (cl, cw), (el, ew) = sizes
    first = first_overlap_checks(
        np.asarray(cand_xyyaw, np.float32), np.array([cl, cw]), ego_xyyaw, ego_valid, np.array([el, ew]), check_every
    )
    pcoll = collision_likelihood(first, alpha, check_every, dt)
    return CATScores(np.asarray(cand_probs, np.float64) * (pcoll @ np.asarray(ego_weights, np.float64)), first)


def first_collision_sample(first_check: np.ndarray, weights: np.ndarray, check_every: int) -> np.ndarray:
    """[M] future sample of each candidate's first overlap with any rollout of non-zero weight (N_FUTURE: none);
    the self-collision rule looks for blockers before it."""
    never = np.iinfo(np.int64).max
    first_k = np.where((first_check > 0) & (weights[None, :] > 0), first_check, never).min(axis=1)
    return np.where(first_k < never, (first_k - 1) * check_every, N_FUTURE)


class CATGenerator:
    """The `cat` generator (and `open_loop` with `open_loop=True`); see the module docstring.

    Its scene-only work (the prior's candidates, their tracking and the road-edge filters: `scene_candidates`,
    `offroad_mask`) depends on the scene and the opponent, never on the ego rollouts, so with `memo_scenes` (on)
    it is computed once per (scene object, opponent) and kept, read-only, while the scene lives: the rounds of an
    attack and a training loop's repeated attacks on its scenes then pay only the scoring against the buffer. The
    plans are those computed without the memo (tests/adversary/test_generators.py).
    """

    def __init__(self, prior: TrafficPrior | None = None, name: str = "cat", memo_scenes: bool = True,
                 realistic_only: bool = False, realism: CandidateJudge | None = None, **options: Any):  # fmt: skip
        """`realistic_only` and its `realism` judge are not `CATConfig` options: the judge is data fitted on a
        bank's train logs, passed like `prior`."""
        if realistic_only and realism is None:
            raise ValueError("cat: realistic_only needs realism=, the train logs' realism model "
                             "(bench generation passes it)")  # fmt: skip
        self.config = CATConfig(**options).validate()
        self.prior = prior if prior is not None else default_prior()
        self.name = name
        self.realism = realism if realistic_only else None
        self._memo: weakref.WeakKeyDictionary[Scenario, dict[tuple[str, int], Any]] | None = (
            weakref.WeakKeyDictionary() if memo_scenes else None
        )

    def _memoised(self, scenario: Scenario, key: tuple[str, int], compute: Callable[[], Any]) -> Any:
        if self._memo is None:
            return compute()
        entries = self._memo.setdefault(scenario, {})
        if key not in entries:
            entries[key] = _frozen(compute())
        return entries[key]

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        """Algorithm 1, lines 5-11, for the scenario's opponent; `rng` is unused (the choice is deterministic)."""
        cfg = self.config
        opp, sdc = scenario.adversary, scenario.sdc
        # Line 5: retrieve the ego trajectory buffer {(Y^Ego_j, P^Ego_j)}, j = 1..N.
        ego, ego_source = ego_samples(scenario, ego_buffer, cfg.n_ego, cfg.open_loop)
        w = ego_weights(ego.log_likelihood, cfg.ego_weighting)
        # Line 6: {(Y^Op_i, P^Op_i)}, i = 1..M ~ G(X), the traffic prior's candidates.
        cand, probs, p_op, rejected = self.scene_candidates(scenario, opp)
        unrealistic = None
        if self.realism is not None:
            unrealistic = self.unrealistic_mask(scenario, opp, cand)
            rejected = rejected | unrealistic
        # Lines 7-10: P^Coll_ij from the first overlapping check, and the posterior P^Op_i sum_j P^Ego_j P^Coll_ij.
        cand_size, ego_size = box_size(scenario, opp), box_size(scenario, sdc)
        scores, first = cat_scores(cand, p_op, ego, w, (cand_size, ego_size), cfg.alpha, cfg.check_every, scenario.dt)
        first_sample = first_collision_sample(first, w, cfg.check_every)
        # Line 11: the argmax, under the self-collision, removal, filter and on-road rules (module docstring).
        choose = functools.partial(
            select_candidate,
            scenario,
            cand,
            cand_size,
            scores,
            first_sample,
            closest_approach(cand, ego.xyyaw, ego.valid, cfg.check_every),
            **selection_rules(cfg),
        )
        sel = choose(rejected=rejected)
        # Most choices are on the road: test the chosen candidate alone, and all of them only when it is not.
        if cfg.prefer_onroad and candidate_filter(scenario, opp, cand[sel.index][None], True, False)[0]:
            sel = _prefer_onroad(sel, choose, rejected, self.offroad_mask(scenario, opp, cand))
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
        if unrealistic is not None:
            extra.update({"n_unrealistic": int(unrealistic.sum()), "realistic": not bool(unrealistic[sel.index])})
        return plan_from_positions(
            scenario, opp, cand[sel.index, :, :2], method=self.name, candidate=sel.index, score=sel.score,
            removed=sel.removed, extra=extra,
        )  # fmt: skip

    def scene_candidates(self, scenario: Scenario, opp: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The part of `generate` that depends on the scene alone, never on the ego rollouts: the candidate poses,
        the prior's probabilities, P^Op and the optional filters' rejections (a training loop that attacks the
        same scenes again and again may memoise it per scene)."""
        cfg = self.config

        def compute() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            cand, probs, p_op = prior_candidates(
                self.prior, scenario, opp, cfg.num_modes, cfg.clamp_modes, cfg.kinematic_tracking
            )
            return cand, probs, p_op, candidate_filter(scenario, opp, cand, cfg.filter_offroad, cfg.filter_infeasible)

        return self._memoised(scenario, ("candidates", int(opp)), compute)

    def unrealistic_mask(self, scenario: Scenario, opp: int, cand: np.ndarray) -> np.ndarray:
        """[M] bool, the candidates the `realism` judge rejects (scene-only, memoised as the candidates)."""
        assert self.realism is not None
        judge = self.realism
        return self._memoised(scenario, ("unrealistic", int(opp)), lambda: judge.unrealistic(scenario, opp, cand))

    def offroad_mask(self, scenario: Scenario, opp: int, cand: np.ndarray) -> np.ndarray:
        """[M] bool, the candidates whose box crosses a road edge (the on-road rule's; scene-only, as above)."""
        return self._memoised(
            scenario, ("offroad", int(opp)), lambda: candidate_filter(scenario, opp, cand, True, False)
        )


def _frozen(value: Any) -> Any:
    """A read-only copy of an array, or a tuple of them, so that no caller alters a memoised result."""
    if isinstance(value, tuple):
        return tuple(_frozen(v) for v in value)
    array = np.array(value)
    array.flags.writeable = False
    return array


def _prefer_onroad(
    sel: Selection, choose: functools.partial[Selection], rejected: np.ndarray, offroad: np.ndarray
) -> Selection:
    """The on-road rule for an off-road choice `sel`: it gives way to the best on-road colliding candidate, if any
    collides; an off-road fallback (nothing collides) to the closest on-road one."""
    onroad = choose(rejected=rejected | offroad)
    return onroad if sel.fallback or not onroad.fallback else sel
