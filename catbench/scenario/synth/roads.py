"""A synthetic map under construction (lanes and their links) and paths: lane sequences with one arc length."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from catbench.scenario.synth.shapes import _offset, _resample
from catbench.scenario.types import (
    MapFeatureType,
)

_LANE = MapFeatureType.LANE_SURFACE_STREET


@dataclass
class _Lane:
    points: np.ndarray
    half_width: float
    speed: float
    kind: MapFeatureType
    cruise: float
    connector: bool = False
    priority: int = 0
    signal: str = ""
    movement: str = ""
    entries: list[int] = field(default_factory=list)
    exits: list[int] = field(default_factory=list)
    lefts: list[int] = field(default_factory=list)
    rights: list[int] = field(default_factory=list)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass
class _Map:
    lanes: list[_Lane] = field(default_factory=list)
    lines: list[tuple[MapFeatureType, np.ndarray]] = field(default_factory=list)
    edges: list[np.ndarray] = field(default_factory=list)
    crosswalks: list[np.ndarray] = field(default_factory=list)
    walkways: list[np.ndarray] = field(default_factory=list)  # pedestrian paths across the crosswalks
    stop_signs: list[np.ndarray] = field(default_factory=list)
    signal_plan: dict[str, np.ndarray] = field(default_factory=dict)  # group -> [T] LaneState per frame
    pair_cache: dict[tuple, tuple[float, float, float, float] | None] = field(default_factory=dict)
    quiet: dict[int, float] = field(default_factory=dict)  # lane -> no traffic spawned this close to its end (m)

    def add_lane(self, points, half_width, speed, kind=_LANE, cruise=None, **kw) -> int:
        self.lanes.append(_Lane(points, half_width, speed, kind, speed if cruise is None else cruise, **kw))
        return len(self.lanes) - 1

    def connect(self, a: int, b: int) -> None:
        self.lanes[a].exits.append(b)
        self.lanes[b].entries.append(a)

    def neighbours(self, left: int, right: int) -> None:
        self.lanes[right].lefts.append(left)
        self.lanes[left].rights.append(right)

    def connector(self, a: int, b: int, pts: np.ndarray, **kw) -> int:
        """A junction lane from the end of lane a to the start of lane b (end points snapped onto theirs)."""
        pts = _resample(pts)
        pts[0], pts[-1] = self.lanes[a].points[-1], self.lanes[b].points[0]
        c = self.add_lane(pts, self.lanes[a].half_width, self.lanes[a].speed, self.lanes[a].kind, connector=True, **kw)
        self.connect(a, c)
        self.connect(c, b)
        return c


def _road(
    m: _Map,
    ref: np.ndarray,
    n_fwd: int,
    n_bwd: int,
    width: float,
    speed: float,
    kind: MapFeatureType = _LANE,
    cuts: tuple[float, ...] = (),
    edges: tuple[bool, bool] = (True, True),
) -> tuple[list[list[int]], list[list[int]]]:
    """Lanes, lines and edges of a road along a reference line (right-hand traffic).

    Forward lanes lie right of `ref` and drive along it, backward lanes lie left and drive against it; lane i = 0 is
    the one next to the centre. Lanes are cut into pieces at the arc lengths `cuts` (linked exit -> entry).
    Returns fwd[i][piece] and bwd[i][piece], pieces in driving order. `edges` = (left, right) road edges wanted.
    """
    ref = _resample(ref, 0.25)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref, axis=0), axis=1))])
    bounds = [0, *(int(np.searchsorted(s, c)) for c in cuts), len(ref) - 1]
    hw = 0.5 * width

    def lane_pieces(d: float, backward: bool) -> list[int]:
        line = _offset(ref, d)
        ids = []
        for p in range(len(bounds) - 1):
            piece = line[bounds[p] : bounds[p + 1] + 1]
            ids.append(m.add_lane(_resample(piece[::-1] if backward else piece), hw, speed, kind))
        ids = ids[::-1] if backward else ids
        for a, b in zip(ids[:-1], ids[1:], strict=True):
            m.connect(a, b)
        return ids

    fwd = [lane_pieces(-(i + 0.5) * width, False) for i in range(n_fwd)]
    bwd = [lane_pieces((i + 0.5) * width, True) for i in range(n_bwd)]
    for group in (fwd, bwd):
        for i in range(1, len(group)):
            for left, right in zip(group[i - 1], group[i], strict=True):
                m.neighbours(left, right)
    if n_fwd and n_bwd:
        m.lines.append((MapFeatureType.ROAD_LINE_SOLID_DOUBLE_YELLOW, _resample(ref)))
    for k in range(1, n_fwd):
        m.lines.append((MapFeatureType.ROAD_LINE_BROKEN_SINGLE_WHITE, _resample(_offset(ref, -k * width))))
    for k in range(1, n_bwd):
        m.lines.append((MapFeatureType.ROAD_LINE_BROKEN_SINGLE_WHITE, _resample(_offset(ref, k * width))))
    if edges[0]:
        m.edges.append(_resample(_offset(ref, n_bwd * width)))
    if edges[1]:
        m.edges.append(_resample(_offset(ref, -n_fwd * width)))
    return fwd, bwd


# ----------------------------------------------------------------------------------------------------------------
# Paths: lane sequences with one arc-length coordinate


@dataclass
class _Path:
    lanes: tuple[int, ...]
    starts: np.ndarray  # [len(lanes)] path coordinate where each lane begins
    points: np.ndarray  # [M, 2]
    s: np.ndarray  # [M]
    theta: np.ndarray  # [M] unwrapped tangent heading

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, self.length)
        return (
            np.interp(s, self.s, self.points[:, 0]),
            np.interp(s, self.s, self.points[:, 1]),
            np.interp(s, self.s, self.theta),
        )

    def s_near(self, point: np.ndarray) -> float:
        return float(self.s[np.argmin(np.linalg.norm(self.points - point, axis=1))])


def _polyline_path(points: np.ndarray, lanes: tuple[int, ...] = (), firsts: list[int] | None = None) -> _Path:
    """A path along `points`; `firsts` are the point indices where each of `lanes` begins."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    d = np.diff(points, axis=0)
    seg = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    theta = np.concatenate([[seg[0]], 0.5 * (seg[:-1] + seg[1:]), [seg[-1]]])
    return _Path(lanes, s[np.array(firsts or [], np.int64)], points, s, theta)


def _lane_path(m: _Map, lanes: list[int]) -> _Path:
    """The lanes' centrelines joined end to start (each lane's first point is the previous lane's last)."""
    parts, firsts, n = [], [], 0
    for k, lane in enumerate(lanes):
        firsts.append(n - 1 if k else 0)
        parts.append(m.lanes[lane].points[1:] if k else m.lanes[lane].points)
        n += len(parts[-1])
    return _polyline_path(np.concatenate(parts), tuple(lanes), firsts)


def _follow(m: _Map, lanes: list[int], rng: np.random.Generator, moves: tuple[str, ...] = ()) -> list[int]:
    """Extend a lane sequence along random exit links (only connector movements in `moves`, when given)."""
    lanes = list(lanes)
    while m.lanes[lanes[-1]].exits:
        exits = m.lanes[lanes[-1]].exits
        allowed = [e for e in exits if not moves or not m.lanes[e].connector or m.lanes[e].movement in moves]
        lanes.append(int(rng.choice(allowed or exits)))
    return lanes
