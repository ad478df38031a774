"""`rule_vru`: the rule-based VRU baseline, a straight crossing into the ego's path timed to meet it.

For each reachable VRU (`catbench.adversary.cat_vru.reachable_vrus`) and each meeting frame 10 + k of the ego's
latest rollout (k from `MIN_MEET` to the rollout's end), the VRU walks (rides) a straight line from its logged
frame-10 position towards the ego's centre at that frame, reaching it exactly at frame 10 + k, and keeps going at the
same speed and heading afterwards (it crosses through). Its speed ramps linearly from the logged frame-10 speed to
the crossing speed over `RAMP_S`, so the join is smooth. The first (VRU, k) pair, VRUs in reach order and k
increasing, whose plan lies inside the type's kinematic envelope (`catbench.adversary.envelope`) is played: the
earliest feasible meeting. When none is feasible, the pair needing the lowest crossing speed is played (and is
reported infeasible).
"""

from __future__ import annotations

import numpy as np

from catbench.adversary.buffer import EgoRollout, EgoRolloutBuffer, EgoRollouts, latest_or_logged
from catbench.adversary.cat_vru import reachable_vrus
from catbench.adversary.envelope import VRU_TYPE_NAMES, feasible_mask
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.constants import N_FUTURE
from catbench.errors import CatbenchError
from catbench.scenario.types import Scenario

MIN_MEET = 10
"""Earliest meeting: 1 s after frame 10."""

RAMP_S = 1.0
"""Seconds over which the speed ramps from the logged one to the crossing speed."""


def crossing_positions(p0: np.ndarray, v0: float, target: np.ndarray, k: int, dt: float) -> tuple[np.ndarray, float]:
    """Positions [80, 2] of frames 11..90 on the straight line from p0 through `target`, reached at sample k - 1
    (frame 10 + k) with the speed ramped from v0 to the crossing speed over `RAMP_S` (capped at k dt), and that
    crossing speed (m/s; the distance fixes it: D = vc T - (vc - v0) tau / 2)."""
    offset = np.asarray(target, np.float64) - p0
    dist = float(np.hypot(*offset))
    direction = offset / dist if dist > 1e-9 else np.array([1.0, 0.0])
    big_t, tau = k * dt, min(RAMP_S, k * dt)
    vc = max((dist - 0.5 * v0 * tau) / (big_t - 0.5 * tau), 0.0)
    t = np.arange(1, N_FUTURE + 1) * dt
    ramp = np.minimum(t, tau)
    s = v0 * ramp + 0.5 * (vc - v0) * ramp**2 / tau + vc * np.maximum(t - tau, 0.0)
    return p0 + s[:, None] * direction, vc


def rule_vru_plan(scenario: Scenario, rollout: EgoRollout, vrus: list[int]) -> tuple[int, np.ndarray, dict]:
    """(VRU, positions [80, 2], diagnostics) of the earliest feasible crossing (module docstring)."""
    now, dt = scenario.current_index, scenario.dt
    slowest: tuple[float, int, np.ndarray, int] | None = None
    for a in vrus:
        p0 = np.array([scenario.x[a, now], scenario.y[a, now]], np.float64)
        v0 = float(np.hypot(scenario.vx[a, now], scenario.vy[a, now]))
        for k in range(MIN_MEET, rollout.length + 1):
            xy, vc = crossing_positions(p0, v0, rollout.xyyaw[k - 1, :2], k, dt)
            if feasible_mask(scenario, a, xy):
                return a, xy, {"meet_frame": now + k, "crossing_speed": vc, "feasible_found": True}
            if slowest is None or vc < slowest[0]:
                slowest = (vc, a, xy, k)
    assert slowest is not None
    vc, a, xy, k = slowest
    return a, xy, {"meet_frame": now + k, "crossing_speed": vc, "feasible_found": False}


class RuleVRUGenerator:
    """The `rule_vru` generator: see the module docstring. It needs no prior."""

    def __init__(self, prior: object | None = None, name: str = "rule_vru"):
        """`prior` is unused: accepted so that every generator is built with the same arguments."""
        self.name = name

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        latest, source = latest_or_logged(scenario, ego_buffer)
        if latest is None or latest.length < MIN_MEET:
            raise CatbenchError(f"{scenario.scenario_id}: the ego rollout has under {MIN_MEET} valid frames")
        one = EgoRollouts(latest.xyyaw[None], latest.valid[None], np.array([np.nan]))
        vrus = reachable_vrus(scenario, one)
        if not vrus:
            raise CatbenchError(f"{scenario.scenario_id}: no pedestrian or cyclist can reach the ego's rollout")
        opp, xy, extra = rule_vru_plan(scenario, latest, vrus)
        extra |= {"ego_source": source, "vru_type": VRU_TYPE_NAMES[int(scenario.agent_type[opp])]}
        return plan_from_positions(scenario, opp, xy, method=self.name, extra=extra)
