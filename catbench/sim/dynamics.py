"""The ego's dynamics: a kinematic bicycle driven by a normalised action.

State: box centre (x, y), heading `yaw`, speed `v` (m/s, along the heading) and the front-wheel angle `steer`.
The two axles sit symmetrically about the box centre, `wheelbase = wheelbase_fraction * length` apart (0.6 of
the length: a 4.7 m car gets a 2.82 m wheelbase, typical for sedans). As in every kinematic bicycle the rear
axle moves along its heading and turns at curvature tan(steer) / wheelbase, so under constant steer the rear axle
runs on a circle of radius wheelbase / tan(steer) and the box centre on one of radius
sqrt((wheelbase / tan(steer))^2 + (wheelbase / 2)^2).

Integration per substep is exact for piecewise-constant commands: the speed changes linearly (clamped to
[0, max_speed]), the rear axle advances by the trapezoidal arc length along a circular arc (a chord of length
ds * sinc(dpsi / 2) at the mean heading), and the centre is placed half a wheelbase ahead of the rear axle.

Action a in [-1, 1]^2: steer = a0 * max_steer; a1 >= 0 accelerates at a1 * max_accel, a1 < 0 brakes at
|a1| * max_brake (braking never reverses: the speed stops at 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BicycleConfig:
    """Bicycle parameters (the project's choice: docs/paper_vs_release.md, "Measurement targets").

    Attributes:
      wheelbase_fraction: wheelbase as a fraction of the ego's logged length.
      max_steer: largest front-wheel angle (rad), 40 degrees.
      max_accel: throttle at a1 = 1 (m/s^2).
      max_brake: deceleration at a1 = -1 (m/s^2).
      max_speed: speed clamp (m/s); the lower clamp is 0 (no reversing).
    """

    wheelbase_fraction: float = 0.6
    max_steer: float = math.radians(40.0)
    max_accel: float = 3.5
    max_brake: float = 8.0
    max_speed: float = 35.0


@dataclass
class BicycleState:
    """Mutable ego state (Python floats, because the hot loop steps one ego at a time).

    Attributes:
      x, y: box centre (m).
      yaw: heading (rad, wrapped to [-pi, pi)).
      speed: m/s along the heading, in [0, max_speed].
      steer: front-wheel angle (rad).
      yaw_rate: rad/s over the last substep.
    """

    x: float
    y: float
    yaw: float
    speed: float
    steer: float = 0.0
    yaw_rate: float = 0.0


def command(action0: float, action1: float, config: BicycleConfig) -> tuple[float, float]:
    """(steer angle, longitudinal acceleration) of a normalised action, each component clipped to [-1, 1]."""
    a0 = min(max(float(action0), -1.0), 1.0)
    a1 = min(max(float(action1), -1.0), 1.0)
    accel = a1 * config.max_accel if a1 >= 0.0 else a1 * config.max_brake
    return a0 * config.max_steer, accel


def advance_substeps(
    x: float,
    y: float,
    yaw: float,
    speed: float,
    steer: float,
    accel: float,
    wheelbase: float,
    dt: float,
    config: BicycleConfig,
    n: int,
) -> tuple[list[float], list[float], list[float], float, float]:
    """`n` substeps of `dt` seconds under one constant command, in one call (a decision step's substeps; the ego
    is kinematic, so its poses do not wait for the contacts): the centre and heading after each substep, then
    the final speed and yaw rate. Loop-invariant terms are hoisted without changing any float."""
    xs: list[float] = []
    ys: list[float] = []
    yaws: list[float] = []
    tan_steer = math.tan(steer)
    back = 0.5 * wheelbase
    dv = accel * dt
    max_speed = config.max_speed
    cos, sin, pi, two_pi = math.cos, math.sin, math.pi, 2.0 * math.pi
    dpsi = 0.0
    for _ in range(n):
        v1 = min(max(speed + dv, 0.0), max_speed)
        ds = 0.5 * (speed + v1) * dt
        dpsi = ds * tan_steer / wheelbase
        half = 0.5 * dpsi
        chord = ds * (sin(half) / half if abs(half) > 1e-9 else 1.0)
        yaw1 = yaw + dpsi
        mid = yaw + half
        x = x - back * cos(yaw) + chord * cos(mid) + back * cos(yaw1)
        y = y - back * sin(yaw) + chord * sin(mid) + back * sin(yaw1)
        yaw = (yaw1 + pi) % two_pi - pi
        speed = v1
        xs.append(x)
        ys.append(y)
        yaws.append(yaw)
    return xs, ys, yaws, speed, dpsi / dt


def step_bicycle(
    state: BicycleState, steer: float, accel: float, wheelbase: float, dt: float, config: BicycleConfig
) -> None:
    """Advance `state` in place by `dt` seconds under a constant steer angle and acceleration."""
    xs, ys, yaws, state.speed, state.yaw_rate = advance_substeps(
        state.x, state.y, state.yaw, state.speed, steer, accel, wheelbase, dt, config, 1
    )
    state.x, state.y, state.yaw = xs[0], ys[0], yaws[0]
    state.steer = steer
