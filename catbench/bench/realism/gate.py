"""The physical gate's measures of one vehicle track, from its raw positions as well as its smoothed kinematics.

The smoothed features (`catbench.adversary.kinematics`) hide what a viewer sees at once: a one-frame jump of 8 m is
a smooth bump of the Savitzky-Golay acceleration, and a heading derived from positions modulo pi turns a car
driving nose-first the wrong way into one reversing in its lane. The gate therefore also reads the raw positions,
joined to the logged frames before frame 10 (`logged_context`), and the heading the plan shows:
- `jump`: peak |change of the raw velocity vector| per frame / dt (m/s^2), the join included: teleports;
- `lateral`: peak raw speed across the shown heading (m/s): sliding sideways;
- `reverse`: peak raw speed against the shown heading (m/s): heading inconsistent with the motion;
- `accel`, `yaw_rate`: peaks of the smoothed |acceleration| and |yaw rate| over frames 10.. (`kinematic_peaks`);
- `offroad`: the deepest the centre goes beyond a road edge (m; negative: always on the road; -100 without an edge
  near);
- `spawn_overlap`: the box overlaps non-ego traffic at frame 11; `wrong_way`: `catbench.bench.realism.flags`.
The continuous measures' limits are calibrated on the train logs (`catbench.bench.realism.model`), and so is which
boolean counts: one the logs of the track's type raise themselves (pedestrians overlap in groups) does not.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from catbench.adversary.kinematics import logged_context
from catbench.adversary.plausibility import kinematic_peaks

CONTINUOUS = ("jump", "lateral", "reverse", "accel", "yaw_rate", "offroad")
BOOLEAN = ("spawn_overlap", "wrong_way")
GATE = CONTINUOUS + BOOLEAN
"""A track's gate measures, as stored per plan (`catbench.bench.realism.episode`)."""

Gate = Mapping[str, float | bool]
NO_EDGE = -100.0
"""`offroad` of a track with no road edge near (finite, so that it is stored as JSON)."""


def raw_velocity(context_xy: np.ndarray, future_xy: np.ndarray, dt: float) -> np.ndarray:
    """[..., C + F, 2] finite-difference velocities of the logged context [C + 1, 2] followed by futures [..., F, 2];
    the last F are those into frames 11..10+F."""
    future_xy = np.asarray(future_xy, np.float64)
    context = np.broadcast_to(np.asarray(context_xy, np.float64), future_xy.shape[:-2] + context_xy.shape)
    return np.diff(np.concatenate([context, future_xy], axis=-2), axis=-2) / dt


def raw_measures(context_xy: np.ndarray, future_xy: np.ndarray, future_yaw: np.ndarray,
                 dt: float) -> dict[str, np.ndarray]:  # fmt: skip
    """{"jump", "lateral", "reverse"} [...] of futures [..., F, 2] with their shown headings [..., F]."""
    vel = raw_velocity(context_xy, future_xy, dt)
    f = future_xy.shape[-2]
    jump = np.linalg.norm(np.diff(vel, axis=-2), axis=-1).max(axis=-1, initial=0.0) / dt
    v = vel[..., -f:, :]
    c, s = np.cos(future_yaw), np.sin(future_yaw)
    along, across = v[..., 0] * c + v[..., 1] * s, -v[..., 0] * s + v[..., 1] * c
    return {"jump": jump, "lateral": np.abs(across).max(axis=-1), "reverse": np.maximum(-along, 0.0).max(axis=-1)}


def gate_measures(scenario, agent: int, future_xyyaw: np.ndarray, edge_distance: np.ndarray, spawn_overlap: bool,
                  wrong_way: bool) -> dict[str, float | bool]:  # fmt: skip
    """The `GATE` measures of one track: poses [F, 3] of frames 11..10+F, its signed edge distances [F] (NaN: no
    edge near), whether it overlaps other traffic at frame 11 and whether it drives the wrong way."""
    xyyaw = np.asarray(future_xyyaw, np.float64)
    context_xy, context_yaw = logged_context(scenario, agent)
    raw = raw_measures(context_xy, xyyaw[:, :2], xyyaw[:, 2], scenario.dt)
    accel, yaw_rate, _ = kinematic_peaks(context_xy, context_yaw, xyyaw[:, :2], scenario.dt)
    depth = np.nan_to_num(np.asarray(edge_distance, np.float64), nan=NO_EDGE).max(initial=NO_EDGE)
    return {**{k: float(v) for k, v in raw.items()}, "accel": float(accel), "yaw_rate": float(yaw_rate),
            "offroad": float(max(depth, NO_EDGE)), "spawn_overlap": bool(spawn_overlap),
            "wrong_way": bool(wrong_way)}  # fmt: skip


def gate_failures(gate: Gate, limits: Mapping[str, float], booleans: tuple[str, ...] = BOOLEAN) -> tuple[str, ...]:
    """The measures of `gate` over their `limits` (continuous) or set (those of `booleans`), in `GATE` order."""
    over = [k for k in CONTINUOUS if float(gate[k]) > limits[k]]
    return tuple(over + [k for k in BOOLEAN if k in booleans and gate[k]])
