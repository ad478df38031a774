"""The ego's route and route completion.

The route is the logged SDC path over its valid frames 0..90, resampled by arc length and extended straight past
its end, so that an ego that drives on a little beyond the logged end still projects onto the route. Route
completion is the arc-length progress of the ego's projection on the route divided by the logged path's length,
clipped to [0, 1]; a path shorter than `SHORT_PATH` (a car that barely moves) is completed when the ego ends
within `SHORT_PATH_RADIUS` of its end. Arrival is completion >= `ARRIVAL_COMPLETION`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from catbench.scenario.types import Scenario, ScenarioError, wrap_angle

SHORT_PATH = 5.0
"""Logged paths shorter than this (m) are judged by the end position, not by progress."""

SHORT_PATH_RADIUS = 2.0
"""A short path is completed when the ego ends within this distance (m) of the path's end."""

ARRIVAL_COMPLETION = 0.95
"""Route completion at which the ego has arrived (the episode ends as a success)."""


@dataclass(frozen=True)
class RouteConfig:
    """How the logged path becomes a route.

    Attributes:
      spacing: arc-length spacing of the resampled route (m).
      extension: straight extension past the logged end (m).
      min_step: logged positions closer than this (m) to the previous kept one are dropped before measuring the
        path, so that the position jitter of a standing car does not add up to metres of fake path.
      window_back, window_ahead: with a hint, projection searches only this far behind / ahead of the hint (m),
        which keeps it on the right leg of a route that comes back close to itself; the ego moves at most
        `max_speed * dt` = 3.5 m between two projections.
    """

    spacing: float = 1.0
    extension: float = 50.0
    min_step: float = 0.2
    window_back: float = 5.0
    window_ahead: float = 10.0


class Projection(NamedTuple):
    """A point projected on the route: arc length `s` (m), signed `lateral` offset (m, positive to the left of the
    direction of travel) and the route's tangent `heading` (rad) there. A named tuple: the simulator makes one per
    decision step, and a frozen dataclass costs several times as much to build."""

    s: float
    lateral: float
    heading: float


@dataclass(frozen=True, eq=False)
class Route:
    """The resampled, extended route (K points).

    Attributes:
      points: [K, 2] float64 route points (recentred m), `spacing` apart along the route (the path's end point
        is one of them, so the segment before it may be shorter).
      s: [K] float64 arc length of each point (0 at the path start).
      path_length: length of the logged path (m); the route is `path_length + extension` long.
      end: [2] float64, the logged path's last point.
      config: the `RouteConfig` it was built with.
    """

    points: np.ndarray
    s: np.ndarray
    path_length: float
    end: np.ndarray
    config: RouteConfig

    def __post_init__(self) -> None:
        seg = np.diff(self.points, axis=0)
        length = np.linalg.norm(seg, axis=1)
        # Points as complex numbers: a projection is then ~8 array operations.
        object.__setattr__(self, "_start", self.points[:-1, 0] + 1j * self.points[:-1, 1])
        # The conjugate directions (each segment's frame), kept rather than conjugated per projection.
        object.__setattr__(self, "_dir_conj", ((seg[:, 0] + 1j * seg[:, 1]) / length).conjugate())
        object.__setattr__(self, "_len", length)
        object.__setattr__(self, "_heading", np.arctan2(seg[:, 1], seg[:, 0]).tolist())
        object.__setattr__(self, "_s_list", self.s.tolist())
        object.__setattr__(self, "_window", (self.config.spacing, self.config.window_back, self.config.window_ahead))
        object.__setattr__(self, "_x_list", self.points[:, 0].tolist())
        object.__setattr__(self, "_y_list", self.points[:, 1].tolist())

    @property
    def is_short(self) -> bool:
        return self.path_length < SHORT_PATH

    def project(self, x: float, y: float, s_hint: float | None = None) -> Projection:
        """Nearest point of the route to (x, y). With `s_hint`, the search covers only the configured window
        around it (so that a route passing near itself keeps the right leg); a point whose nearest window point
        is the window's own first or last point (it lies beyond the window) is projected on the whole route."""
        n = len(self._len)
        if s_hint is None:
            return self._project(x, y, 0, n)
        # Points are `spacing` apart up to the path's end, so the window's indices follow from s directly (one
        # segment of slack on either side covers the shorter segment at the end of the path).
        step, back, ahead = self._window
        lo = min(max(int((s_hint - back) / step) - 1, 0), n - 1)
        hi = min(max(int((s_hint + ahead) / step) + 2, lo + 1), n)
        proj = self._project(x, y, lo, hi)
        if (lo > 0 and proj.s <= self._s_list[lo]) or (hi < n and proj.s >= self._s_list[hi]):
            return self._project(x, y, 0, n)
        return proj

    def _project(self, x: float, y: float, lo: int, hi: int) -> Projection:
        local = (complex(x, y) - self._start[lo:hi]) * self._dir_conj[lo:hi]  # in each segment's frame
        t = np.minimum(np.maximum(local.real, 0.0), self._len[lo:hi])
        local.real -= t  # the offset from each segment's closest point (in place: no complex copy of t)
        i = int(np.abs(local).argmin())
        offset = local[i]
        return Projection(
            s=self._s_list[lo + i] + float(t[i]),
            lateral=math.copysign(math.hypot(offset.real, offset.imag), offset.imag),
            heading=self._heading[lo + i],
        )

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """[..., 2] route points at arc lengths `s` (clamped to the route)."""
        s = np.asarray(s, np.float64)
        return np.stack([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])], axis=-1)

    def point_at_scalar(self, s: float) -> tuple[float, float]:
        """The route point at arc length `s` (clamped), on plain floats (the per-step observation's form)."""
        s_list = self._s_list
        if s <= s_list[0]:
            return self._x_list[0], self._y_list[0]
        if s >= s_list[-1]:
            return self._x_list[-1], self._y_list[-1]
        i = bisect.bisect_right(s_list, s) - 1
        r = (s - s_list[i]) / (s_list[i + 1] - s_list[i])
        xs, ys = self._x_list, self._y_list
        return xs[i] + r * (xs[i + 1] - xs[i]), ys[i] + r * (ys[i + 1] - ys[i])

    def completion(self, s: float, x: float, y: float) -> float:
        """Route completion of an ego at (x, y) whose projection is at arc length `s`; see the module docstring."""
        if self.is_short:
            return 1.0 if math.hypot(x - self.end[0], y - self.end[1]) <= SHORT_PATH_RADIUS else 0.0
        return min(max(s / self.path_length, 0.0), 1.0)


