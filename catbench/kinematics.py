"""Velocities and headings from positions: every estimator of the project, below every stage.

Two smoothings are needed, for two purposes, and each has its own name here:

- **Savitzky-Golay** (`savgol_derivative`, `track_kinematics`): a least-squares quadratic fitted to a sliding
  window of `SAVGOL_WINDOW` frames (1.0 s) and differentiated analytically. It *measures* motion: the adversary
  stage judges plans and logs by it (peak acceleration, yaw rate, curvature; `catbench.adversary.kinematics`). A
  quadratic fit is exact for constant-acceleration motion and, for a symmetric window, points the velocity exactly
  along the tangent of a uniformly driven circle; a second derivative over a 1 s window damps the few-centimetre
  label noise of WOMD tracks (noise gain ~7x per cm at 10 Hz instead of ~22x for a 0.7 s window). Near the ends the
  fit of the first / last full window is evaluated off-centre.
- **Moving average** (`moving_average_velocity`, `moving_average_yaw`): a centred moving average over
  `MOVING_AVERAGE_WINDOW` samples (0.5 s, the start position included so the join is smooth), then central finite
  differences. It *assigns* headings to predicted positions (the prior's modes and reference predictors).

Both derive headings by one rule, `held_heading`: the velocity's direction where the speed reaches `SLOW_SPEED`,
held from the latest such sample below it (a direction at walking pace is noise), the start heading before the first.
The importer's `finite_difference_velocity` fills logged velocities a source does not store: unsmoothed, so a
logged track keeps its own values.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from catbench.constants import DT, SLOW_SPEED
from catbench.geometry import wrap_angle

SAVGOL_WINDOW = 11
"""Frames (odd) in each local quadratic fit of the Savitzky-Golay estimator: 1.0 s at 10 Hz."""

SAVGOL_ORDER = 2
"""Polynomial order of the local fit (quadratic: exact for constant acceleration)."""

MOVING_AVERAGE_WINDOW = 5
"""Samples of the centred moving average applied before differencing (0.5 s)."""


def last_moving_index(speed: np.ndarray) -> np.ndarray:
    """[..., T] index of the latest sample at or before each one whose speed reaches `SLOW_SPEED`; -1 before any."""
    t = np.arange(np.shape(speed)[-1])
    return np.maximum.accumulate(np.where(np.asarray(speed) >= SLOW_SPEED, t, -1), axis=-1)


def held_heading(heading: np.ndarray, speed: np.ndarray, start: np.ndarray | float) -> np.ndarray:
    """[..., T] `heading` of the latest sample at >= `SLOW_SPEED` (at or before each sample), `start` before any."""
    last = last_moving_index(speed)
    held = np.take_along_axis(heading, np.maximum(last, 0), axis=-1)
    return np.where(last >= 0, held, np.broadcast_to(np.asarray(start, np.float64)[..., None], held.shape))


# ----------------------------------------------------------------------------------------------------------------
# Savitzky-Golay: measuring motion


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


def savgol_derivative(values: np.ndarray, deriv: int, dt: float = DT, window: int = SAVGOL_WINDOW) -> np.ndarray:
    """The `deriv`-th time derivative (0 = smoothed value) of `values` [..., T] along the last axis.

    Series shorter than `window` use the largest odd window that fits (at least 3 samples); a series of fewer than
    3 samples has no defined derivative and raises ValueError.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[-1]
    if n < 3:
        raise ValueError(f"savgol_derivative needs at least 3 samples, got {n}")
    w = min(window, n if n % 2 else n - 1)
    order = min(SAVGOL_ORDER, w - 1)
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
    """[..., T] headings: `held_heading` of the velocity anchored at `yaw0` (sample 0), axis-unwrapped.

    Headings are tracked as an axis (angle modulo pi, unwrapped through time), so a vehicle that stops and reverses
    keeps facing forward instead of flipping round; a direction that turns by more than 90 degrees between two
    moving samples (after a hold) is read as a reversal. Returned unwrapped (continuous); wrap it to store.
    """
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    yaw0 = np.broadcast_to(np.asarray(yaw0, dtype=np.float64), vx.shape[:-1])
    later = held_heading(np.arctan2(vy[..., 1:], vx[..., 1:]), np.hypot(vx[..., 1:], vy[..., 1:]), yaw0)
    held = np.concatenate([yaw0[..., None], later], axis=-1)
    axis = np.unwrap(2.0 * held, axis=-1) / 2.0
    return axis - axis[..., :1] + yaw0[..., None]


def track_kinematics(x: np.ndarray, y: np.ndarray, yaw0: np.ndarray | float, dt: float = DT) -> Kinematics:
    """Savitzky-Golay kinematics of tracks given positions [..., T] whose sample 0 has the logged heading `yaw0`."""
    vx = savgol_derivative(x, 1, dt)
    vy = savgol_derivative(y, 1, dt)
    ax = savgol_derivative(x, 2, dt)
    ay = savgol_derivative(y, 2, dt)
    yaw = heading_from_velocity(vx, vy, yaw0)
    yaw_rate = savgol_derivative(yaw, 1, dt)
    accel = ax * np.cos(yaw) + ay * np.sin(yaw)
    return Kinematics(yaw=wrap_angle(yaw), speed=np.hypot(vx, vy), vx=vx, vy=vy, accel=accel, yaw_rate=yaw_rate)


# ----------------------------------------------------------------------------------------------------------------
# Moving average: headings of predicted positions


def moving_average_velocity(xy: np.ndarray, start_xy: np.ndarray, dt: float = DT) -> np.ndarray:
    """[..., T, 2] velocity (m/s) of the positions xy [..., T, 2] that follow `start_xy` [..., 2]."""
    xy = np.asarray(xy, np.float64)
    path = np.concatenate(
        [np.broadcast_to(np.asarray(start_xy, np.float64)[..., None, :], xy[..., :1, :].shape), xy], -2
    )
    half = MOVING_AVERAGE_WINDOW // 2
    pad = [(0, 0)] * (path.ndim - 2) + [(half, half), (0, 0)]
    padded = np.pad(path, pad, mode="edge")
    kernel = np.ones(MOVING_AVERAGE_WINDOW) / MOVING_AVERAGE_WINDOW
    smooth = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="valid"), -2, padded)
    vel = np.gradient(smooth, dt, axis=-2)
    return vel[..., 1:, :]


def moving_average_yaw(
    xy: np.ndarray, start_xy: np.ndarray, start_yaw: np.ndarray | float, dt: float = DT
) -> np.ndarray:
    """[..., T] wrapped headings of positions xy [..., T, 2] that follow `start_xy` with heading `start_yaw`."""
    vel = moving_average_velocity(xy, start_xy, dt)
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    return wrap_angle(held_heading(heading, np.hypot(vel[..., 0], vel[..., 1]), start_yaw))


# ----------------------------------------------------------------------------------------------------------------
# Unsmoothed: logged velocities a source does not store


def finite_difference_velocity(pos: np.ndarray, valid: np.ndarray, dt: float = DT) -> np.ndarray:
    """[T, 2] finite differences on consecutive valid frames (central where both neighbours are valid), 0 alone."""
    vel = np.zeros_like(pos)
    step = valid[1:] & valid[:-1]
    diff = np.where(step[:, None], (pos[1:] - pos[:-1]) / dt, 0.0)
    count = np.zeros(len(pos))
    vel[1:] += diff
    count[1:] += step
    vel[:-1] += diff
    count[:-1] += step
    return np.where(count[:, None] > 0, vel / np.maximum(count, 1)[:, None], 0.0)
