"""Headings of predicted positions: from smoothed positions, held while the agent is slower than `SLOW_SPEED`.

The rule every generated trajectory follows (the release's teleported opponents do the same): positions are smoothed
by a centred moving average over `SMOOTH_WINDOW` samples (the frame-10 position included, so the join is smooth),
velocity is the central finite difference of the smoothed positions, and the heading is the velocity's direction
wherever the speed reaches `SLOW_SPEED`, else the previous heading (the logged frame-10 yaw at the start).
"""

from __future__ import annotations

import numpy as np

from catbench.constants import DT, SLOW_SPEED

SMOOTH_WINDOW = 5
"""Samples of the centred moving average applied before differencing (0.5 s)."""


def smoothed_velocity(xy: np.ndarray, start_xy: np.ndarray, dt: float = DT) -> np.ndarray:
    """[..., T, 2] velocity of the positions xy [..., T, 2] that follow `start_xy` [..., 2] (m/s)."""
    xy = np.asarray(xy, np.float64)
    path = np.concatenate(
        [np.broadcast_to(np.asarray(start_xy, np.float64)[..., None, :], xy[..., :1, :].shape), xy], -2
    )
    half = SMOOTH_WINDOW // 2
    pad = [(0, 0)] * (path.ndim - 2) + [(half, half), (0, 0)]
    padded = np.pad(path, pad, mode="edge")
    kernel = np.ones(SMOOTH_WINDOW) / SMOOTH_WINDOW
    smooth = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="valid"), -2, padded)
    vel = np.gradient(smooth, dt, axis=-2)
    return vel[..., 1:, :]


def yaw_from_positions(
    xy: np.ndarray, start_xy: np.ndarray, start_yaw: np.ndarray | float, dt: float = DT
) -> np.ndarray:
    """[..., T] headings of positions xy [..., T, 2] that follow `start_xy` with heading `start_yaw`."""
    vel = smoothed_velocity(xy, start_xy, dt)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    moving = speed >= SLOW_SPEED
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    t = np.arange(xy.shape[-2])
    last = np.maximum.accumulate(np.where(moving, t, -1), axis=-1)
    held = np.take_along_axis(heading, np.maximum(last, 0), axis=-1)
    start = np.broadcast_to(np.asarray(start_yaw, np.float64)[..., None], held.shape)
    yaw = np.where(last >= 0, held, start)
    return (yaw + np.pi) % (2 * np.pi) - np.pi
