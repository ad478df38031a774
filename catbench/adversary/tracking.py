"""Kinematic tracking: drive a candidate path with a vehicle whose acceleration, yaw rate and curvature are bounded.

The traffic prior decodes positions freely, so a few of its candidates turn on the spot at walking pace, start off
the logged heading or jitter sideways: the plan's box would do what no car can (23 % of the shipped prior's candidates
on the WOMD test split exceed the plausibility thresholds, mostly by yaw rate below 1.5 m/s). Tracking
keeps each candidate's intent (where it goes, and when) but executes it with a car: a unicycle with speed >= 0
(no reversing) starts from the opponent's logged frame-10 state and follows the candidate with

- pure pursuit for the heading: curvature 2 sin(bearing) / distance towards the candidate's point `lookahead`
  frames ahead, held straight when that point is closer than `min_pursuit_distance` (the direction to a point less
  than a metre away is noise), clipped to `max_curvature` and the yaw rate to `max_yaw_rate`, so a car at rest
  cannot turn;
- a speed loop: the candidate's smoothed speed plus the along-heading distance by which the car trails the
  candidate's position of the same frame, over `position_time`, reached with a first-order lag of `speed_time`,
  the acceleration clipped to `max_accel`.

The limits are those of a brisk but ordinary car (0.5 g, 40 deg/s, a 4 m turning radius), below the thresholds that
99 % of the logged train-split opponents pass (`catbench.adversary.plausibility.THRESHOLDS`: 8.24 m/s^2,
0.908 rad/s, 0.322 1/m), so tracked plans pass the shared estimator with a margin; on the WOMD test split every
one of the 3,136 tracked candidates does (the highest peak is 0.96 of its threshold), at a mean distance of 1.15 m
from the untracked one.

Integration: exact arcs for piecewise-constant commands over each 0.1 s frame (the speed changes linearly, the
heading by yaw rate x dt, the position by the chord at the mean heading). Vectorised over candidates, which is why it
does not reuse the ego's scalar bicycle (`catbench.sim.dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catbench.errors import CatbenchError
from catbench.kinematics import savgol_derivative
from catbench.scenario.types import Scenario, wrap_angle


@dataclass(frozen=True)
class TrackingConfig:
    """Limits and gains of the tracker (defaults: the measured ones, see the module docstring).

    Attributes:
      max_accel: |longitudinal acceleration| limit (m/s^2), braking and speeding up alike.
      max_yaw_rate: |yaw rate| limit (rad/s).
      max_curvature: |curvature| limit (1/m); yaw rate = curvature x speed.
      lookahead: frames ahead of the current one that pure pursuit aims at (8 = 0.8 s).
      min_pursuit_distance: below this distance to the pursuit point the heading is held (m).
      position_time: seconds over which an along-track position error is closed (s).
      speed_time: time constant of the speed loop (s).
    """

    max_accel: float = 5.0
    max_yaw_rate: float = 0.7
    max_curvature: float = 0.25
    lookahead: int = 8
    min_pursuit_distance: float = 1.0
    position_time: float = 1.0
    speed_time: float = 0.5

    def validate(self) -> TrackingConfig:
        positive = ("max_accel", "max_yaw_rate", "max_curvature", "min_pursuit_distance", "position_time", "speed_time")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"tracking: {name} must be > 0, got {getattr(self, name)}")
        if self.lookahead < 1:
            raise ValueError(f"tracking: lookahead must be >= 1 frame, got {self.lookahead}")
        return self


def track_paths(
    reference_xy: np.ndarray,
    start_xy: np.ndarray,
    start_yaw: float,
    start_speed: float,
    dt: float,
    config: TrackingConfig | None = None,
) -> np.ndarray:
    """[M, F, 2] float64 positions at frames 1..F of a bounded unicycle tracking reference paths [M, F, 2].

    The reference's sample k is the target at frame k + 1 after the start (frame 0: `start_xy`, heading `start_yaw`,
    speed `start_speed` >= 0). F >= 3 (the reference's speed is a smoothed derivative).
    """
    ref = np.asarray(reference_xy, np.float64)
    if ref.ndim != 3 or ref.shape[-1] != 2 or ref.shape[1] < 3 or not np.all(np.isfinite(ref)):
        raise ValueError(f"track_paths: reference must be finite [M, F >= 3, 2], got shape {list(ref.shape)}")
    m, f, _ = ref.shape
    start = np.asarray(start_xy, np.float64)
    # The reference's own smoothed speed at frames 1..F, then midway through each frame (a jump from the start is a
    # position error for the speed loop, not a speed), and the reference from frame 0 (the start) on.
    speed = np.hypot(savgol_derivative(ref[..., 0], 1, dt), savgol_derivative(ref[..., 1], 1, dt))
    ref_speed = np.concatenate([speed[:, :1], 0.5 * (speed[:, :-1] + speed[:, 1:])], axis=1)
    path = np.concatenate([np.broadcast_to(start, (m, 1, 2)), ref], axis=1)
    x = np.full(m, start[0])
    y = np.full(m, start[1])
    yaw = np.full(m, float(start_yaw))
    v = np.full(m, max(float(start_speed), 0.0))
    out = np.empty((m, f, 2))
    c = (config or TrackingConfig()).validate()
    for k in range(f):
        aim = ref[:, min(k + c.lookahead, f - 1)]
        dx, dy = aim[:, 0] - x, aim[:, 1] - y
        dist = np.hypot(dx, dy)
        bearing = wrap_angle(np.arctan2(dy, dx) - yaw)
        curvature = np.where(dist > c.min_pursuit_distance, 2.0 * np.sin(bearing) / np.maximum(dist, 1e-9), 0.0)
        curvature = np.clip(curvature, -c.max_curvature, c.max_curvature)
        along = (path[:, k, 0] - x) * np.cos(yaw) + (path[:, k, 1] - y) * np.sin(yaw)  # behind the reference > 0
        wanted = np.maximum(ref_speed[:, k] + along / c.position_time, 0.0)
        accel = np.clip((wanted - v) / c.speed_time, -c.max_accel, c.max_accel)
        v_next = np.maximum(v + accel * dt, 0.0)
        mean_speed = 0.5 * (v + v_next)
        turn = np.clip(curvature * mean_speed, -c.max_yaw_rate, c.max_yaw_rate) * dt
        mid = yaw + 0.5 * turn
        chord = mean_speed * dt * np.sinc(turn / (2.0 * np.pi))  # sinc(t/2) in numpy's normalised convention
        x = x + chord * np.cos(mid)
        y = y + chord * np.sin(mid)
        yaw = yaw + turn
        v = v_next
        out[:, k, 0] = x
        out[:, k, 1] = y
    return out


def track_candidates(
    scenario: Scenario, agent: int, reference_xy: np.ndarray, config: TrackingConfig | None = None
) -> np.ndarray:
    """[M, F, 2] frames 11..10+F of `agent` tracking candidate paths [M, F, 2] from its logged frame-10 state."""
    now = scenario.current_index
    if not scenario.valid[agent, now]:
        raise CatbenchError(f"{scenario.scenario_id}: agent {agent} is not valid at frame {now}; nothing to track from")
    start = np.array([scenario.x[agent, now], scenario.y[agent, now]], np.float64)
    speed = float(np.hypot(scenario.vx[agent, now], scenario.vy[agent, now]))
    return track_paths(reference_xy, start, float(scenario.yaw[agent, now]), speed, scenario.dt, config)
