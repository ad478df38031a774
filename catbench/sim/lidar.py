"""Range sensing in numpy: a lidar against agent boxes and the distances to the road edges on either side.

The lidar is cast outside MuJoCo: `mj_multiRay` cannot skip the curbs and parked agents of the collision model
(its cost grows with every geom, filtered or not: 72 beams cost ~30 us among 30 boxes but ~150-200 us once 270
parked boxes or 1,300 curbs are in the model), and a vehicles-only model would need its geom set changed every
step. The slab test below runs on the agents within range only and sees every agent of the episode, whether or
not the collision model holds it. `catbench.sim.timing` measures both on real scenes.

Both sensors are written for the per-step cost of a numpy call (~0.5-1 us each, whatever the array size here):
everything that does not depend on the ego is tabulated once per episode (`LidarFrames`, `EdgeSensor`), and the
per-step work is ~25 whole-array operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def beam_angles(n_beams: int) -> np.ndarray:
    """[B] beam angles in the ego frame (rad): beam 0 straight ahead, counter-clockwise, evenly spaced."""
    return np.arange(n_beams) * (2.0 * math.pi / n_beams)


@dataclass(frozen=True, eq=False)
class LidarFrames:
    """Per-frame box tables of the M agents the lidar sees (T frames).

    Attributes:
      x, y: [T, M] float64 box centres.
      valid: [T, M] bool.
      rows: [T, 6, M] float64 per frame: cos yaw, sin yaw, the centre along the box's length axis (u . c), along
        its width axis (v . c), half length, half width.
      reach2: [M] squared distance beyond which a box cannot intersect a beam.
    """

    x: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    rows: np.ndarray
    reach2: np.ndarray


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

    def frames(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, valid: np.ndarray, half: np.ndarray) -> LidarFrames:
        """Tabulate boxes with poses `x, y, yaw, valid [T, M]` and half extents `half [M, 2]`."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        c, s = np.cos(yaw), np.sin(yaw)
        t, m = x.shape
        rows = np.empty((t, 6, m))
        rows[:, 0], rows[:, 1] = c, s
        rows[:, 2] = c * x + s * y
        rows[:, 3] = c * y - s * x
        rows[:, 4], rows[:, 5] = half[:, 0], half[:, 1]
        reach = self.max_range + np.hypot(half[:, 0], half[:, 1])
        return LidarFrames(
            np.ascontiguousarray(x), np.ascontiguousarray(y), np.ascontiguousarray(valid), rows, reach * reach
        )

    def scan_frame(self, frames: LidarFrames, f: int, x: float, y: float, yaw: float) -> np.ndarray:
        """[B] distances from an ego at (x, y, yaw) to the boxes of frame `f`."""
        dx = frames.x[f] - x
        dy = frames.y[f] - y
        near = dx * dx
        near += dy * dy
        idx = ((near <= frames.reach2) & frames.valid[f]).nonzero()[0]
        if len(idx) == 0:
            return np.full(self.n_beams, self.max_range)
        return self._cast(x, y, yaw, frames.rows[f][:, idx])

    def scan(
        self, x: float, y: float, yaw: float, bx: np.ndarray, by: np.ndarray, byaw: np.ndarray, half: np.ndarray
    ) -> np.ndarray:
        """[B] distances from an ego at (x, y, yaw) to boxes with centres `bx, by [N]`, headings `byaw [N]` and
        half extents `half [N, 2]` (length / 2, width / 2)."""
        one = self.frames(np.asarray(bx)[None], np.asarray(by)[None], np.asarray(byaw)[None],
                          np.ones((1, len(bx)), bool), np.asarray(half, np.float64))  # fmt: skip
        return self.scan_frame(one, 0, x, y, yaw)

    def _cast(self, x: float, y: float, yaw: float, rows: np.ndarray) -> np.ndarray:
        cu, su, uc, vc, hl, hw = rows
        n = len(cu)
        # Along a box axis with unit vector a, where the box centre sits at c (relative to the ego) and the box
        # spans c +- h, beam j (world unit vector d_j) is inside the slab for t in [c / (a.d_j) -+ h / |a.d_j|].
        # Both terms are reciprocals of rows of one matrix product [a / c; a / h] @ D, which keeps the [2n, B]
        # work to a few whole-array operations. Rows 0..n-1 are the length axes, n..2n-1 the width axes.
        a = np.empty((4 * n, 2))
        a[: 2 * n, 0] = a[2 * n :, 0] = np.concatenate([cu, -su])
        a[: 2 * n, 1] = a[2 * n :, 1] = np.concatenate([su, cu])
        centre = np.concatenate([uc - cu * x - su * y, vc + su * x - cu * y])
        centre[np.abs(centre) < 1e-9] = 1e-9
        scale = np.concatenate([centre, hl, hw])
        a /= scale[:, None]
        c, s = math.cos(yaw), math.sin(yaw)
        beams = np.array([[c, -s], [s, c]]) @ self._beams
        inv = a @ beams
        np.reciprocal(inv, out=inv)
        mid = inv[: 2 * n]
        spread = np.abs(inv[2 * n :])
        t_near = mid - spread
        mid += spread  # t_far
        enter = np.maximum(t_near[:n], t_near[n:])
        np.maximum(enter, 0.0, out=enter)
        leave = np.minimum(mid[:n], mid[n:])
        enter[leave < enter] = np.inf
        out = np.minimum.reduce(enter, axis=0)
        np.minimum(out, self.max_range, out=out)
        return out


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
        self._dx_l = self._dx / np.where(len2 > 0, len2, 1.0)
        self._dy_l = self._dy / np.where(len2 > 0, len2, 1.0)

    def distances(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(left, right) distances in [0, max_range] (m)."""
        cap = self.max_range
        if len(self._ax) == 0:
            return cap, cap
        wx = self._ax - x  # ego -> segment start
        wy = self._ay - y
        t = wx * self._dx_l
        t += wy * self._dy_l
        np.negative(t, out=t)
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        wx += t * self._dx  # ego -> closest point
        wy += t * self._dy
        lateral = wy * math.cos(yaw)
        lateral -= wx * math.sin(yaw)
        dist = np.hypot(wx, wy)
        left = lateral > 0
        minimum = np.minimum.reduce  # the ufunc itself: np.min's Python wrapper costs as much as the work
        return float(minimum(dist, where=left, initial=cap)), float(minimum(dist, where=~left, initial=cap))
