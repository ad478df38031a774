"""Where the video's camera stands each frame: pure geometry over the ego's and the opponent's boxes.

- `FollowCamera` ("topdown", the default): orthographic, straight down, turned so that the ego's logged travel
  runs left to right; each frame it frames the ego and the opponent with `margin` metres around both, but never
  zooms out so far that the ego (or a vehicle opponent) is shorter than `min_car_px`. When both cannot fit at
  that zoom, the ego stays in the frame and the opponent gets an arrow at the frame's edge. It zooms out at
  once and in slowly, and its centre follows smoothly, so the picture does not jitter.
- `ChaseCamera` ("chase"): behind and above the ego, looking at a point just ahead of it, turned away from the
  ego's heading only as far as needed for the opponent to be in the picture: an opponent coming from behind
  turns it round until it looks back over the ego at the opponent. Where a step back is cheaper than a turn
  (`CHASE_ZOOM_COST`), or no turn will do, it steps back instead.
- `OverviewCamera` ("overview"): the fixed view of the whole episode (`catbench.sim.frames.frame_view`).

The views are checked by hand-worked geometry in `tests/render/test_camera.py`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from catbench.scenario.types import Scenario
from catbench.sim.frames import FOVY, CameraPose, TopDownView

CHASE_LOOKAHEAD = 6.0
"""Metres ahead of the ego (along the camera's azimuth) that the chase camera looks at."""
CHASE_LOOKAT_Z = 0.5
CHASE_STEP = 3.0
"""Degrees between the chase camera's candidate turns."""
CHASE_RETURN = 4.0
"""Degrees per frame the chase camera turns back towards the ego's heading when the opponent allows it."""
CHASE_ZOOMS = (1.0, 1.3, 1.7, 2.2, 2.9, 3.8, 5.0, 6.5)
"""Multiples of the chase distance the camera may step back to."""
CHASE_ZOOM_COST = 30.0
"""Degrees of turn that one step back in `CHASE_ZOOMS` is worth."""
IN_VIEW_MARGIN = 0.04
"""Fraction of the image's width / height kept free at its edges for a point to count as in view."""
MIN_MARGIN = 0.06
"""Fraction of the top-down extent the margin may shrink to, before the opponent is let out of the frame."""
FOLLOW_SMOOTHING = 0.35
FOLLOW_ZOOM_IN = 0.04
"""The top-down camera moves this fraction of the way to its target centre per frame, and zooms in by at most
this fraction of its extent per frame (it zooms out at once)."""


@dataclass(frozen=True)
class Box:
    """A box on the ground: centre (m), heading (rad), length and width (m), height (m)."""

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float = 1.5

    def corners(self) -> np.ndarray:
        """[4, 2] corners of the footprint."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hl, hw = 0.5 * self.length, 0.5 * self.width
        local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
        return np.array([self.x, self.y]) + local @ np.array([[c, s], [-s, c]])

    def corners3(self) -> np.ndarray:
        """[8, 3] corners of the box, bottom then top."""
        xy = self.corners()
        return np.concatenate([np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, self.height)]])


@dataclass(frozen=True)
class Shot:
    """One frame's camera: its pose, whether the opponent is wholly in the picture, the shortest car length in
    pixels (top-down views; None for the chase camera), where an arrow to an opponent out of the picture points
    (pixels, or None), and a note for the caption ("looking back")."""

    pose: CameraPose
    opponent_in_view: bool
    car_px: float | None
    pointer: tuple[float, float] | None = None
    note: str = ""


def travel_azimuth(scenario: Scenario) -> float:
    """The top-down azimuth (degrees) that puts the ego's logged travel left to right (its heading at the first
    valid frame when it barely moves)."""
    s, e = scenario, scenario.sdc
    frames = np.flatnonzero(s.valid[e])
    d = np.array([s.x[e, frames[-1]] - s.x[e, frames[0]], s.y[e, frames[-1]] - s.y[e, frames[0]]], np.float64)
    heading = math.atan2(d[1], d[0]) if np.hypot(*d) > 2.0 else float(s.yaw[e, frames[0]])
    return math.degrees(heading) + 90.0


def image_axes(azimuth: float) -> tuple[np.ndarray, np.ndarray]:
    """(right, up): the ground directions of a straight-down camera's image axes (MuJoCo: up is the azimuth)."""
    a = math.radians(azimuth)
    return np.array([math.sin(a), -math.cos(a)]), np.array([math.cos(a), math.sin(a)])


def topdown_pixels(view: TopDownView, viewport: tuple[int, int], points: np.ndarray) -> np.ndarray:
    """[P, 2] (column, row) pixels of ground points [P, 2] in a straight-down orthographic view."""
    w, h = viewport
    right, up = image_axes(view.azimuth)
    d = np.asarray(points, np.float64) - np.asarray(view.center)
    scale = h / view.extent
    return np.stack([0.5 * w + scale * (d @ right), 0.5 * h - scale * (d @ up)], axis=-1)