def logged_path(scenario: Scenario) -> np.ndarray:
    """[V, 2] float64 positions of the SDC at its valid frames, in frame order."""
    valid = scenario.valid[scenario.sdc]
    return np.stack([scenario.x[scenario.sdc, valid], scenario.y[scenario.sdc, valid]], axis=1).astype(np.float64)


def logged_ego_poses(scenario: Scenario, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The SDC's logged (x, y, yaw, speed) at every substep, each `[(T - 1) * substeps + 1]` float64: linear
    between frames (yaw unwrapped, then wrapped), held before the first and after the last valid frame and
    interpolated across invalid ones, since the replayed ego cannot vanish."""
    sdc = scenario.sdc
    valid = np.flatnonzero(scenario.valid[sdc])
    frames = np.arange(scenario.n_frames)
    x = np.interp(frames, valid, scenario.x[sdc, valid])
    y = np.interp(frames, valid, scenario.y[sdc, valid])
    yaw = np.interp(frames, valid, np.unwrap(scenario.yaw[sdc, valid].astype(np.float64)))
    speed = np.interp(frames, valid, np.hypot(scenario.vx[sdc, valid], scenario.vy[sdc, valid]))
    k = np.arange((scenario.n_frames - 1) * substeps + 1) / substeps
    return (
        np.interp(k, frames, x),
        np.interp(k, frames, y),
        wrap_angle(np.interp(k, frames, yaw)),
        np.interp(k, frames, speed),
    )


def _decimate(points: np.ndarray, min_step: float) -> np.ndarray:
    """Keep a point only when it is at least `min_step` from the last kept one; the last point is always kept."""
    kept = [points[0]]
    for p in points[1:]:
        if math.hypot(p[0] - kept[-1][0], p[1] - kept[-1][1]) >= min_step:
            kept.append(p)
    if len(points) > 1 and not np.array_equal(kept[-1], points[-1]):
        kept.append(points[-1])
    return np.asarray(kept)


def build_route(scenario: Scenario, config: RouteConfig | None = None) -> Route:
    """The route of a scenario's SDC; see the module docstring."""
    config = config or RouteConfig()
    path = logged_path(scenario)
    if len(path) == 0:
        raise ScenarioError(f"{scenario.scenario_id}: sdc has no valid frame")
    path = _decimate(path, config.min_step)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    length = float(arc[-1])
    end = path[-1]
    # The extension follows the SDC's logged heading at its last valid frame: the chord of the last metres would
    # lag on a curve (by 3 degrees after 2 m of a 20 m radius), and a standing car's positions carry no heading.
    last = int(np.flatnonzero(scenario.valid[scenario.sdc])[-1])
    heading = float(scenario.yaw[scenario.sdc, last])
    grid = np.arange(0.0, length, config.spacing)
    body = np.stack([np.interp(grid, arc, path[:, 0]), np.interp(grid, arc, path[:, 1])], axis=1)
    ext_s = np.arange(config.spacing, config.extension + 0.5 * config.spacing, config.spacing)
    ext = end + ext_s[:, None] * np.array([math.cos(heading), math.sin(heading)])
    points = np.concatenate([body, end[None], ext])
    s = np.concatenate([grid, [length], length + ext_s])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])  # the last grid point may coincide with the end
    return Route(points=points[keep], s=s[keep], path_length=length, end=end.copy(), config=config)
