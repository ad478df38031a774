"""The one kinematic estimator of the adversary stage: yaw, speed, acceleration and yaw rate from positions.

Every generator derives a plan's heading and speed from its positions with `track_kinematics`, and the plausibility
measures (`catbench.adversary.plausibility`) use the same function on plans and on logged tracks alike, so that a
plan and a log are judged by one yardstick.

Estimator: Savitzky-Golay derivatives, i.e. a least-squares quadratic fitted to a sliding window of `SMOOTH_WINDOW`
frames (1.0 s) and differentiated analytically. Near the ends the fit of the first / last full window is evaluated
off-centre (scipy's `mode="interp"`). A quadratic fit is exact for constant-acceleration motion and, for a symmetric
window, points the velocity exactly along the tangent of a uniformly driven circle, so analytic trajectories give
their analytic values; a second derivative over a 1 s window damps the few-centimetre label noise of WOMD tracks
(noise gain ~7x per cm at 10 Hz instead of ~22x for a 0.7 s window).

Context: a plan (or a logged future) is estimated together with up to `CONTEXT_FRAMES` logged frames before frame 10,
so that frame 10 is fitted with a centred window and a plan that breaks the logged motion at the join shows there;
the peaks are then taken over frames 10..90 only.

Heading: the direction of the smoothed velocity where the speed is at least `SLOW_SPEED` (0.5 m/s), held from the
previous frame below it (a velocity direction at walking pace is noise). The first sample's heading is the logged
one and anchors the rest. Headings are tracked as an axis (angle modulo pi, unwrapped through time), so a vehicle
that stops and reverses keeps facing forward instead of flipping round; the box is the same either way, only the
drawn front and the yaw-rate estimate care. A motion direction that turns by more than 90 degrees between two
moving samples (after a hold) is read as a reversal.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from catbench.constants import DT, SLOW_SPEED
from catbench.scenario.types import Scenario, wrap_angle

SMOOTH_WINDOW = 11
"""Frames (odd) in each local quadratic fit: 1.0 s at 10 Hz."""

SMOOTH_ORDER = 2
"""Polynomial order of the local fit (quadratic: exact for constant acceleration)."""

CONTEXT_FRAMES = SMOOTH_WINDOW // 2
"""Logged frames before frame 10 that the estimator sees, so the join is fitted with a centred window."""


@lru_cache(maxsize=64)
def _fit_rows(window: int, order: int, deriv: int, dt: float) -> np.ndarray:
    """[window, window] weights: row r evaluates the `deriv`-th derivative of the window's fit at sample r."""
    offsets = np.arange(window, dtype=np.float64) - (window - 1) / 2.0
    vander = np.vander(offsets, order + 1, increasing=True)  # [w, order + 1]
    coef_from_values = np.linalg.pinv(vander)  # [order + 1, w]
    powers = np.arange(order + 1)
    # d^k/ds^k s^p = p!/(p-k)! s^(p-k), then divide by dt^k for time derivatives.
    factor = np.array([np.prod(np.arange(p - deriv + 1, p + 1)) if p >= deriv else 0.0 for p in powers])
    exps = np.clip(powers - deriv, 0, None)
    at = offsets[:, None] ** exps[None, :] * factor[None, :]  # [w, order + 1]
    return (at @ coef_from_values / dt**deriv).astype(np.float64)


def smooth_derivative(values: np.ndarray, deriv: int, dt: float = DT, window: int = SMOOTH_WINDOW) -> np.ndarray:
    """The `deriv`-th time derivative (0 = smoothed value) of `values` [..., T] along the last axis.

    Series shorter than `window` use the largest odd window that fits (at least 3 samples); a series of fewer than
    3 samples has no defined derivative and raises ValueError.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[-1]
    if n < 3:
        raise ValueError(f"smooth_derivative needs at least 3 samples, got {n}")
    w = min(window, n if n % 2 else n - 1)
    order = min(SMOOTH_ORDER, w - 1)
    rows = _fit_rows(w, order, deriv, float(dt))
    half = w // 2
    out = np.empty_like(values)
    windows = np.lib.stride_tricks.sliding_window_view(values, w, axis=-1)  # [..., n - w + 1, w]
    out[..., half : n - half] = windows @ rows[half]
    out[..., :half] = values[..., :w] @ rows[:half].T
    out[..., n - half :] = values[..., n - w :] @ rows[half + 1 :].T
    return out


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Kinematics of T samples of one or many tracks (leading shape B), all float64.

    Attributes:
      yaw: [B..., T] heading (rad), wrapped; sample 0 is the given join heading.
      speed: [B..., T] |smoothed velocity| (m/s).
      vx, vy: [B..., T] smoothed velocity (m/s).
      accel: [B..., T] acceleration along the heading (m/s^2): braking < 0.
      yaw_rate: [B..., T] time derivative of the (unwrapped) heading (rad/s).
    """

    yaw: np.ndarray
    speed: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    accel: np.ndarray
    yaw_rate: np.ndarray