def max_extent(viewport_height: int, car_lengths: Sequence[float], min_car_px: float) -> float:
    """The widest vertical extent (m) at which every car in `car_lengths` (m) is `min_car_px` long or more."""
    return viewport_height * min(car_lengths) / min_car_px


def _uv(boxes: Sequence[Box], azimuth: float) -> np.ndarray:
    """[B, 2, 2]: per box, (min, max) of its corners along the image's (right, up) axes."""
    right, up = image_axes(azimuth)
    out = []
    for box in boxes:
        c = box.corners()
        u, v = c @ right, c @ up
        out.append([[u.min(), v.min()], [u.max(), v.max()]])
    return np.asarray(out)


def _place(uv: np.ndarray, extent: float, aspect: float, margin: float, want: np.ndarray) -> np.ndarray:
    """The centre (u, v) nearest `want` that keeps every box inside the frame with `margin`, else with the
    smallest margin (`MIN_MARGIN` of the extent); when even that is impossible at this extent, the one that
    keeps the first box (the ego) inside."""
    half = np.array([0.5 * extent * aspect, 0.5 * extent])
    least = min(margin, MIN_MARGIN * extent)
    for boxes, m in ((uv, margin), (uv, least), (uv[:1], least)):
        lo = boxes[:, 1].max(axis=0) + m - half
        hi = boxes[:, 0].min(axis=0) - m + half
        if np.all(lo <= hi + 1e-9):
            return np.clip(want, lo, np.maximum(lo, hi))
    return 0.5 * (uv[0, 0] + uv[0, 1])


def _world(uv: np.ndarray, azimuth: float) -> tuple[float, float]:
    right, up = image_axes(azimuth)
    xy = uv[0] * right + uv[1] * up
    return float(xy[0]), float(xy[1])


def fit_view(boxes: Sequence[Box], azimuth: float, viewport: tuple[int, int], margin: float,
             widest: float) -> TopDownView:  # fmt: skip
    """The top-down view that shows every box with `margin` (m) around, no wider than `widest` (m, vertical);
    at that limit the first box (the ego) stays in the frame, as near the boxes' middle as it allows."""
    w, h = viewport
    uv = _uv(boxes, azimuth)
    lo, hi = uv[:, 0].min(axis=0), uv[:, 1].max(axis=0)
    need = max(hi[1] - lo[1] + 2 * margin, (hi[0] - lo[0] + 2 * margin) * h / w)
    extent = min(need, widest)
    centre = _place(uv, extent, w / h, margin, 0.5 * (lo + hi))
    return TopDownView(_world(centre, azimuth), azimuth, float(extent))


def _shot_of(view: TopDownView, viewport: tuple[int, int], ego: Box, opponent: Box | None,
             car_lengths: Sequence[float]) -> Shot:  # fmt: skip
    """A top-down Shot: the opponent in view when all its corners are; otherwise an arrow towards it."""
    car_px = viewport[1] * min(car_lengths) / view.extent
    if opponent is None:
        return Shot(view.pose(), False, car_px)
    px = topdown_pixels(view, viewport, opponent.corners())
    w, h = viewport
    inside = bool(np.all((px[:, 0] >= 0) & (px[:, 0] <= w) & (px[:, 1] >= 0) & (px[:, 1] <= h)))
    pointer = None if inside else tuple(float(v) for v in px.mean(axis=0))
    return Shot(view.pose(), inside, car_px, pointer)


class FollowCamera:
    """The default top-down camera (see the module docstring); `shot` is called once per frame, in order."""

    def __init__(self, azimuth: float, viewport: tuple[int, int], margin: float, min_car_px: float):
        self.azimuth, self.viewport, self.margin, self.min_car_px = azimuth, viewport, margin, min_car_px
        self._last: TopDownView | None = None

    def shot(self, ego: Box, opponent: Box | None, opponent_is_car: bool = True) -> Shot:
        boxes = [ego] if opponent is None else [ego, opponent]
        lengths = [ego.length] + ([opponent.length] if opponent is not None and opponent_is_car else [])
        widest = max_extent(self.viewport[1], lengths, self.min_car_px)
        target = fit_view(boxes, self.azimuth, self.viewport, self.margin, widest)
        last = self._last
        if last is not None:
            extent = min(max(target.extent, last.extent * (1.0 - FOLLOW_ZOOM_IN)), widest)
            a = FOLLOW_SMOOTHING
            want = np.array(last.center) + a * (np.array(target.center) - np.array(last.center))
            right, up = image_axes(self.azimuth)
            w, h = self.viewport
            centre = _place(_uv(boxes, self.azimuth), extent, w / h, self.margin, np.array([want @ right, want @ up]))
            target = TopDownView(_world(centre, self.azimuth), self.azimuth, float(extent))
        self._last = target
        return _shot_of(target, self.viewport, ego, opponent, lengths)


class OverviewCamera:
    """A fixed top-down view (the whole episode), reporting where the opponent is as `FollowCamera` does."""

    def __init__(self, view: TopDownView, viewport: tuple[int, int]):
        self.view, self.viewport = view, viewport

    def shot(self, ego: Box, opponent: Box | None, opponent_is_car: bool = True) -> Shot:
        lengths = [ego.length] + ([opponent.length] if opponent is not None and opponent_is_car else [])
        return _shot_of(self.view, self.viewport, ego, opponent, lengths)


