"""Range sensing in numpy: a lidar against agent boxes and the distances to the road edges on either side.

The lidar is cast outside MuJoCo: `mj_multiRay` cannot skip the curbs and parked agents of the collision model
(its cost grows with every geom, filtered or not: 72 beams cost ~30 us among 30 boxes but ~150-200 us once 270
parked boxes or 1,300 curbs are in the model), and a vehicles-only model would need its geom set changed every
step. The slab test below runs on the agents within range only and sees every agent of the episode, whether or
not the collision model holds it. `catbench.sim.timing` measures both on real scenes.
"""

from __future__ import annotations

import math

import numpy as np


def beam_angles(n_beams: int) -> np.ndarray:
    """[B] beam angles in the ego frame (rad): beam 0 straight ahead, counter-clockwise, evenly spaced."""
    return np.arange(n_beams) * (2.0 * math.pi / n_beams)


class Lidar:
    """A planar lidar of `n_beams` beams from the ego centre, returning distances in [0, max_range].

    A beam that starts inside a box returns 0; a beam that hits nothing returns `max_range`.
    """

    def __init__(self, n_beams: int, max_range: float):
        self.n_beams = n_beams
        self.max_range = float(max_range)
        angles = beam_angles(n_beams)
        beams = np.stack([np.cos(angles), np.sin(angles)])  # [2, B]
        # No exact zeros (sin 0): then a beam is never exactly parallel to an axis-aligned box's side, and the
        # slab terms below stay finite (a parallel beam gets |t| ~ 1e15 instead of inf - inf).
        beams[beams == 0.0] = 1e-15
        self._beams = beams

    def scan(
        self, x: float, y: float, yaw: float, bx: np.ndarray, by: np.ndarray, byaw: np.ndarray, half: np.ndarray
    ) -> np.ndarray:
        """[B] float64 distances from an ego at (x, y, yaw) to boxes with centres `bx, by [N]`, headings `byaw [N]`
        and half extents `half [N, 2]` (length / 2, width / 2)."""
        dx = bx - x
        dy = by - y
        reach = self.max_range + np.hypot(half[:, 0], half[:, 1])
        near = dx * dx + dy * dy <= reach * reach
        if not near.any():
            return np.full(self.n_beams, self.max_range)
        dx, dy, phi, half = dx[near], dy[near], byaw[near] - yaw, half[near]
        co, so = math.cos(yaw), math.sin(yaw)
        ex = co * dx + so * dy  # box centres in the ego frame
        ey = co * dy - so * dx
        cp, sp = np.cos(phi), np.sin(phi)
        n = len(cp)
        # Rows 0..n-1 are the boxes' length axes, rows n..2n-1 their width axes, in the ego frame. Along an axis
        # with unit vector a, where the box centre sits at c and the box spans c +- h, beam j (unit d_j) is inside
        # the slab for t in [c / (a.d_j) -+ h / |a.d_j|]. Both terms are reciprocals of one matrix product
        # (a / c) @ D and (a / h) @ D, which keeps the [2n, B] work to a few whole-array operations.
        axes = np.empty((2 * n, 2))
        axes[:n, 0], axes[:n, 1], axes[n:, 0], axes[n:, 1] = cp, sp, -sp, cp
        centre = np.concatenate([ex * cp + ey * sp, ey * cp - ex * sp])
        centre[np.abs(centre) < 1e-9] = 1e-9
        extent = np.concatenate([half[:, 0], half[:, 1]])
        mid = 1.0 / ((axes / centre[:, None]) @ self._beams)
        spread = np.abs(1.0 / ((axes / extent[:, None]) @ self._beams))
        t_near = mid - spread
        t_far = mid + spread
        enter = np.maximum(t_near[:n], t_near[n:])
        np.maximum(enter, 0.0, out=enter)
        leave = np.minimum(t_far[:n], t_far[n:])
        enter[leave < enter] = np.inf
        return np.minimum(enter.min(axis=0), self.max_range)


class EdgeSensor:
    """Distance from the ego centre to the nearest road-edge segment on its left and on its right, capped.

    A segment is on the left when its point closest to the ego lies at a positive lateral coordinate in the ego
    frame. Segments are fixed per scene, so their arrays are prepared once.
    """

    def __init__(self, segments: np.ndarray, max_range: float):
        seg = np.asarray(segments, np.float64).reshape(-1, 2, 2)
        self.max_range = float(max_range)
        self._ax = seg[:, 0, 0].copy()
        self._ay = seg[:, 0, 1].copy()
        self._dx = seg[:, 1, 0] - seg[:, 0, 0]
        self._dy = seg[:, 1, 1] - seg[:, 0, 1]
        len2 = self._dx * self._dx + self._dy * self._dy
        self._inv_len2 = np.where(len2 > 0, 1.0 / np.where(len2 > 0, len2, 1.0), 0.0)

    def distances(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(left, right) distances in [0, max_range] (m)."""
        if len(self._ax) == 0:
            return self.max_range, self.max_range
        wx = x - self._ax
        wy = y - self._ay
        t = np.clip((wx * self._dx + wy * self._dy) * self._inv_len2, 0.0, 1.0)
        # Vector from the ego to the closest point of each segment.
        px = t * self._dx - wx
        py = t * self._dy - wy
        d = np.hypot(px, py)
        lateral = math.cos(yaw) * py - math.sin(yaw) * px
        left = d[lateral > 0]
        right = d[lateral <= 0]
        cap = self.max_range
        return (min(float(left.min()), cap) if left.size else cap, min(float(right.min()), cap) if right.size else cap)
