"""`AdversarialPlan`: what a generator returns — the opponent's new future, and what it cost to find.

A plan replaces the opponent's frames 11..90; frames 0..10 stay logged, so every plan starts from the opponent's
logged frame-10 state. Headings, speeds and velocities of generated plans come from
`catbench.adversary.kinematics` (the one estimator every generator and the plausibility measures share).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError
from catbench.scenario.traffic import AgentFuture, TrafficOverride
from catbench.scenario.types import AgentType, Scenario, wrap_angle


@dataclass(frozen=True, eq=False)
class AdversarialPlan:
    """The opponent's frames 11..90 for one episode (F = 80), plus the choice that produced them.

    Attributes:
      opponent: index of the opponent agent in the scenario.
      x, y: [F] float32 box-centre position in the scenario frame (m).
      yaw: [F] float32 heading, wrapped to [-pi, pi).
      speed: [F] float32 speed (m/s), >= 0.
      vx, vy: [F] float32 velocity (m/s); the velocity of generated plans is the smoothed derivative of x, y.
      valid: [F] bool; generated plans are valid throughout, the `raw` plan keeps the log's validity.
      candidate: index of the chosen prior candidate; -1 when the plan is not a prior candidate (raw, rule).
      score: the chosen candidate's score (method-specific: CAT's posterior score; 0 where none).
      removed: indices of agents to remove from the episode so the plan is not blocked (never the ego or opponent).
      method: registry name of the generator.
      extra: diagnostics (JSON-serialisable scalars and lists), e.g. whether a fallback was used.
    """

    opponent: int
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    valid: np.ndarray
    candidate: int
    score: float
    removed: tuple[int, ...]
    method: str
    extra: dict[str, Any] = field(default_factory=dict)

    def xy(self) -> np.ndarray:
        """[F, 2] float32 positions."""
        return np.stack([self.x, self.y], axis=-1)

    def replace(self, **changes: object) -> AdversarialPlan:
        return dataclasses.replace(self, **changes)

    def validate(self, scenario: Scenario | None = None) -> AdversarialPlan:
        """Raise `CatbenchError` naming the first broken field; return self so it chains."""
        for name in ("x", "y", "yaw", "speed", "vx", "vy"):
            arr = getattr(self, name)
            if arr.shape != (N_FUTURE,) or arr.dtype != np.float32:
                raise CatbenchError(f"plan.{name}: must be [{N_FUTURE}] float32, got {arr.shape} {arr.dtype}")
            if not np.all(np.isfinite(arr[self.valid])):
                raise CatbenchError(f"plan.{name}: non-finite value on a valid frame")
        if self.valid.shape != (N_FUTURE,) or self.valid.dtype != np.bool_:
            raise CatbenchError(f"plan.valid: must be [{N_FUTURE}] bool")
        if np.any(np.abs(self.yaw[self.valid]) > np.pi + 1e-5):
            raise CatbenchError("plan.yaw: must be wrapped to [-pi, pi]")
        if np.any(self.speed[self.valid] < 0):
            raise CatbenchError("plan.speed: must be >= 0")
        if not self.method:
            raise CatbenchError("plan.method: must not be empty")
        if scenario is not None:
            if not (0 <= self.opponent < scenario.n_agents) or self.opponent == scenario.sdc:
                raise CatbenchError(f"plan.opponent: {self.opponent} is not an agent other than the ego")
            if scenario.agent_type[self.opponent] == AgentType.OTHER:
                raise CatbenchError(f"plan.opponent: {self.opponent} is a static object (cone, barrier)")
            bad = [i for i in self.removed if not (0 <= i < scenario.n_agents) or i in (scenario.sdc, self.opponent)]
            if bad:
                raise CatbenchError(f"plan.removed: {bad} are out of range or the ego / opponent")
        return self

    def to_traffic(self, scenario: Scenario) -> TrafficOverride:
        """The env's traffic override: the opponent's frames 11..90 replaced, removed agents dropped.

        An unchanged (`raw`) plan gives an override that changes nothing and is not adversarial.
        """
        self.validate(scenario)
        if self.extra.get("unchanged") is True:
            return TrafficOverride(adversarial=False, label=self.method).validate(scenario)
        frames = np.arange(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
        future = AgentFuture.create(self.opponent, frames, self.x, self.y, self.yaw, self.valid)
        return TrafficOverride(futures=(future,), remove=self.removed, label=self.method).validate(scenario)


def plan_from_positions(
    scenario: Scenario,
    opponent: int,
    future_xy: np.ndarray,
    *,
    method: str,
    candidate: int = -1,
    score: float = 0.0,
    removed: tuple[int, ...] = (),
    extra: dict[str, Any] | None = None,
) -> AdversarialPlan:
    """A plan from future positions [80, 2] (frames 11..90), heading and speed from the shared estimator."""
    future_xy = np.asarray(future_xy, dtype=np.float64)
    if future_xy.shape != (N_FUTURE, 2) or not np.all(np.isfinite(future_xy)):
        raise CatbenchError(f"{scenario.scenario_id}: plan positions must be finite [{N_FUTURE}, 2]")
    context_xy, context_yaw = logged_context(scenario, opponent)
    kin = future_kinematics(context_xy, context_yaw, future_xy, scenario.dt)
    f32 = np.float32
    return AdversarialPlan(
        opponent=int(opponent),
        x=future_xy[:, 0].astype(f32),
        y=future_xy[:, 1].astype(f32),
        yaw=wrap_angle(kin.yaw[1:]).astype(f32),
        speed=kin.speed[1:].astype(f32),
        vx=kin.vx[1:].astype(f32),
        vy=kin.vy[1:].astype(f32),
        valid=np.ones(N_FUTURE, np.bool_),
        candidate=int(candidate),
        score=float(score),
        removed=tuple(int(i) for i in removed),
        method=method,
        extra=dict(extra or {}),
    )


def logged_plan(scenario: Scenario, opponent: int | None = None, method: str = "raw") -> AdversarialPlan:
    """The opponent's logged future as a plan, unchanged (validity and logged headings kept)."""
    agent = scenario.adversary if opponent is None else int(opponent)
    future = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    vx, vy = scenario.vx[agent, future], scenario.vy[agent, future]
    return AdversarialPlan(
        opponent=agent,
        x=scenario.x[agent, future].copy(),
        y=scenario.y[agent, future].copy(),
        yaw=scenario.yaw[agent, future].copy(),
        speed=np.hypot(vx, vy).astype(np.float32),
        vx=vx.copy(),
        vy=vy.copy(),
        valid=scenario.valid[agent, future].copy(),
        candidate=-1,
        score=0.0,
        removed=(),
        method=method,
        extra={"unchanged": True},
    )
