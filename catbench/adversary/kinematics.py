"""The one kinematic yardstick of the adversary stage: yaw, speed, acceleration and yaw rate of plans and logs.

Every generator derives a plan's heading and speed from its positions with the Savitzky-Golay estimator of
`catbench.kinematics` (`track_kinematics`), and the plausibility measures (`catbench.adversary.plausibility`) use
the same function on plans and on logged tracks alike, so that a plan and a log are judged by one yardstick.

Context: a plan (or a logged future) is estimated together with up to `CONTEXT_FRAMES` logged frames before frame 10,
so that frame 10 is fitted with a centred window and a plan that breaks the logged motion at the join shows there;
the peaks are then taken over frames 10..90 only. The first sample's heading is the logged one and anchors the rest."""

from __future__ import annotations

import numpy as np

from catbench.constants import DT
from catbench.kinematics import SAVGOL_WINDOW, Kinematics, track_kinematics
from catbench.scenario.types import Scenario

CONTEXT_FRAMES = SAVGOL_WINDOW // 2
"""Logged frames before frame 10 that the estimator sees, so the join is fitted with a centred window."""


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
