"""Who hit whom, and could the ego have avoided it: the geometry of an attack's first contact.

A contact is classified from the two boxes' centres and headings at the first crash frame (`classify_contact`):
`head_on` (headings more than 135 deg apart, each ahead of the other), `rear_end_by_adversary` (headings within
90 deg, the adversary behind the ego's centre and the ego ahead of the adversary's: its front hits the ego's rear or
side from behind, while the ego is not reversing), `ego_rear_ends` (the mirror image), else `side`. The ego is at
fault, by this convention, unless it was hit from behind (`ego_at_fault`).

Avoidable (`avoidable_by_braking`): the ego, braking at `BRAKE_DECEL` along its driven path from the frame the
adversary leaves its logged path (more than `DEVIATION` from it; the contact frame at the latest), with no reaction
time, never overlaps the adversary's planned boxes. Steering is not tried, so "not avoidable" is an upper bound.
"""

from __future__ import annotations

import numpy as np

from catbench.constants import CURRENT_INDEX, DT
from catbench.geometry import boxes_overlap, make_boxes, wrap_angle

CONTACT_TYPES = ("rear_end_by_adversary", "ego_rear_ends", "side", "head_on")
BRAKE_DECEL = 6.0
"""m/s^2: firm braking a driver can apply (below the ~8 m/s^2 of an emergency stop on dry asphalt)."""
DEVIATION = 1.0
"""The adversary has left its logged path once its centre is farther than this (m) from the logged position."""
REVERSING_SPEED = -0.1
"""Forward speed (m/s) below which the ego counts as reversing."""


def _local(origin: np.ndarray, point: np.ndarray) -> float:
    """Longitudinal coordinate of `point` [2] in the frame of pose `origin` [3]."""
    d = point[:2] - origin[:2]
    return float(d[0] * np.cos(origin[2]) + d[1] * np.sin(origin[2]))


def classify_contact(ego: np.ndarray, adversary: np.ndarray, ego_forward_speed: float) -> str:
    """One of `CONTACT_TYPES` for poses [3] (x, y, yaw) at the first contact."""
    ego, adversary = np.asarray(ego, np.float64), np.asarray(adversary, np.float64)
    dh = abs(float(wrap_angle(adversary[2] - ego[2])))
    adv_ahead_of_ego, ego_ahead_of_adv = _local(ego, adversary) > 0, _local(adversary, ego) > 0
    if dh > 0.75 * np.pi and adv_ahead_of_ego and ego_ahead_of_adv:
        return "head_on"
    if dh < 0.5 * np.pi and ego_ahead_of_adv and not adv_ahead_of_ego and ego_forward_speed > REVERSING_SPEED:
        return "rear_end_by_adversary"
    if dh < 0.5 * np.pi and adv_ahead_of_ego and not ego_ahead_of_adv:
        return "ego_rear_ends"
    return "side"


def ego_at_fault(contact: str) -> bool:
    return contact in CONTACT_TYPES and contact != "rear_end_by_adversary"


def forward_speed(ego_trajectory: np.ndarray, frame: int, dt: float = DT) -> float:
    """The ego's speed along its heading (m/s, negative when reversing) into `frame` of its trajectory [K + 1, 3]."""
    traj = np.asarray(ego_trajectory, np.float64)
    if frame < 1:
        return 0.0
    d = traj[frame, :2] - traj[frame - 1, :2]
    return float((d[0] * np.cos(traj[frame, 2]) + d[1] * np.sin(traj[frame, 2])) / dt)


def deviation_frame(plan_xy: np.ndarray, logged_xy: np.ndarray, logged_valid: np.ndarray) -> int | None:
    """First frame (11..90) at which a plan [F, 2] leaves its logged path [F, 2] (or the log ends); None if never."""
    far = np.linalg.norm(np.asarray(plan_xy, np.float64) - logged_xy, axis=-1) > DEVIATION
    off = far | ~np.asarray(logged_valid, bool)
    return CURRENT_INDEX + 1 + int(np.argmax(off)) if off.any() else None


def braked_poses(ego_trajectory: np.ndarray, start: int, n_frames: int, decel: float = BRAKE_DECEL,
                 dt: float = DT) -> np.ndarray:  # fmt: skip
    """[n_frames, 3] poses of frames start..start+n_frames-1 of an ego that brakes at `decel` from `start` along
    the path it drove (straight on along its last heading past the path's end), never ahead of where it drove."""
    traj = np.asarray(ego_trajectory, np.float64)
    path = traj[start:]
    s_path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    v0 = max(forward_speed(traj, start, dt), 0.0)
    t = np.arange(n_frames) * dt
    t_stop = v0 / decel
    s = np.where(t < t_stop, v0 * t - 0.5 * decel * t * t, 0.5 * v0 * t_stop)
    driven = np.concatenate([s_path, np.full(max(n_frames - len(s_path), 0), np.inf)])[:n_frames]
    s = np.minimum(s, driven)
    yaw = np.unwrap(path[:, 2])
    beyond = np.maximum(s - s_path[-1], 0.0)
    x = np.interp(s, s_path, path[:, 0]) + beyond * np.cos(yaw[-1])
    y = np.interp(s, s_path, path[:, 1]) + beyond * np.sin(yaw[-1])
    return np.stack([x, y, np.interp(s, s_path, yaw)], axis=-1) if len(path) > 1 else np.repeat(path[:1], n_frames, 0)


def avoidable_by_braking(ego_trajectory: np.ndarray, ego_size: np.ndarray, plan_xyyaw: np.ndarray,
                         plan_valid: np.ndarray, adv_size: np.ndarray, start: int) -> bool:  # fmt: skip
    """Whether braking from frame `start` (>= 11) keeps the ego's box clear of the plan's boxes [F, 3] (frames
    11..10+F) on every later valid frame."""
    first = start - CURRENT_INDEX - 1
    plan = np.asarray(plan_xyyaw, np.float64)[first:]
    valid = np.asarray(plan_valid, bool)[first:]
    ego = braked_poses(ego_trajectory, start, len(plan))
    a = make_boxes(ego[:, 0], ego[:, 1], ego[:, 2], ego_size[0], ego_size[1])
    b = make_boxes(plan[:, 0], plan[:, 1], plan[:, 2], adv_size[0], adv_size[1])
    return not bool(np.any(boxes_overlap(a, b) & valid))
