"""CAT-VRU: CAT's factorized resampling with a pedestrian or cyclist as the opponent (`cat_vru1`, `cat_vru5`).

score_i = P^Op_i * sum_j P^Ego_j * P^Coll_ij exactly as `catbench.adversary.cat` computes it (`cat_scores`, the
same ego buffer, rounds, self-collision rule, removal and closest-approach fallback: `select_candidate`), with two
differences:
- the opponent is not the scenario's (vehicle) adversary but one of its VRUs: every pedestrian or cyclist valid at
  frame 10 that can reach one of the attacked ego rollouts at its type's envelope speed (`reachable_vrus`; the
  `max_vrus` easiest to reach are scored), and the (VRU, candidate) pair with the best choice wins: a usable
  colliding candidate over a fallback, then the higher score, then the closer approach;
- candidates come from the VRU prior (`catbench.prior.vru`) and are scored as decoded (the car tracker does not
  apply to a pedestrian), and the feasibility rule is the type's kinematic envelope
  (`catbench.adversary.envelope`): candidates outside it are rejected unless every candidate is.
The on-road preference is off: pedestrians cross where there is no lane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, EgoRollouts
from catbench.adversary.candidates import Selection, candidate_poses, ego_samples, opponent_probs, select_candidate
from catbench.adversary.cat import CATConfig, CATGenerator, cat_scores, ego_weights, first_collision_sample
from catbench.adversary.collision import box_size, closest_approach
from catbench.adversary.envelope import VRU_TYPE_NAMES, envelope_of, feasible_mask
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError
from catbench.scenario.types import Scenario


@dataclass(frozen=True)
class CATVRUConfig(CATConfig):
    """`CATConfig` with the VRU defaults (no car tracker, no on-road preference, the envelope as the feasibility
    filter) and `max_vrus`, the reachable VRUs scored (the easiest to reach first)."""

    kinematic_tracking: bool = False
    prefer_onroad: bool = False
    filter_infeasible: bool = True
    max_vrus: int = 4

    def validate(self) -> CATVRUConfig:
        super().validate()
        if self.max_vrus < 1:
            raise ValueError("cat_vru: max_vrus must be >= 1")
        if self.kinematic_tracking or self.prefer_onroad or self.filter_offroad or self.open_loop:
            raise ValueError("cat_vru: kinematic_tracking, prefer_onroad, filter_offroad and open_loop are vehicle "
                             "options")  # fmt: skip
        return self


def half_diagonal(scenario: Scenario, agent: int) -> float:
    """Half the diagonal of an agent's logged box (m): the farthest its box reaches from its centre."""
    return 0.5 * float(np.hypot(scenario.length[agent], scenario.width[agent]))


def reachable_vrus(scenario: Scenario, ego: EgoRollouts, limit: int | None = None) -> list[int]:
    """Pedestrians and cyclists valid at frame 10 that can touch an ego rollout box: at some future frame t the
    distance from the VRU's frame-10 position to the rollout's centre, less both half-diagonals, is within its
    envelope speed x t. Ordered by the speed that needs (lowest first, then index); the first `limit`."""
    now = scenario.current_index
    found: list[tuple[float, int]] = []
    t = (np.arange(ego.xyyaw.shape[1]) + 1) * scenario.dt
    ego_half = half_diagonal(scenario, scenario.sdc)
    for a in range(scenario.n_agents):
        if a == scenario.sdc or int(scenario.agent_type[a]) not in VRU_TYPE_NAMES or not scenario.valid[a, now]:
            continue
        p0 = np.array([scenario.x[a, now], scenario.y[a, now]], np.float64)
        gap = np.hypot(ego.xyyaw[..., 0] - p0[0], ego.xyyaw[..., 1] - p0[1]) - ego_half - half_diagonal(scenario, a)
        need = np.where(ego.valid, np.maximum(gap, 0.0) / t[None], np.inf).min()
        if need <= envelope_of(scenario, a).speed:
            found.append((float(need), a))
    return [a for _, a in sorted(found)[:limit]]