def heading_from_velocity(vx: np.ndarray, vy: np.ndarray, yaw0: np.ndarray | float) -> np.ndarray:
    """[..., T] headings: velocity direction at >= SLOW_SPEED, held below it, axis-unwrapped and anchored at `yaw0`.

    Sample 0 is always `yaw0` (the logged heading at the join). Returned unwrapped (continuous); wrap it to store.
    """
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    yaw0 = np.broadcast_to(np.asarray(yaw0, dtype=np.float64), vx.shape[:-1])
    motion = np.arctan2(vy, vx)
    moving = np.hypot(vx, vy) >= SLOW_SPEED
    moving[..., 0] = True
    motion[..., 0] = yaw0
    # Hold: index of the latest moving sample at or before each sample.
    idx = np.where(moving, np.arange(vx.shape[-1]), 0)
    idx = np.maximum.accumulate(idx, axis=-1)
    held = np.take_along_axis(motion, idx, axis=-1)
    # Axis unwrap (modulo pi): a reversal keeps the heading; the anchor fixes which end is the front.
    axis = np.unwrap(2.0 * held, axis=-1) / 2.0
    return axis - axis[..., :1] + yaw0[..., None]


def track_kinematics(x: np.ndarray, y: np.ndarray, yaw0: np.ndarray | float, dt: float = DT) -> Kinematics:
    """Kinematics of tracks given positions [..., T] whose sample 0 is the join frame with logged heading `yaw0`."""
    vx = smooth_derivative(x, 1, dt)
    vy = smooth_derivative(y, 1, dt)
    ax = smooth_derivative(x, 2, dt)
    ay = smooth_derivative(y, 2, dt)
    yaw = heading_from_velocity(vx, vy, yaw0)
    yaw_rate = smooth_derivative(yaw, 1, dt)
    accel = ax * np.cos(yaw) + ay * np.sin(yaw)
    return Kinematics(
        yaw=wrap_angle(yaw),
        speed=np.hypot(vx, vy),
        vx=vx,
        vy=vy,
        accel=accel,
        yaw_rate=yaw_rate,
    )


def logged_context(scenario: Scenario, agent: int) -> tuple[np.ndarray, float]:
    """The agent's logged positions [C + 1, 2] up to and including frame 10, and the logged heading of the first.

    C <= `CONTEXT_FRAMES`: the contiguous valid frames just before frame 10 (none when frame 9 is invalid). They
    let the estimator see the motion into the join, so a plan that jumps in speed at frame 10 is measured there.
    """
    now = scenario.current_index
    first = now
    while first > now - CONTEXT_FRAMES and first > 0 and scenario.valid[agent, first - 1]:
        first -= 1
    xy = np.stack([scenario.x[agent, first : now + 1], scenario.y[agent, first : now + 1]], axis=-1)
    return xy.astype(np.float64), float(scenario.yaw[agent, first])


def future_kinematics(context_xy: np.ndarray, context_yaw: float, future_xy: np.ndarray, dt: float = DT) -> Kinematics:
    """Kinematics at frames 10..10+F of futures [..., F, 2] that continue `logged_context` ([C + 1, 2], heading).

    Returns arrays [..., F + 1]: sample 0 is frame 10 (the join), sample k is frame 10 + k. Futures need F + C >= 2.
    """
    future_xy = np.asarray(future_xy, dtype=np.float64)
    context = np.broadcast_to(np.asarray(context_xy, dtype=np.float64), future_xy.shape[:-2] + context_xy.shape)
    xy = np.concatenate([context, future_xy], axis=-2)
    kin = track_kinematics(xy[..., 0], xy[..., 1], context_yaw, dt)
    c = context_xy.shape[0] - 1
    return Kinematics(**{f: getattr(kin, f)[..., c:] for f in ("yaw", "speed", "vx", "vy", "accel", "yaw_rate")})
