"""`m2i`: the M2I (adv) baseline — the ego's reaction comes from a conditional motion predictor, not from rollouts.

For each of the opponent's M prior candidates, the prior's conditional head predicts the ego's future given that
candidate as the influencer's future (all M in one batched network call); the most probable predicted ego mode is
the ego's assumed reaction. The chosen candidate is the one whose box overlaps its predicted ego earliest (ties:
the higher prior probability). The self-collision rule, the blocker removal and the closest-approach fallback are
CAT's (`catbench.adversary.candidates.select_candidate`), and the candidates are kinematically tracked as CAT's
(`kinematic_tracking`), so the two differ only in where the ego's future comes from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.candidates import prior_candidates, select_by_first_check
from catbench.adversary.collision import (
    box_size,
    closest_approach,
    first_overlap_checks,
)
from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.adversary.options import PriorCandidateOptions
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.adversary.prior import ConditionalPrior, default_prior
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.scenario.types import Scenario


@dataclass(frozen=True)
class M2IConfig(PriorCandidateOptions):
    """Options of the `m2i` generator, beside the shared `PriorCandidateOptions` (CAT's; `clamp_modes` serves the
    tie-break).

    Attributes:
      num_modes: M, opponent candidates from the marginal prior (32).
      ego_modes: modes of each conditional ego prediction; the most probable is used (6).
    """

    num_modes: int = 32
    ego_modes: int = 6


def default_config() -> M2IConfig:
    """The published configuration (MuJoCo-Playground style: change it with `dataclasses.replace`)."""
    return M2IConfig()


class M2IGenerator:
    """The `m2i` generator; `prior` must offer conditional prediction (`predict_batch` with influencer requests)."""

    def __init__(self, prior: ConditionalPrior | None = None, name: str = "m2i", **options: Any):
        self.config = M2IConfig(**options)
        self.prior = prior if prior is not None else default_prior()
        self.name = name

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        from catbench.prior.predictor import Request

        cfg = self.config
        opp, sdc = scenario.adversary, scenario.sdc
        cand, probs, p_op = prior_candidates(
            self.prior, scenario, opp, cfg.num_modes, cfg.clamp_modes, cfg.kinematic_tracking
        )
        requests = [Request(scenario, sdc, opp, cand[i, :, :2].astype(np.float64)) for i in range(cand.shape[0])]
        answers = self.prior.predict_batch(requests, num_modes=cfg.ego_modes)
        ego_xy = np.stack([traj[int(np.argmax(p)), :, :2] for traj, p in answers])  # [M, F, 2]
        context_xy, context_yaw = logged_context(scenario, sdc)
        ego_yaw = future_kinematics(context_xy, context_yaw, ego_xy, scenario.dt).yaw[:, 1:]
        ego = np.concatenate([ego_xy, ego_yaw[..., None]], axis=-1).astype(np.float32)  # [M, F, 3]
        cand_size, ego_size = box_size(scenario, opp), box_size(scenario, sdc)
        valid = np.ones(ego.shape[:2], np.bool_)
        first = first_overlap_checks(cand, cand_size, ego, valid, ego_size, cfg.check_every, paired=True)  # [M]
        n_checks = -(-N_FUTURE // cfg.check_every)
        scores = np.where(first > 0, (n_checks + 1 - first) + p_op, 0.0)
        dist = closest_approach(cand, ego, valid, cfg.check_every, paired=True)
        sel, first_sample = select_by_first_check(scenario, cand, cand_size, scores, first, dist, cfg)
        i = sel.index
        extra = {
            "fallback": sel.fallback,
            "n_candidates": int(cand.shape[0]),
            "n_colliding": int((first > 0).sum()),
            "n_discarded": sel.n_discarded,
            "first_overlap_frame": int(CURRENT_INDEX + 1 + first_sample[i]) if first[i] > 0 else -1,
            "prior_prob": float(probs[i]),
        }
        return plan_from_positions(
            scenario,
            opp,
            cand[i, :, :2],
            method=self.name,
            candidate=i,
            score=float(p_op[i]) if first[i] > 0 else 0.0,
            removed=sel.removed,
            extra=extra,
        )