class CATVRUGenerator(CATGenerator):
    """The `cat_vru` generator; see the module docstring. `prior` is the VRU prior (default: the shipped one)."""

    def __init__(self, prior: Any | None = None, name: str = "cat_vru", memo_scenes: bool = True, **options: Any):
        if prior is None:
            from catbench.prior.vru import load_default_vru_prior

            prior = load_default_vru_prior()
        super().__init__(prior, name, memo_scenes)
        self.config = CATVRUConfig(**options).validate()

    def vru_candidates(self, scenario: Scenario, agent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(poses [M, 80, 3], the prior's probabilities [M], envelope rejections [M]) of one VRU; scene-only, so
        memoised per scene like CAT's candidates."""
        cfg = self.config

        def compute() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            trajectories, probs = self.prior.predict(scenario, agent, num_modes=cfg.num_modes)
            cand = candidate_poses(scenario, agent, trajectories, None)
            rejected = ~feasible_mask(scenario, agent, cand[..., :2]) if cfg.filter_infeasible else None
            return cand, np.asarray(probs), np.zeros(len(cand), np.bool_) if rejected is None else rejected

        return self._memoised(scenario, ("vru_candidates", int(agent)), compute)

    def _choose(self, scenario: Scenario, agent: int, ego: EgoRollouts,
                w: np.ndarray) -> tuple[Selection, np.ndarray, np.ndarray, dict[str, Any]]:  # fmt: skip
        """CAT's lines 6-11 for one VRU: its selection, candidates, first-overlap samples and diagnostics."""
        cfg = self.config
        cand, probs, rejected = self.vru_candidates(scenario, agent)
        size, ego_size = box_size(scenario, agent), box_size(scenario, scenario.sdc)
        p_op = opponent_probs(probs, cfg.clamp_modes)
        scores, first = cat_scores(cand, p_op, ego, w, (size, ego_size), cfg.alpha, cfg.check_every, scenario.dt)
        first_sample = first_collision_sample(first, w, cfg.check_every)
        approach = closest_approach(cand, ego.xyyaw, ego.valid, cfg.check_every)
        sel = select_candidate(
            scenario, cand, size, scores, first_sample, approach, rejected=rejected, self_collision=cfg.self_collision,
            allow_removal=cfg.allow_removal, tolerance=cfg.tolerance, opponent=agent,
        )  # fmt: skip
        info = {"n_colliding": int((scores > 0).sum()), "n_rejected": int(rejected.sum()),
                "prior_prob": float(probs[sel.index]), "approach": float(approach[sel.index])}  # fmt: skip
        return sel, cand, first_sample, info

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        """CAT's Algorithm 1 over the reachable VRUs; `rng` is unused (the choice is deterministic)."""
        cfg = self.config
        ego, ego_source = ego_samples(scenario, ego_buffer, cfg.n_ego, False)
        w = ego_weights(ego.log_likelihood, cfg.ego_weighting)
        vrus = reachable_vrus(scenario, ego, cfg.max_vrus)
        if not vrus:
            raise CatbenchError(f"{scenario.scenario_id}: no pedestrian or cyclist can reach the ego's rollouts")
        best: tuple[tuple[bool, float, float], int, Any] | None = None
        for a in vrus:
            chosen = self._choose(scenario, a, ego, w)
            sel, info = chosen[0], chosen[3]
            key = (not sel.fallback, sel.score, -info["approach"])
            if best is None or key > best[0]:
                best = (key, a, chosen)
        assert best is not None
        _, opp, (sel, cand, first_sample, info) = best
        first = int(first_sample[sel.index])
        extra = {
            "fallback": sel.fallback, "ego_source": ego_source, "n_ego": len(ego), "n_candidates": int(cand.shape[0]),
            "n_discarded": sel.n_discarded, "n_vrus": len(vrus),
            "vru_type": VRU_TYPE_NAMES[int(scenario.agent_type[opp])],
            "first_overlap_frame": CURRENT_INDEX + 1 + first if first < N_FUTURE else -1,
            **{k: info[k] for k in ("n_colliding", "n_rejected", "prior_prob")},
        }  # fmt: skip
        return plan_from_positions(
            scenario, opp, cand[sel.index, :, :2], method=self.name, candidate=sel.index, score=sel.score,
            removed=sel.removed, extra=extra,
        )  # fmt: skip
