"""Range sensing in numpy: a lidar against agent boxes and the distances to the road edges on either side.

The lidar is cast outside MuJoCo: `mj_multiRay` cannot skip the curbs and parked agents of the collision model
(its cost grows with every geom, filtered or not: 72 beams cost ~30 us among 30 boxes but ~150-200 us once 270
parked boxes or 1,300 curbs are in the model), and a vehicles-only model would need its geom set changed every
step. The slab test below runs on the agents within range only and sees every agent of the episode, whether or
not the collision model holds it. `python -m catbench bench sim-design` (`catbench.bench.sim_design`) measures
both on real scenes.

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

    Box i has two axes, its length axis u_i (row [0, i] of the axis tables) and its width axis v_i (row [1, i]),
    unit vectors; one gather per table picks the boxes in range.

    Attributes:
      x, y: [T, M] float64 box centres.
      valid: [T, M] bool.
      reach2: [T, M] squared distance beyond which a box cannot intersect a beam; -inf where the box is invalid, so
        that the range test drops invalid boxes too.
      axes: [T, 2, M, 2] float64 the axes.
      axes_over_half: [T, 2, M, 2] the axes divided by the box's half extent along them.
      centre: [T, 2, M] the box centre's coordinate along each axis (u_i . c_i, v_i . c_i).
    """

    x: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    reach2: np.ndarray
    axes: np.ndarray
    axes_over_half: np.ndarray
    centre: np.ndarray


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
        self.beams = beams

    def frames(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, valid: np.ndarray, half: np.ndarray) -> LidarFrames:
        """Tabulate boxes with poses `x, y, yaw, valid [T, M]` and half extents `half [M, 2]`."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        yaw = np.where(valid, yaw, 0.0)  # invalid frames may hold anything, NaN included
        c, s = np.cos(yaw), np.sin(yaw)
        axes = np.stack([np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)], axis=1).astype(np.float64)
        reach = self.max_range + np.hypot(half[:, 0], half[:, 1])
        return LidarFrames(
            x=np.ascontiguousarray(x), y=np.ascontiguousarray(y), valid=np.ascontiguousarray(valid),
            reach2=np.where(valid, reach * reach, -np.inf), axes=axes,
            axes_over_half=axes / half.T[None, :, :, None], centre=np.stack([c * x + s * y, c * y - s * x], axis=1),
        )  # fmt: skip

    def scan_frame(self, frames: LidarFrames, f: int, x: float, y: float, yaw: float) -> np.ndarray:
        """[B] distances from an ego at (x, y, yaw) to the boxes of frame `f`."""
        dx = frames.x[f] - x
        dy = frames.y[f] - y
        dx *= dx
        dy *= dy
        dx += dy
        idx = (dx <= frames.reach2[f]).nonzero()[0]
        n = len(idx)
        if n == 0:
            return np.full(self.n_beams, self.max_range)
        # Rows u_0 .. u_n-1, v_0 .. v_n-1: along a box axis a (unit), where the box centre sits at c relative to the
        # ego and the box spans c +- h, beam j (unit d_j) is inside the slab for t in [c / (a.d_j) -+ h / |a.d_j|].
        # Both terms are reciprocals of rows of one matrix product [a / c; a / h] @ D, so the [2n, B] work is a
        # few whole-array operations. (c += 1e-12 keeps an ego exactly on an axis line finite.)
        axes = frames.axes[f].take(idx, axis=1).reshape(2 * n, 2)
        centre = frames.centre[f].take(idx, axis=1).reshape(2 * n)
        centre -= np.dot(axes, np.array([x, y]))
        centre += 1e-12
        a = np.concatenate([axes / centre[:, None], frames.axes_over_half[f].take(idx, axis=1).reshape(2 * n, 2)])
        c, s = math.cos(yaw), math.sin(yaw)
        inv = np.dot(a, np.dot(np.array([[c, -s], [s, c]]), self.beams))
        np.reciprocal(inv, out=inv)
        mid = inv[: 2 * n]
        spread = inv[2 * n :]
        np.abs(spread, out=spread)
        t_near = mid - spread
        mid += spread  # now t_far
        enter = np.maximum(t_near[:n], t_near[n:])
        np.maximum(enter, 0.0, out=enter)
        np.putmask(enter, np.minimum(mid[:n], mid[n:]) < enter, np.inf)
        out = np.minimum.reduce(enter, axis=0)
        np.minimum(out, self.max_range, out=out)
        return out

    def scan(
        self, x: float, y: float, yaw: float, bx: np.ndarray, by: np.ndarray, byaw: np.ndarray, half: np.ndarray
    ) -> np.ndarray:
        """[B] distances from an ego at (x, y, yaw) to boxes with centres `bx, by [N]`, headings `byaw [N]` and
        half extents `half [N, 2]` (length / 2, width / 2)."""
        one = self.frames(np.asarray(bx)[None], np.asarray(by)[None], np.asarray(byaw)[None],
                          np.ones((1, len(bx)), bool), np.asarray(half, np.float64))  # fmt: skip
        return self.scan_frame(one, 0, x, y, yaw)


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
        # -d / |d|^2: negated here, so that the closest point's parameter needs no negation per call (exact).
        self._ndx_l = -self._dx / np.where(len2 > 0, len2, 1.0)
        self._ndy_l = -self._dy / np.where(len2 > 0, len2, 1.0)

    def distances(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(left, right) distances in [0, max_range] (m)."""
        cap = self.max_range
        if len(self._ax) == 0:
            return cap, cap
        wx = self._ax - x  # ego -> segment start
        wy = self._ay - y
        t = wx * self._ndx_l
        t += wy * self._ndy_l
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
