"""`rule`: the paper's appendix-F rule-based adversary, as the authors' release builds it ("the release": their public
code, whose choices `docs/paper_vs_release.md` lists).

The opponent follows a cubic Bezier curve whose control points are, in order: its own logged frame-10 position, its
logged position at 1/3 of the attack horizon, and the ego's latest rollout at 2/3 of the horizon and at the horizon;
after the horizon it tails the ego's path (it takes the positions the ego held at those frames). The horizon H is
75 % of the rollout's valid length (the release: `int(0.75 * len)`, 60 of 80 frames), so it meets the ego's path
at frame 10 + H. The curve passes through its end control points; the inner two shape it.

Speed profile (the release samples the curve uniformly in its parameter, which jumps in speed at both joins): the
curve is traversed by arc length with a speed that is quadratic in time, equal to the opponent's logged speed at
frame 10 and to the ego's speed at frame 10 + H, and whose integral is the curve's length, so the opponent reaches
the last control point exactly at frame 10 + H. Negative stretches of that profile are clipped to standstill and
the distance is rescaled to the curve's length.
"""

from __future__ import annotations

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer, latest_or_logged
from catbench.adversary.plan import AdversarialPlan, plan_from_positions
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError
from catbench.kinematics import track_kinematics
from catbench.scenario.types import Scenario

HORIZON_FRACTION = 0.75
"""The Bezier part spans this fraction of the ego rollout's valid frames (the release's 0.75)."""

CURVE_SAMPLES = 512
"""Points of the dense curve used to tabulate arc length."""


def bezier(control: np.ndarray, s: np.ndarray) -> np.ndarray:
    """[K, 2] points of the cubic Bezier with control points [4, 2] at parameters s [K] in [0, 1]."""
    p = np.asarray(control, np.float64)
    s = np.asarray(s, np.float64)[:, None]
    u = 1.0 - s
    return u**3 * p[0] + 3 * u**2 * s * p[1] + 3 * u * s**2 * p[2] + s**3 * p[3]


def speed_profile_distance(v0: float, v1: float, length: float, n: int, dt: float) -> np.ndarray:
    """[n] distance travelled at frames 1..n: quadratic-in-time speed from v0 to v1 covering `length` in n frames."""
    big_t = n * dt
    t = np.linspace(0.0, big_t, 8 * n + 1)
    c = 6.0 * (length - 0.5 * (v0 + v1) * big_t) / big_t**3
    v = np.clip(v0 + (v1 - v0) * t / big_t + c * t * (big_t - t), 0.0, None)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    if dist[-1] > 0:
        dist *= length / dist[-1]
    return dist[8::8]


def rule_positions(scenario: Scenario, ego_xy: np.ndarray, ego_length: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Opponent positions [80, 2] of frames 11..90, the four control points [4, 2], and the horizon H (frames)."""
    opp, now, dt = scenario.adversary, scenario.current_index, scenario.dt
    horizon = max(3, int(HORIZON_FRACTION * ego_length))
    p0 = np.array([scenario.x[opp, now], scenario.y[opp, now]], np.float64)
    third = now + max(1, round(horizon / 3))
    if scenario.valid[opp, third]:
        p1 = np.array([scenario.x[opp, third], scenario.y[opp, third]], np.float64)
    else:  # constant-velocity stand-in for a missing logged waypoint
        p1 = p0 + np.array([scenario.vx[opp, now], scenario.vy[opp, now]]) * (third - now) * dt
    p2 = ego_xy[max(0, round(2 * horizon / 3) - 1)]
    p3 = ego_xy[horizon - 1]
    control = np.stack([p0, p1, p2, p3])
    dense = bezier(control, np.linspace(0.0, 1.0, CURVE_SAMPLES))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    v0 = float(np.hypot(scenario.vx[opp, now], scenario.vy[opp, now]))
    ego_speed = track_kinematics(ego_xy[:ego_length, 0], ego_xy[:ego_length, 1], 0.0, dt).speed
    v1 = float(ego_speed[horizon - 1])
    dist = speed_profile_distance(v0, v1, float(arc[-1]), horizon, dt)
    s = np.interp(dist, arc, np.linspace(0.0, 1.0, CURVE_SAMPLES))
    out = np.empty((N_FUTURE, 2), np.float64)
    out[:horizon] = bezier(control, s)
    out[horizon - 1] = p3
    tail = np.minimum(np.arange(horizon, N_FUTURE), ego_length - 1)
    out[horizon:] = ego_xy[tail]
    return out, control, horizon


class RuleGenerator:
    """The `rule` generator: see the module docstring. It needs no prior."""

    def __init__(self, prior: object | None = None, name: str = "rule"):
        """`prior` is unused: accepted so that every generator is built with the same arguments."""
        self.name = name

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        latest, source = latest_or_logged(scenario, ego_buffer)
        if latest is None:
            raise CatbenchError(f"{scenario.scenario_id}: the logged ego path has under 1 s of valid future")
        xy = latest.xyyaw[:, :2].astype(np.float64)
        positions, control, horizon = rule_positions(scenario, xy, latest.length)
        return plan_from_positions(
            scenario,
            scenario.adversary,
            positions,
            method=self.name,
            extra={"ego_source": source, "horizon_frames": horizon, "meet_frame": CURRENT_INDEX + horizon},
        )