def _frames(lookat: np.ndarray, azimuth: np.ndarray, elevation: float, distance: np.ndarray):
    """(position, forward, up, right), each [C, 3], of MuJoCo's free camera at [C, 3] lookats, [C] azimuths
    (degrees) and [C] distances."""
    az, el = np.radians(azimuth), math.radians(elevation)
    ce, se = math.cos(el), math.sin(el)
    forward = np.stack([ce * np.cos(az), ce * np.sin(az), np.full_like(az, se)], axis=-1)
    up = np.stack([-se * np.cos(az), -se * np.sin(az), np.full_like(az, ce)], axis=-1)
    return lookat - distance[:, None] * forward, forward, up, np.cross(forward, up)


def _perspective(position, forward, up, right, viewport: tuple[int, int], points: np.ndarray):
    """([C, P, 2] pixels, [C, P] depths) of points [P, 3] through C cameras."""
    w, h = viewport
    d = np.asarray(points, np.float64)[None] - position[:, None]
    depth = np.einsum("cpk,ck->cp", d, forward)
    focal = 0.5 * h / math.tan(math.radians(0.5 * FOVY))
    safe = np.where(depth > 1e-6, depth, 1e-6)
    col = 0.5 * w + focal * np.einsum("cpk,ck->cp", d, right) / safe
    row = 0.5 * h - focal * np.einsum("cpk,ck->cp", d, up) / safe
    return np.stack([col, row], axis=-1), depth


def _visible(px: np.ndarray, depth: np.ndarray, viewport: tuple[int, int]) -> np.ndarray:
    """[C]: every point of a camera in front of it and inside the image, `IN_VIEW_MARGIN` from its edges."""
    w, h = viewport
    mw, mh = IN_VIEW_MARGIN * w, IN_VIEW_MARGIN * h
    ok = (depth > 0.5) & (px[..., 0] >= mw) & (px[..., 0] <= w - mw) & (px[..., 1] >= mh) & (px[..., 1] <= h - mh)
    return ok.all(axis=-1)


class ChaseCamera:
    """The chase camera (see the module docstring); `shot` is called once per frame, in order.

    Each frame it takes, of the (turn, distance) candidates that show the opponent, the cheapest: turning away
    from the last turn (eased back towards the ego's heading) costs its angle, each step back `CHASE_ZOOM_COST`.
    """

    def __init__(self, viewport: tuple[int, int], distance: float, elevation: float):
        self.viewport, self.distance, self.elevation = viewport, distance, elevation
        self.turn = 0.0
        """Degrees the camera is turned from the ego's heading (positive: anticlockwise)."""

    def _pose(self, ego: Box, turn: float, zoom: float) -> CameraPose:
        a = math.radians(math.degrees(ego.yaw) + turn)
        lookat = (ego.x + CHASE_LOOKAHEAD * math.cos(a), ego.y + CHASE_LOOKAHEAD * math.sin(a), CHASE_LOOKAT_Z)
        return CameraPose(lookat, math.degrees(ego.yaw) + turn, self.elevation, zoom * self.distance)

    def shot(self, ego: Box, opponent: Box | None, opponent_is_car: bool = True) -> Shot:
        preferred = self.turn - math.copysign(min(abs(self.turn), CHASE_RETURN), self.turn)
        if opponent is None:
            self.turn = preferred
            return Shot(self._pose(ego, preferred, 1.0), False, None)
        turns = np.arange(-180.0, 180.0, CHASE_STEP)
        turn, zoom = (a.ravel() for a in np.meshgrid(turns, np.arange(len(CHASE_ZOOMS)), indexing="ij"))
        cost = np.abs((turn - preferred + 180.0) % 360.0 - 180.0) + CHASE_ZOOM_COST * zoom
        order = np.argsort(cost, kind="stable")
        turn, distance = turn[order], np.asarray(CHASE_ZOOMS)[zoom[order]] * self.distance
        az = np.radians(math.degrees(ego.yaw) + turn)
        lookat = np.stack([ego.x + CHASE_LOOKAHEAD * np.cos(az), ego.y + CHASE_LOOKAHEAD * np.sin(az),
                           np.full_like(az, CHASE_LOOKAT_Z)], axis=-1)  # fmt: skip
        frames = _frames(lookat, math.degrees(ego.yaw) + turn, self.elevation, distance)
        seen = _visible(*_perspective(*frames, self.viewport, opponent.corners3()), self.viewport)
        if not seen.any():
            return Shot(self._pose(ego, self.turn, CHASE_ZOOMS[-1]), False, None)
        k = int(np.argmax(seen))
        self.turn = float(turn[k])
        note = "camera looking back" if abs(self.turn) > 90 else ""
        return Shot(self._pose(ego, self.turn, distance[k] / self.distance), True, None, None, note)
