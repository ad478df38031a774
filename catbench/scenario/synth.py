"""Procedural synthetic scenario bank: five road layouts with IDM traffic, in the same datatypes as WOMD.

Why: every later stage (simulator, env, IDM and replay agents, traffic prior, adversary) must run and be tested on a
machine without the Waymo scenes, so the synthetic scenes imitate what those stages read from WOMD: lane centrelines
sampled every 0.5 m (as in the CAT scenes) with per-point half-widths, speed limits and entry / exit / neighbour
links, road lines, road edges that are open where roads join, crosswalks, stop signs and per-frame traffic-light
states; tracks at 10 Hz for 91 frames with masks that start late or end early, recentred on the SDC's frame-10
position after a random rigid motion of the whole scene (so offsets of 10^4 m and wrapped headings are exercised).

Layouts (`LAYOUTS`): a straight two-way road (2-3 lanes each way), a constant-radius curve (40-120 m), a signalised
4-way intersection (straight, left and right connector lanes; two-phase lights with permissive left turns), an
unsignalised T-junction (the stem yields; a stop sign), and a freeway on-ramp merge.

Traffic: every vehicle (and the occasional cyclist) follows a path of lanes (exit links through junctions) with an
IDM speed (desired speed = lane speed x U(0.7, 1.1), gap 2 m + 1.5 s headway, delta = 4) against its leader on the
path. Paths that share lanes see each other in one path coordinate (followers, merges), a vehicle slows for sharp
connector lanes ahead, stops at red lights, and yields at conflicting connector lanes (gap acceptance by priority,
and never into a connector another vehicle occupies). A logged box overlap is impossible by construction except in
rare dilemma cases; those vehicles are dropped and the traffic re-simulated, so logged traffic never overlaps.
Pedestrians walk on crosswalks (only where no vehicle comes near them) or on sidewalks outside the road edges.

The adversary is a vehicle other than the SDC whose path is designed to come near the SDC's (adjacent lane, crossing
or merging at the junction, the on-ramp); it is valid on all 91 frames, like the SDC, and comes within
`ADVERSARY_NEAR` metres of the SDC's logged positions (`adversary_rule = "objects_of_interest"`, as WOMD labels it).

Determinism: scene k of a bank draws only from `np.random.SeedSequence(seed).spawn(n)[k]`, so a bank is a pure
function of (n, seed) and its files are byte-identical across runs. Splits: a scene is in "test" when the first
8 bytes of sha256(scenario id), read as a fraction of 2^64, are below `test_fraction` (the rule the importer uses
for sources without their own split: stable, independent of n and of the order of scenes).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from catbench.constants import CURRENT_INDEX, DEFAULT_TEST_FRACTION, DT, N_FRAMES
from catbench.scenario.bank import write_bank
from catbench.scenario.types import (
    AgentType,
    LaneState,
    MapFeatureType,
    RoadMap,
    Scenario,
    ScenarioError,
    TrafficLights,
    wrap_angle,
)

__all__ = ["ADVERSARY_NEAR", "LAYOUTS", "build_synthetic_bank", "generate_scenario", "split_of", "synthetic_scenarios"]

LAYOUTS = ("straight", "curve", "intersection", "t_junction", "merge")
GENERATOR_VERSION = 1
SPACING = 0.5
"""Metres between map points (the CAT scenes' lane centrelines are sampled every 0.5 m)."""
ADVERSARY_NEAR = 4.0
"""The adversary's logged positions come within this distance (m) of the SDC's logged positions."""

# IDM (Treiber, Hennecke & Helbing 2000): jam gap (m), time headway (s), exponent, comfortable deceleration (m/s^2);
# each driver's desired speed is the lane's speed x U(0.7, 1.1).
IDM_GAP = 2.0
IDM_HEADWAY = 1.5
IDM_DELTA = 4
IDM_COMFORT_DECEL = 2.0
MAX_DECEL = 9.0
LATERAL_ACCEL = 2.5
"""Lateral acceleration (m/s^2) that sets the cruise speed on curved connector lanes: v = sqrt(a * radius)."""
ANTICIPATION_DECEL = 1.5
"""Deceleration (m/s^2) with which a driver slows ahead of a slower lane (a sharp turn) on its path."""
GAP_ACCEPTANCE = 3.5
"""Seconds: a vehicle yields at a connector while a higher-priority vehicle is due at a conflicting one sooner."""
GAP_HORIZON = 50.0
"""Metres: higher-priority vehicles farther than this from their stop line are not yielded to."""
DIVERGE_TAIL = 15.0
"""Metres a vehicle stays a follower's leader after their paths split (its tail is still near the split)."""
YELLOW_S, ALL_RED_S = 3.0, 1.0

_LANE = MapFeatureType.LANE_SURFACE_STREET
_FREEWAY = MapFeatureType.LANE_FREEWAY


# ----------------------------------------------------------------------------------------------------------------
# Polyline geometry (float64, local scene frame)


def _resample(points: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """Evenly spaced points along a polyline, keeping both end points exactly."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    points, seg = points[keep], seg[seg > 1e-9]
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(1, round(s[-1] / spacing)) + 1)
    out = np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)
    out[0], out[-1] = points[0], points[-1]
    return out


def _line(p0, p1, step: float = 0.25) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step)))
    return p0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (p1 - p0)


def _arc(center, radius: float, a0: float, a1: float, step: float = 0.1) -> np.ndarray:
    n = max(2, int(np.ceil(abs(a1 - a0) * radius / step)))
    a = np.linspace(a0, a1, n + 1)
    return np.asarray(center, float) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _bezier_turn(p0, h0, p3, h1, n: int = 200) -> tuple[np.ndarray, float]:
    """A cubic Bezier from pose (p0, h0) to (p3, h1) through the corner of the two tangent lines (a quarter circle
    when both legs are equal); returns the points and the mean leg length (~ the turn radius)."""
    p0, h0, p3, h1 = (np.asarray(v, float) for v in (p0, h0, p3, h1))
    a, b = np.linalg.solve(np.stack([h0, h1], axis=1), p3 - p0)
    kappa = 0.5523
    p1, p2 = p0 + kappa * a * h0, p3 - kappa * b * h1
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3
    return pts, 0.5 * (abs(a) + abs(b))


def _chain(*parts: np.ndarray) -> np.ndarray:
    out = [parts[0]]
    for part in parts[1:]:
        out.append(part[1:] if np.linalg.norm(part[0] - out[-1][-1]) < 1e-6 else part)
    return np.concatenate(out)


def _offset(points: np.ndarray, d: float) -> np.ndarray:
    """The polyline shifted by d to its left (negative d: to its right)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return points + d * np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.asarray(points, float) @ np.array([[c, s], [-s, c]])


def _turn_speed(radius: float, limit: float) -> float:
    return float(np.clip(np.sqrt(LATERAL_ACCEL * radius), 5.0, limit))


# ----------------------------------------------------------------------------------------------------------------
# Map under construction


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


# ----------------------------------------------------------------------------------------------------------------
# Layouts: each returns the map and the (lanes, s0) routes of the SDC and of the adversary


Route = tuple[list[int], float]


def _straight(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    m = _Map()
    n, w = int(rng.integers(2, 4)), rng.uniform(3.5, 3.75)
    length = rng.uniform(380.0, 460.0)
    cuts = np.sort(rng.uniform(0.2, 0.8, int(rng.integers(1, 3))) * length)
    cuts = tuple(cuts[:1]) if len(cuts) == 2 and cuts[1] - cuts[0] < 40.0 else tuple(cuts)  # no stub lanes
    fwd, _ = _road(m, _line((0.0, 0.0), (length, 0.0)), n, n, w, rng.uniform(13.0, 20.0), cuts=cuts)
    i = int(rng.integers(n))
    j = i + 1 if i == 0 or (i < n - 1 and rng.random() < 0.5) else i - 1
    s0 = rng.uniform(70.0, 120.0)
    return m, (fwd[i], s0), (fwd[j], s0 + rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 30.0))


def _curve(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    m = _Map()
    n, w = int(rng.integers(1, 3)), rng.uniform(3.5, 3.75)
    radius, sign = rng.uniform(40.0, 120.0), rng.choice([-1.0, 1.0])
    sweep = rng.uniform(np.radians(60), np.radians(120))
    l_in, l_out = rng.uniform(90.0, 140.0), rng.uniform(100.0, 150.0)
    a0 = -sign * np.pi / 2
    arc = _arc((l_in, sign * radius), radius, a0, a0 + sign * sweep)
    heading = np.array([np.cos(sign * sweep), np.sin(sign * sweep)])
    ref = _chain(_line((0.0, 0.0), (l_in, 0.0)), arc, _line(arc[-1], arc[-1] + l_out * heading))
    speed = float(np.clip(min(rng.uniform(13.0, 20.0), np.sqrt(3.0 * (radius - n * w))), 11.0, 20.0))
    fwd, bwd = _road(m, ref, n, n, w, speed, cuts=(l_in, l_in + radius * sweep))
    i = int(rng.integers(n))
    sdc = _lane_path(m, fwd[i])
    s0 = rng.uniform(50.0, 90.0)
    if n == 2:
        j = 1 - i
        return m, (fwd[i], s0), (fwd[j], s0 + rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 30.0))
    ahead = sdc.at(np.array(s0 + rng.uniform(40.0, 110.0)))
    adv = _lane_path(m, bwd[0])
    return m, (fwd[i], s0), (bwd[0], adv.s_near(np.array([ahead[0], ahead[1]])))


def _signal_plan(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Two phases: the SDC's group ("NS") is green over [t0, t1), then yellow, all red, and "EW" green."""
    t = np.arange(N_FRAMES) * DT
    t0 = -rng.uniform(1.0, 20.0) if rng.random() < 0.75 else rng.uniform(1.0, 3.5)
    t1 = max(t0, 0.0) + rng.uniform(8.0, 25.0)

    def states(green_from: float, green_to: float) -> np.ndarray:
        out = np.full(N_FRAMES, LaneState.STOP, np.int8)
        out[(t >= green_from) & (t < green_to)] = LaneState.GO
        out[(t >= green_to) & (t < green_to + YELLOW_S)] = LaneState.CAUTION
        return out

    ns = states(t0, t1)
    ew = states(t1 + YELLOW_S + ALL_RED_S, np.inf)
    ew_before = states(-np.inf, t0 - YELLOW_S - ALL_RED_S)
    before = t < t0
    ew[before] = ew_before[before]
    return {"NS": ns, "EW": ew}


def _intersection(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A 4-way signalised junction; arm k = 0, 1, 2, 3 points south, east, north, west (geometry built for arm 0
    and rotated by k * 90 degrees). The SDC approaches from the south."""
    m = _Map()
    n, w = int(rng.integers(1, 3)), rng.uniform(3.5, 3.75)
    r_c, cw = rng.uniform(5.0, 9.0), rng.uniform(3.0, 4.5)
    big_w = n * w
    h = big_w + r_c  # where the curb corners start
    d = h + 1.0 + cw  # stop lines, just before the crosswalks
    speed = rng.uniform(11.0, 16.0)
    arm_len = rng.uniform(100.0, 140.0, 4)
    arms = []
    for k in range(4):
        ref = _rotate(_line((0.0, -d), (0.0, -arm_len[k])), k * np.pi / 2)
        arms.append(_road(m, ref, n, n, w, speed, edges=(False, False)))  # (outbound, inbound)
    conn: dict[tuple[int, str, int], int] = {}
    r_right = r_c + 0.5 * w
    for k in range(4):
        rot, group = k * np.pi / 2, "NS" if k % 2 == 0 else "EW"
        for i in range(n):
            x = (i + 0.5) * w
            conn[k, "through", i] = m.connector(
                arms[k][1][i][-1],
                arms[(k + 2) % 4][0][i][0],
                _rotate(_line((x, -d), (x, d)), rot),
                priority=2,
                signal=group,
                movement="through",
            )
        x = big_w - 0.5 * w
        right = _chain(_line((x, -d), (x, -h)), _arc((h, -h), r_right, np.pi, np.pi / 2), _line((h, -x), (d, -x)))
        conn[k, "right", n - 1] = m.connector(
            arms[k][1][n - 1][-1],
            arms[(k + 1) % 4][0][n - 1][0],
            _rotate(right, rot),
            cruise=_turn_speed(r_right, speed),
            priority=2,
            signal=group,
            movement="right",
        )
        left, radius = _bezier_turn((0.5 * w, -d), (0.0, 1.0), (-d, 0.5 * w), (-1.0, 0.0))
        conn[k, "left", 0] = m.connector(
            arms[k][1][0][-1],
            arms[(k + 3) % 4][0][0][0],
            _rotate(left, rot),
            cruise=_turn_speed(radius, speed),
            priority=1,
            signal=group,
            movement="left",
        )
        corner = _chain(
            _line((big_w, -arm_len[k]), (big_w, -h)),
            _arc((h, -h), r_c, np.pi, np.pi / 2),
            _line((h, -big_w), (arm_len[(k + 1) % 4], -big_w)),
        )
        m.edges.append(_resample(_rotate(corner, rot)))
        y0, y1 = -(h + 0.5), -(h + 0.5 + cw)
        xs = big_w + 0.5
        m.crosswalks.append(_rotate(np.array([[-xs, y0], [xs, y0], [xs, y1], [-xs, y1]]), rot))
        m.walkways.append(_rotate(_line((-big_w - 3.0, 0.5 * (y0 + y1)), (big_w + 3.0, 0.5 * (y0 + y1))), rot))
    m.signal_plan = _signal_plan(rng)

    south_in, north_in = arms[0][1], arms[2][1]
    variant = rng.choice(["through", "left", "right"])
    sdc_lane = n - 1 if variant == "right" else 0
    sdc_lanes = [south_in[sdc_lane][0], conn[0, variant, sdc_lane]]
    sdc_lanes.append(m.lanes[sdc_lanes[-1]].exits[0])
    if variant == "left":  # the opposing through traffic; the SDC turns after it, in a gap of the oncoming flow
        adv_lanes = [north_in[0][0], conn[2, "through", 0]]
        m.quiet = {lane[0]: 120.0 for lane in north_in}
    else:  # the opposing left turn, across the SDC's path or into its exit road
        adv_lanes = [north_in[0][0], conn[2, "left", 0]]
    adv_lanes.append(m.lanes[adv_lanes[-1]].exits[0])
    sdc_s0 = m.lanes[sdc_lanes[0]].length - rng.uniform(15.0, 45.0)
    adv_s0 = m.lanes[adv_lanes[0]].length - rng.uniform(5.0, 30.0)
    return m, (sdc_lanes, sdc_s0), (adv_lanes, adv_s0)


def _t_junction(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A main road along x with a stem to the south; the stem yields (stop sign), left turns yield to through."""
    m = _Map()
    w = rng.uniform(3.5, 3.75)
    n_m, n_s = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    r_c, cw = rng.uniform(5.0, 9.0), rng.uniform(3.0, 4.5)
    w_m, w_s = n_m * w, n_s * w
    h_m, h_s = w_m + r_c, w_s + r_c
    d_x, d_y = h_s + 1.0 + cw, h_m + 1.0 + cw
    speed = rng.uniform(11.0, 16.0)
    l_w, l_e, l_s = rng.uniform(110.0, 150.0, 3)
    west = _road(m, _line((-d_x, 0.0), (-l_w, 0.0)), n_m, n_m, w, speed, edges=(False, False))
    east = _road(m, _line((d_x, 0.0), (l_e, 0.0)), n_m, n_m, w, speed, edges=(False, False))
    stem = _road(m, _line((0.0, -d_y), (0.0, -l_s)), n_s, n_s, w, speed, edges=(False, False))
    eb_in, eb_out, wb_in, wb_out = west[1], east[0], east[1], west[0]
    nb_in, sb_out = stem[1], stem[0]
    r_right = r_c + 0.5 * w
    through_eb = [
        m.connector(
            eb_in[i][-1],
            eb_out[i][0],
            _line(m.lanes[eb_in[i][-1]].points[-1], m.lanes[eb_out[i][0]].points[0]),
            priority=3,
            movement="through",
        )
        for i in range(n_m)
    ]
    through_wb = [
        m.connector(
            wb_in[i][-1],
            wb_out[i][0],
            _line(m.lanes[wb_in[i][-1]].points[-1], m.lanes[wb_out[i][0]].points[0]),
            priority=3,
            movement="through",
        )
        for i in range(n_m)
    ]
    y, x = -(w_m - 0.5 * w), -(w_s - 0.5 * w)
    eb_right_pts = _chain(
        _line((-d_x, y), (-h_s, y)), _arc((-h_s, -h_m), r_right, np.pi / 2, 0.0), _line((x, -h_m), (x, -d_y))
    )
    m.connector(
        eb_in[n_m - 1][-1],
        sb_out[n_s - 1][0],
        eb_right_pts,
        cruise=_turn_speed(r_right, speed),
        priority=3,
        movement="right",
    )
    pts, radius = _bezier_turn((d_x, 0.5 * w), (-1.0, 0.0), (-0.5 * w, -d_y), (0.0, -1.0))
    wb_left = m.connector(
        wb_in[0][-1], sb_out[0][0], pts, cruise=_turn_speed(radius, speed), priority=2, movement="left"
    )
    x, y = w_s - 0.5 * w, -(w_m - 0.5 * w)
    stem_right_pts = _chain(
        _line((x, -d_y), (x, -h_m)), _arc((h_s, -h_m), r_right, np.pi, np.pi / 2), _line((h_s, y), (d_x, y))
    )
    stem_right = m.connector(
        nb_in[n_s - 1][-1],
        eb_out[n_m - 1][0],
        stem_right_pts,
        cruise=_turn_speed(r_right, speed),
        priority=1,
        movement="right",
    )
    pts, radius = _bezier_turn((0.5 * w, -d_y), (0.0, 1.0), (-d_x, 0.5 * w), (-1.0, 0.0))
    stem_left = m.connector(
        nb_in[0][-1], wb_out[0][0], pts, cruise=_turn_speed(radius, speed), priority=0, movement="left"
    )

    m.edges.append(_resample(_line((-l_w, w_m), (l_e, w_m))))
    m.edges.append(
        _resample(
            _chain(
                _line((-l_w, -w_m), (-h_s, -w_m)),
                _arc((-h_s, -h_m), r_c, np.pi / 2, 0.0),
                _line((-w_s, -h_m), (-w_s, -l_s)),
            )
        )
    )
    m.edges.append(
        _resample(
            _chain(
                _line((w_s, -l_s), (w_s, -h_m)),
                _arc((h_s, -h_m), r_c, np.pi, np.pi / 2),
                _line((h_s, -w_m), (l_e, -w_m)),
            )
        )
    )
    y0, y1, xs = -(h_m + 0.5), -(h_m + 0.5 + cw), w_s + 0.5
    m.crosswalks.append(np.array([[-xs, y0], [xs, y0], [xs, y1], [-xs, y1]]))
    m.walkways.append(_line((-w_s - 3.0, 0.5 * (y0 + y1)), (w_s + 3.0, 0.5 * (y0 + y1))))
    for sign in (-1.0, 1.0):
        x0, x1, ys = sign * (h_s + 0.5), sign * (h_s + 0.5 + cw), w_m + 0.5
        m.crosswalks.append(np.array([[x0, -ys], [x0, ys], [x1, ys], [x1, -ys]]))
        m.walkways.append(_line((0.5 * (x0 + x1), -w_m - 3.0), (0.5 * (x0 + x1), w_m + 3.0)))
    m.stop_signs.append(np.array([w_s + 1.0, -d_y]))

    variant = int(rng.integers(5))
    if variant <= 2:  # SDC on the main road eastbound, through the junction
        i = n_m - 1 if variant == 1 else 0
        sdc = [eb_in[i][0], through_eb[i], eb_out[i][0]]
        sdc_s0 = m.lanes[eb_in[i][0]].length - rng.uniform(15.0, 50.0)
        if variant == 0:
            adv = [nb_in[0][0], stem_left, wb_out[0][0]]
        elif variant == 1:
            adv = [nb_in[n_s - 1][0], stem_right, eb_out[n_m - 1][0]]
        else:
            adv = [wb_in[0][0], wb_left, sb_out[0][0]]
        adv_s0 = m.lanes[adv[0]].length - rng.uniform(5.0, 25.0)
    else:  # SDC from the stem, turning into the main road; the adversary has the priority
        if variant == 3:
            sdc = [nb_in[0][0], stem_left, wb_out[0][0]]
            j = int(rng.integers(n_m))
            adv = (
                [wb_in[j][0], through_wb[j], wb_out[j][0]]
                if rng.random() < 0.5
                else [eb_in[0][0], through_eb[0], eb_out[0][0]]
            )
        else:
            sdc = [nb_in[n_s - 1][0], stem_right, eb_out[n_m - 1][0]]
            adv = [eb_in[n_m - 1][0], through_eb[n_m - 1], eb_out[n_m - 1][0]]
        sdc_s0 = m.lanes[sdc[0]].length - rng.uniform(5.0, 20.0)
        adv_s0 = m.lanes[adv[0]].length - rng.uniform(25.0, 60.0)
        m.quiet = {lane[0]: 120.0 for lane in (*eb_in, *wb_in)}  # it turns after the adversary, in a gap
    return m, (sdc, sdc_s0), (adv, adv_s0)


def _merge(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A one-way freeway carriageway (+x) with an on-ramp joining its rightmost lane at x_m."""
    m = _Map()
    n, w = int(rng.integers(2, 4)), rng.uniform(3.5, 3.75)
    length, x_m = rng.uniform(380.0, 440.0), rng.uniform(170.0, 210.0)
    speed, ramp_speed = rng.uniform(18.0, 20.0), rng.uniform(13.0, 16.0)
    fwd, _ = _road(m, _line((0.0, 0.0), (length, 0.0)), n, 0, w, speed, kind=_FREEWAY, cuts=(x_m,), edges=(True, False))
    main_up, merged = fwd[n - 1][0], fwd[n - 1][1]
    x_m = float(m.lanes[merged].points[0, 0])
    y_r = -(n - 0.5) * w
    radius, alpha = rng.uniform(250.0, 400.0), np.radians(rng.uniform(6.0, 10.0))
    u1, u_total = radius * np.tan(alpha), rng.uniform(130.0, 160.0)
    u = np.linspace(u_total, 0.0, int(u_total / 0.25) + 1)
    lateral = np.where(u <= u1, u**2 / (2 * radius), u1**2 / (2 * radius) + (u - u1) * u1 / radius)
    ramp_ref = np.stack([x_m - u, y_r - lateral], axis=1)
    ramp_pts = _resample(ramp_ref)
    ramp_pts[-1] = m.lanes[merged].points[0]
    ramp = m.add_lane(ramp_pts, 0.5 * w, ramp_speed, _FREEWAY)
    m.connect(ramp, merged)
    ramp_left, ramp_right = _offset(ramp_ref, 0.5 * w), _offset(ramp_ref, -0.5 * w)
    gore = int(np.argmax(ramp_left[:, 1] >= -n * w))  # where the ramp's left edge meets the carriageway's right edge
    gore_pt = np.array(
        [np.interp(-n * w, ramp_left[gore - 1 : gore + 1, 1], ramp_left[gore - 1 : gore + 1, 0]), -n * w]
    )
    m.edges.append(_resample(_line((0.0, -n * w), gore_pt)))
    m.edges.append(_resample(np.concatenate([ramp_left[:gore], gore_pt[None]])))
    m.edges.append(_resample(_chain(ramp_right, _line(ramp_right[-1], (length, -n * w)))))
    m.lines.append(
        (MapFeatureType.ROAD_LINE_SOLID_SINGLE_WHITE, _resample(np.concatenate([gore_pt[None], ramp_left[gore:]])))
    )

    d_sdc = rng.uniform(40.0, 100.0)
    d_adv = d_sdc + rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 25.0)
    main_route = [main_up, merged]
    ramp_route = [ramp, merged]
    if rng.random() < 0.5:
        sdc, adv = (main_route, m.lanes[main_up].length - d_sdc), (ramp_route, m.lanes[ramp].length - d_adv)
    else:
        sdc, adv = (ramp_route, m.lanes[ramp].length - d_sdc), (main_route, m.lanes[main_up].length - d_adv)
    return m, sdc, adv


_BUILDERS = {
    "straight": _straight,
    "curve": _curve,
    "intersection": _intersection,
    "t_junction": _t_junction,
    "merge": _merge,
}


# ----------------------------------------------------------------------------------------------------------------
# Traffic


@dataclass
class _Agent:
    kind: AgentType
    length: float
    width: float
    height: float
    path: _Path
    s0: float
    factor: float  # desired speed / lane cruise speed
    a_max: float
    v_frac: float  # initial speed as a fraction of the desired speed (capped by the gap ahead)
    static: bool = False
    protected: bool = False
    pose: tuple = ()  # (x, y, heading) at s0

    def __post_init__(self) -> None:
        self.pose = self.path.at(np.array(self.s0))


@dataclass(frozen=True)
class _Junction:
    """Connector lanes and their right-of-way: conflicts, priorities and signal states per frame."""

    lanes: np.ndarray  # [K] lane indices of the connectors
    conflict: np.ndarray  # [K, K] bool: the two connectors come close and do not share an entry lane
    zone_in: np.ndarray  # [K, K] arc length on connector b where it comes within reach of connector a
    zone_out: np.ndarray  # [K, K] arc length on connector b where it leaves that reach
    priority: np.ndarray  # [K]
    red: np.ndarray  # [K, T] bool
    yellow: np.ndarray  # [K, T] bool

    @staticmethod
    def of(m: _Map) -> _Junction:
        ids = np.array([k for k, lane in enumerate(m.lanes) if lane.connector], np.int64)
        n = len(ids)
        conflict = np.zeros((n, n), bool)
        zone_in, zone_out = np.zeros((n, n)), np.zeros((n, n))
        trees = [cKDTree(m.lanes[k].points) for k in ids]
        for a in range(n):
            for b in range(n):
                la, lb = m.lanes[ids[a]], m.lanes[ids[b]]
                if a == b or set(la.entries) & set(lb.entries):
                    continue
                near = np.isfinite(trees[a].query(lb.points, distance_upper_bound=3.2)[0])  # truck half-widths+
                if near.any():
                    s_b = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(lb.points, axis=0), axis=1))])
                    conflict[a, b] = True
                    zone_in[a, b], zone_out[a, b] = s_b[near].min(), s_b[near].max()
        state = np.array(
            [m.signal_plan.get(m.lanes[k].signal, np.full(N_FRAMES, LaneState.UNKNOWN, np.int8)) for k in ids]
        ).reshape(n, N_FRAMES)
        return _Junction(
            ids,
            conflict,
            zone_in,
            zone_out,
            np.array([m.lanes[k].priority for k in ids], np.int64),
            np.isin(state, [LaneState.STOP, LaneState.ARROW_STOP]),
            np.isin(state, [LaneState.CAUTION, LaneState.ARROW_CAUTION]),
        )


def _pair_map(m: _Map, pi: _Path, pj: _Path) -> tuple[float, float, float, float] | None:
    """How agent j on path pj appears in the path coordinate of pi: (offset, lo, hi, lo_proj) such that j sits at
    s_j + offset on pi while lo <= s_j <= hi and s_j + offset >= lo_proj, or None when the paths share no lane.

    The window starts one lane before the first shared lane on both paths (two paths that merge see each other
    there: a zipper) and ends DIVERGE_TAIL after the last shared lane (a leader that turned off is still near the
    split)."""
    key = (pi.lanes, pj.lanes)
    if key not in m.pair_cache:
        m.pair_cache[key] = _pair_map_uncached(m, pi, pj)
    return m.pair_cache[key]


def _pair_map_uncached(m: _Map, pi: _Path, pj: _Path) -> tuple[float, float, float, float] | None:
    pos = {lane: k for k, lane in enumerate(pi.lanes)}
    b0 = next((k for k, lane in enumerate(pj.lanes) if lane in pos), None)
    if b0 is None:
        return None
    a0, b1 = pos[pj.lanes[b0]], b0
    while (
        b1 + 1 < len(pj.lanes) and a0 + b1 + 1 - b0 < len(pi.lanes) and pi.lanes[a0 + b1 + 1 - b0] == pj.lanes[b1 + 1]
    ):
        b1 += 1
    lo = pj.starts[b0] - m.lanes[pj.lanes[b0 - 1]].length if b0 > 0 else -np.inf
    hi = pj.starts[b1] + m.lanes[pj.lanes[b1]].length + DIVERGE_TAIL if b1 < len(pj.lanes) - 1 else np.inf
    merging = a0 > 0 and b0 > 0
    lo_proj = pi.starts[a0] - m.lanes[pi.lanes[a0 - 1]].length if merging else -np.inf
    return float(pi.starts[a0] - pj.starts[b0]), float(lo), float(hi), float(lo_proj)


def _envelope(m: _Map, path: _Path, factor: float, n_grid: int) -> np.ndarray:
    """Desired speed on a 0.5 m grid of the path: the lane's cruise speed, lowered ahead of slower lanes so that a
    driver brakes at ANTICIPATION_DECEL into a sharp turn instead of at its entry."""
    grid = np.arange(n_grid) * 0.5
    cruise = factor * np.array([m.lanes[k].cruise for k in path.lanes])
    env = cruise[np.clip(np.searchsorted(path.starts, grid, side="right") - 1, 0, len(cruise) - 1)]
    for k in range(1, len(cruise)):
        ahead = path.starts[k] - grid
        env = np.where(
            ahead > 0, np.minimum(env, np.sqrt(cruise[k] ** 2 + 2 * ANTICIPATION_DECEL * np.maximum(ahead, 0.0))), env
        )
    return env


def _simulate(m: _Map, junction: _Junction, agents: list[_Agent]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IDM along each agent's path at 10 Hz; returns path coordinate s, speed v ([N, T]) and `alive` (the front of the
    vehicle has not yet left the end of its path)."""
    n, ar = len(agents), np.arange(len(agents))
    length = np.array([a.length for a in agents])
    plen = np.array([a.path.length for a in agents])
    a_max = np.array([a.a_max for a in agents])
    static = np.array([a.static for a in agents])
    n_grid = int(plen.max() / 0.5) + 2
    env = np.stack([_envelope(m, a.path, a.factor, n_grid) for a in agents])
    offset, lo, hi = np.zeros((n, n)), np.full((n, n), np.inf), np.full((n, n), -np.inf)
    lo_proj = np.full((n, n), -np.inf)
    for i, ai in enumerate(agents):
        for j, aj in enumerate(agents):
            rel = None if i == j else _pair_map(m, ai.path, aj.path)
            if rel is not None:
                offset[i, j], lo[i, j], hi[i, j], lo_proj[i, j] = rel
    half_sum = 0.5 * (length[:, None] + length[None, :])
    # the first connector on each path (one junction per map)
    index = {int(lane): k for k, lane in enumerate(junction.lanes)}
    ctrl = np.full(n, -1)
    ctrl_s = np.full(n, np.inf)
    for i, a in enumerate(agents):
        for p, lane in enumerate(a.path.lanes):
            if lane in index:
                ctrl[i], ctrl_s[i] = index[lane], a.path.starts[p]
                break
    has_ctrl, kk = ctrl >= 0, np.maximum(ctrl, 0)
    n_conn = len(junction.lanes)
    prio = junction.priority[kk] if n_conn else np.zeros(n, np.int64)
    if n_conn:  # [i, j]: j's connector conflicts with i's; the conflict zone in j's path coordinate
        conflict = junction.conflict[kk[:, None], kk[None, :]] & has_ctrl[:, None] & has_ctrl[None, :]
        zone_in = ctrl_s[None, :] + junction.zone_in[kk[:, None], kk[None, :]]
        zone_out = ctrl_s[None, :] + junction.zone_out[kk[:, None], kk[None, :]]
        outranks = prio[None, :] > prio[:, None]

    s = np.array([a.s0 for a in agents])
    v = np.zeros(n)

    def leaders(s: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sj = s[None, :]
        proj = sj + offset
        ahead = (sj >= lo) & (sj <= hi) & (proj >= lo_proj) & alive[None, :] & (proj > s[:, None])
        gap = np.where(ahead, proj - s[:, None] - half_sum, np.inf)
        lead = gap.argmin(axis=1)
        return lead, gap[ar, lead]

    # initial speed: a fraction of the desired speed, low enough to stop behind the leader / at a red light
    alive = s + 0.5 * length <= plen
    lead, gap = leaders(s, alive)
    v = np.array([a.v_frac for a in agents]) * env[ar, np.clip((s / 0.5).astype(int), 0, n_grid - 1)]
    v = np.minimum(v, np.sqrt(6.0 * np.maximum(np.nan_to_num(gap, posinf=1e6) - IDM_GAP, 0.0)))
    if n_conn:
        stop_gap = ctrl_s - (s + 0.5 * length)
        must_stop = (
            has_ctrl
            & (stop_gap > 0)
            & (
                junction.red[kk, 0]
                | junction.yellow[kk, 0]
                | (junction.conflict[kk] & (junction.priority[None] > prio[:, None])).any(axis=1)
            )
        )
        v = np.where(must_stop, np.minimum(v, np.sqrt(6.0 * np.maximum(stop_gap - IDM_GAP, 0.0))), v)
    v[static] = 0.0

    out_s, out_v = np.zeros((n, N_FRAMES)), np.zeros((n, N_FRAMES))
    for t in range(N_FRAMES):
        out_s[:, t], out_v[:, t] = s, v
        if t == N_FRAMES - 1:
            break
        alive = s + 0.5 * length <= plen
        lead, gap = leaders(s, alive)
        has_lead = np.isfinite(gap)
        v_lead = np.where(has_lead, v[lead], 0.0)
        if n_conn:
            front, rear = s + 0.5 * length, s - 0.5 * length
            before = has_ctrl & (front < ctrl_s)
            stop_gap = ctrl_s - front
            soft, hard = stop_gap >= v * v / 6.0, stop_gap >= v * v / 12.0
            will_stop = before & ((junction.red[kk, t] & hard) | (junction.yellow[kk, t] & soft))
            # i waits at its stop line for every j on a conflicting connector that has not yet cleared the
            # conflict zone and is either committed (past its own stop line) or outranks i and is due there soon
            committed = has_ctrl & (front >= ctrl_s) & alive
            approaching = before & ~will_stop & alive & (stop_gap < GAP_HORIZON)
            due = (zone_in - front[None, :]) < GAP_ACCEPTANCE * np.maximum(v, 3.0)[None, :]
            uncleared = rear[None, :] <= zone_out
            threat = conflict & uncleared & (committed[None, :] | (approaching[None, :] & outranks & due))
            stop = will_stop | (before & hard & threat.any(axis=1))
            stop_gap = np.where(stop, np.maximum(stop_gap, 0.0), np.inf)
            closer = stop_gap < gap
            gap, v_lead = np.where(closer, stop_gap, gap), np.where(closer, 0.0, v_lead)
        v0 = env[ar, np.clip((s / 0.5).astype(int), 0, n_grid - 1)]
        s_star = IDM_GAP + np.maximum(
            0.0, v * IDM_HEADWAY + v * (v - v_lead) / (2 * np.sqrt(a_max * IDM_COMFORT_DECEL))
        )
        interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
        acc = np.clip(a_max * (1 - (v / np.maximum(v0, 0.1)) ** IDM_DELTA - interaction), -MAX_DECEL, a_max)
        v_new = np.maximum(v + acc * DT, 0.0)
        s_new = s + 0.5 * (v + v_new) * DT
        s, v = np.where(static, s, s_new), np.where(static, 0.0, v_new)
    return out_s, out_v, out_s + 0.5 * length[:, None] <= plen[:, None]


def _sat_overlap(xa, ya, ta, la, wa, xb, yb, tb, lb, wb) -> np.ndarray:
    """Elementwise separating-axis test of oriented boxes (centre, heading, half length, half width)."""
    ca, sa, cb, sb = np.cos(ta), np.sin(ta), np.cos(tb), np.sin(tb)
    dx, dy = xb - xa, yb - ya
    separated = np.zeros(np.broadcast(xa, xb, ta, tb).shape, bool)
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        ra = la * np.abs(ux * ca + uy * sa) + wa * np.abs(-ux * sa + uy * ca)
        rb = lb * np.abs(ux * cb + uy * sb) + wb * np.abs(-ux * sb + uy * cb)
        separated |= np.abs(ux * dx + uy * dy) > ra + rb
    return ~separated


def _overlapping_pairs(x, y, yaw, half_l, half_w, alive) -> list[tuple[int, int]]:
    """Agent pairs whose boxes overlap on some frame where both are alive."""
    i, j = np.triu_indices(len(x), 1)
    radius = np.hypot(half_l, half_w)
    near = alive[i] & alive[j] & (np.hypot(x[j] - x[i], y[j] - y[i]) < (radius[i] + radius[j])[:, None])
    p, t = np.nonzero(near)
    hit = _sat_overlap(
        x[i[p], t], y[i[p], t], yaw[i[p], t], half_l[i[p]], half_w[i[p]],
        x[j[p], t], y[j[p], t], yaw[j[p], t], half_l[j[p]], half_w[j[p]],
    )  # fmt: skip
    return sorted({(int(i[q]), int(j[q])) for q in p[hit]})


def _car_size(rng: np.random.Generator, truck: bool = False) -> tuple[float, float, float]:
    if truck:
        return rng.uniform(7.0, 9.0), rng.uniform(2.4, 2.6), rng.uniform(3.0, 3.6)
    return (
        float(np.clip(rng.normal(4.5, 0.3), 3.9, 5.3)),
        float(np.clip(rng.normal(1.9, 0.08), 1.7, 2.1)),
        float(np.clip(rng.normal(1.6, 0.12), 1.4, 1.95)),
    )


def _vehicle(
    m: _Map, rng: np.random.Generator, lanes: list[int], s0: float, truck=False, protected=False, static=False
) -> _Agent:
    size = _car_size(rng, truck)
    path = _lane_path(m, lanes)
    return _Agent(
        AgentType.VEHICLE, *size, path, max(s0, 0.5 * size[0]), rng.uniform(0.7, 1.1), rng.uniform(1.2, 2.0),
        rng.uniform(0.7, 1.0) if protected else rng.uniform(0.4, 1.0), static=static, protected=protected,
    )  # fmt: skip


def _fits(m: _Map, new: _Agent, agents: list[_Agent]) -> bool:
    """A new agent keeps clear of the others at its spawn pose: boxes apart by a margin, and along shared lanes a
    gap of 3 m (20 m in front of the SDC and the adversary, so that they are not born stuck); and not on the
    quiet end of a lane (the oncoming flow an SDC waits to turn across gets a gap)."""
    first = new.path.lanes[0]
    if not new.protected and first in m.quiet and m.lanes[first].length - new.s0 < m.quiet[first]:
        return False
    x, y, th = new.pose
    for a in agents:
        xa, ya, tha = a.pose
        if _sat_overlap(x, y, th, 0.5 * new.length + 0.7, 0.5 * new.width + 0.3,
                        xa, ya, tha, 0.5 * a.length + 0.7, 0.5 * a.width + 0.3):  # fmt: skip
            return False
        for p, q in ((new, a), (a, new)):
            rel = _pair_map(m, p.path, q.path)
            if rel is not None and rel[1] <= q.s0 <= rel[2] and q.s0 + rel[0] >= rel[3]:
                ahead = q.s0 + rel[0] - p.s0  # q ahead of p along p's path when positive
                need = 0.5 * (p.length + q.length) + (20.0 if p.protected and not q.protected and ahead > 0 else 3.0)
                if abs(ahead) < need:
                    return False
    return True


def _spawn_traffic(m: _Map, rng: np.random.Generator, agents: list[_Agent], n_vehicles: int, layout: str) -> None:
    """Add parked cars, a cyclist and moving vehicles on random lanes, following random exits."""
    protected_lanes = {lane for a in agents for lane in a.path.lanes}
    starts = [k for k, lane in enumerate(m.lanes) if not lane.connector]
    weights = np.array([m.lanes[k].length for k in starts])
    weights /= weights.sum()
    if layout != "merge" and rng.random() < 0.3:  # a parked car near the far end of a road leaving the scene
        ends = [k for k in starts if not m.lanes[k].exits and k not in protected_lanes and m.lanes[k].length > 40]
        if ends:
            lane = int(rng.choice(ends))
            car = _vehicle(m, rng, [lane], m.lanes[lane].length - rng.uniform(5.0, 25.0), static=True)
            if _fits(m, car, agents):
                agents.append(car)
    if layout != "merge" and rng.random() < 0.3:  # a cyclist on an outer lane, going straight or right
        outer = [k for k in starts if not m.lanes[k].rights]
        for _ in range(5):
            lane = int(rng.choice(outer))
            path = _lane_path(m, _follow(m, [lane], rng, ("through", "right")))
            bike = _Agent(
                AgentType.CYCLIST, rng.uniform(1.7, 1.9), rng.uniform(0.6, 0.8), rng.uniform(1.6, 1.8), path,
                rng.uniform(1.0, m.lanes[lane].length), rng.uniform(4.0, 7.0) / m.lanes[lane].speed,
                rng.uniform(0.8, 1.2), rng.uniform(0.6, 1.0),
            )  # fmt: skip
            if _fits(m, bike, agents):
                agents.append(bike)
                break
    placed = 0
    for _ in range(10 * n_vehicles):
        if placed >= n_vehicles:
            break
        lane = int(starts[rng.choice(len(starts), p=weights)])
        truck = rng.random() < 0.1
        lanes = _follow(m, [lane], rng, ("through",) if truck else ())
        car = _vehicle(m, rng, lanes, rng.uniform(0.0, m.lanes[lane].length), truck=truck)
        if _fits(m, car, agents):
            agents.append(car)
            placed += 1


def _pedestrians(m: _Map, rng, n_peds: int, tracks: list[tuple], lanes_tree: cKDTree) -> list[tuple]:
    """Pedestrians on crosswalks (kept only where no other agent comes within 1.5 m of them) or on sidewalks just
    outside the road edges; returns (x, y, yaw, speed, valid, length, width, height) tuples."""
    out: list[tuple] = []
    t = np.arange(N_FRAMES) * DT
    for _ in range(n_peds):
        for _try in range(8):
            size = rng.uniform(0.45, 0.6)
            if m.walkways and rng.random() < 0.6:
                walk = m.walkways[int(rng.integers(len(m.walkways)))]
                walk = _offset(walk, rng.uniform(-0.8, 0.8))
                path = _polyline_path(_resample(walk[::-1] if rng.random() < 0.5 else walk, 0.2))
                speed, s0 = rng.uniform(1.1, 1.6), rng.uniform(-6.0, 0.5 * path.length)
            elif m.edges:
                edge = m.edges[int(rng.integers(len(m.edges)))]
                side = [_offset(edge, sign * rng.uniform(1.8, 3.5)) for sign in (-1.0, 1.0)]
                walk = max(side, key=lambda p: lanes_tree.query(p)[0].min())
                if lanes_tree.query(walk)[0].min() < 3.0:
                    continue
                path = _polyline_path(_resample(walk[::-1] if rng.random() < 0.5 else walk, 0.2))
                speed = 0.0 if rng.random() < 0.15 else rng.uniform(1.0, 1.6)
                s0 = rng.uniform(0.0, path.length)
            else:
                break
            s = s0 + speed * t
            valid = (s >= 0.0) & (s <= path.length)
            if valid.sum() < 10:
                continue
            x, y, yaw = path.at(s)
            clear = True
            for xo, yo, yawo, _, valid_o, lo, wo, _h in [*tracks, *out]:
                both = valid & valid_o
                if both.any() and _sat_overlap(
                    x[both], y[both], yaw[both], 0.5 * size + 1.5, 0.5 * size + 1.5,
                    xo[both], yo[both], yawo[both], 0.5 * lo, 0.5 * wo,
                ).any():  # fmt: skip
                    clear = False
                    break
            if clear:
                out.append((x, y, yaw, np.full(N_FRAMES, speed), valid, size, size, rng.uniform(1.5, 1.9)))
                break
    return out


# ----------------------------------------------------------------------------------------------------------------
# Scene assembly


def _road_map(m: _Map, transform) -> RoadMap:
    features: list[tuple[MapFeatureType, np.ndarray]] = [(lane.kind, lane.points) for lane in m.lanes]
    features += m.lines
    features += [(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in m.edges]
    features += [(MapFeatureType.CROSSWALK, c) for c in m.crosswalks]
    features += [(MapFeatureType.STOP_SIGN, p[None]) for p in m.stop_signs]
    counts = np.array([len(p) for _, p in features])
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    n_lanes = len(m.lanes)
    width = np.full((start[-1], 2), np.nan, np.float32)
    for k, lane in enumerate(m.lanes):
        width[start[k] : start[k + 1]] = lane.half_width
    speed = np.full(len(features), np.nan, np.float32)
    speed[:n_lanes] = [lane.speed for lane in m.lanes]

    def csr(attr: str) -> tuple[np.ndarray, np.ndarray]:
        rows = [getattr(lane, attr) for lane in m.lanes] + [[] for _ in range(len(features) - n_lanes)]
        return (
            np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64),
            np.array([k for r in rows for k in r], np.int64),
        )

    (es, ei), (xs, xi), (ls, li), (rs, ri) = csr("entries"), csr("exits"), csr("lefts"), csr("rights")
    return RoadMap(
        points=transform(np.concatenate([p for _, p in features])).astype(np.float32),
        feature_start=start,
        feature_type=np.array([int(k) for k, _ in features], np.int16),
        feature_id=np.array([str(100 + k) for k in range(len(features))]),
        lane_width=width,
        speed_limit=speed,
        entry_start=es,
        entry_index=ei,
        exit_start=xs,
        exit_index=xi,
        left_start=ls,
        left_index=li,
        right_start=rs,
        right_index=ri,
    )


def _attempt(layout: str, rng: np.random.Generator, scenario_id: str) -> Scenario | None:
    m, (sdc_lanes, sdc_s0), (adv_lanes, adv_s0) = _BUILDERS[layout](rng)
    junction = _Junction.of(m)
    sdc = _vehicle(m, rng, sdc_lanes, sdc_s0, protected=True)
    adv = _vehicle(m, rng, adv_lanes, adv_s0, protected=True)
    if not _fits(m, adv, [sdc]):
        return None
    agents = [sdc, adv]
    n_others = int(rng.integers(6, 21))
    n_peds = 0 if layout == "merge" else int(rng.integers(0, 4))
    _spawn_traffic(m, rng, agents, max(n_others - 1 - n_peds, 0), layout)

    for _ in range(12):  # drop the (rare) vehicles that end up overlapping another, then re-simulate
        s, v, alive = _simulate(m, junction, agents)
        poses = [a.path.at(s[i]) for i, a in enumerate(agents)]
        x, y, yaw = (np.stack([p[c] for p in poses]) for c in range(3))
        half_l = np.array([0.5 * a.length + 0.05 for a in agents])
        half_w = np.array([0.5 * a.width + 0.05 for a in agents])
        pairs = _overlapping_pairs(x, y, yaw, half_l, half_w, alive)
        if not pairs:
            break
        drop = set()
        for i, j in pairs:
            if agents[i].protected and agents[j].protected:
                return None
            drop.add(i if agents[j].protected else j)
        agents = [a for k, a in enumerate(agents) if k not in drop]
    else:
        return None
    if not alive[:2].all():  # the SDC and the adversary stay on their paths for all 91 frames
        return None

    # the designed adversary, else the vehicle valid throughout that comes closest to the SDC's logged path
    sdc_tree = cKDTree(np.stack([x[0], y[0]], axis=1))
    near = [
        sdc_tree.query(np.stack([x[i], y[i]], axis=1))[0].min() if i and a.kind == AgentType.VEHICLE else np.inf
        for i, a in enumerate(agents)
    ]
    if near[1] > ADVERSARY_NEAR:
        pick = int(np.argmin([d if alive[i].all() else np.inf for i, d in enumerate(near)]))
        if near[pick] > ADVERSARY_NEAR:
            return None
        order = np.arange(len(agents))
        order[[1, pick]] = [pick, 1]
        agents = [agents[k] for k in order]
        x, y, yaw, v, alive = x[order], y[order], yaw[order], v[order], alive[order]
    valid = alive.copy()
    for i in range(2, len(agents)):  # some tracks start late or end early, as WOMD tracks do
        if rng.random() < 0.15:
            valid[i, : int(rng.integers(1, 41))] = False
        if rng.random() < 0.15:
            valid[i, int(rng.integers(50, 90)) :] = False
    tracks = [
        (x[i], y[i], yaw[i], v[i], valid[i], a.length, a.width, a.height)
        for i, a in enumerate(agents)
        if valid[i].sum() >= 5 or i < 2
    ]
    types = [a.kind for i, a in enumerate(agents) if valid[i].sum() >= 5 or i < 2]
    lanes_tree = cKDTree(np.concatenate([lane.points for lane in m.lanes]))
    peds = _pedestrians(m, rng, n_peds, [(x[i], y[i], yaw[i], v[i], alive[i], a.length, a.width, 0.0)
                                         for i, a in enumerate(agents)], lanes_tree)  # fmt: skip
    tracks += peds
    types += [AgentType.PEDESTRIAN] * len(peds)
    if not 6 <= len(tracks) - 1 <= 20:
        return None
    return _assemble(layout, scenario_id, m, tracks, types, rng)


def _assemble(layout: str, scenario_id: str, m: _Map, tracks: list[tuple], types: list, rng) -> Scenario:
    """Shuffle the agents, move the whole scene rigidly (random heading, WOMD-sized offset), recentre on the SDC."""
    n = len(tracks)
    order = rng.permutation(n)  # order[k] = source agent of row k
    sdc, adv = int(np.flatnonzero(order == 0)[0]), int(np.flatnonzero(order == 1)[0])
    rotation = rng.uniform(-np.pi, np.pi)
    shift = np.zeros(2) if rng.random() < 0.2 else rng.uniform(-4e4, 4e4, 2)
    x, y, yaw, speed, valid = (np.stack([tracks[k][c] for k in order]) for c in range(5))
    world = _rotate(np.stack([x, y], axis=-1).reshape(-1, 2), rotation).reshape(n, N_FRAMES, 2) + shift
    offset = world[sdc, CURRENT_INDEX].astype(np.float64)

    def transform(points: np.ndarray) -> np.ndarray:
        return _rotate(points, rotation) + shift - offset

    local = world - offset
    heading = wrap_angle(yaw + rotation)
    zero = ~valid

    def arr(a: np.ndarray) -> np.ndarray:
        return np.where(zero, 0.0, a).astype(np.float32)

    lights = [(k, lane) for k, lane in enumerate(m.lanes) if lane.signal]
    road_map = _road_map(m, transform)
    traffic_lights = TrafficLights(
        lane=np.array([k for k, _ in lights], np.int64),
        stop_point=np.array([transform(lane.points[:1])[0] for _, lane in lights], np.float32).reshape(-1, 2),
        state=np.array([m.signal_plan[lane.signal] for _, lane in lights], np.int8).reshape(-1, N_FRAMES),
    )
    track_ids = rng.choice(np.arange(100, 10000), n, replace=False)
    return Scenario(
        scenario_id=scenario_id,
        source_scene_id=scenario_id,
        source=f"synthetic:{layout}",
        dt=DT,
        current_index=CURRENT_INDEX,
        offset=offset,
        x=arr(local[..., 0]),
        y=arr(local[..., 1]),
        yaw=arr(heading),
        vx=arr(speed * np.cos(heading)),
        vy=arr(speed * np.sin(heading)),
        valid=valid.astype(bool),
        length=np.array([tracks[k][5] for k in order], np.float32),
        width=np.array([tracks[k][6] for k in order], np.float32),
        height=np.array([tracks[k][7] for k in order], np.float32),
        agent_type=np.array([int(types[k]) for k in order], np.int8),
        track_id=np.array([str(t) for t in track_ids]),
        sdc=sdc,
        adversary=adv,
        adversary_rule="objects_of_interest",
        road_map=road_map,
        traffic_lights=traffic_lights,
    )


# ----------------------------------------------------------------------------------------------------------------
# Public API


def generate_scenario(layout: str, rng: np.random.Generator, scenario_id: str) -> Scenario:
    """One synthetic scene of the given layout, drawing all randomness from `rng`.

    Scenes that fail a check (an SDC or adversary that leaves its path or is hit, too few agents, an adversary that
    never comes near the SDC) are redrawn from the same generator, so the result is still a function of `rng`.
    """
    if layout not in _BUILDERS:
        raise ValueError(f"layout {layout!r} is not one of {LAYOUTS}")
    for _ in range(40):
        scenario = _attempt(layout, rng, scenario_id)
        if scenario is not None:
            return scenario.validate()
    raise ScenarioError(f"{scenario_id}: no valid {layout} scene in 40 attempts")


def split_of(scenario_id: str, test_fraction: float) -> str:
    """'test' when sha256(id) as a fraction of 2^64 is below `test_fraction`, else 'train'."""
    u = int.from_bytes(hashlib.sha256(scenario_id.encode()).digest()[:8], "big") / 2.0**64
    return "test" if u < test_fraction else "train"


def synthetic_scenarios(n: int, seed: int) -> Iterator[Scenario]:
    """Scene k has layout LAYOUTS[k % 5] and its own child of SeedSequence(seed)."""
    for k, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        layout = LAYOUTS[k % len(LAYOUTS)]
        yield generate_scenario(layout, np.random.default_rng(child), f"synth-{seed}-{k}-{layout}")


def build_synthetic_bank(out: str | Path, n: int, seed: int, test_fraction: float = DEFAULT_TEST_FRACTION) -> Path:
    """Write a bank of n synthetic scenes (every layout once n >= 5) at `out`, atomically; returns its path."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if not 0.0 <= test_fraction <= 1.0:
        raise ValueError(f"test_fraction must be in [0, 1], got {test_fraction}")
    items = (
        (scenario, split_of(scenario.scenario_id, test_fraction), f"synthetic:seed={seed}:{k}")
        for k, scenario in enumerate(synthetic_scenarios(n, seed))
    )
    extra = {"synthetic": {"n": n, "seed": seed, "test_fraction": test_fraction, "generator": GENERATOR_VERSION}}
    return write_bank(items, out, source=f"synthetic:seed={seed},n={n}", extra=extra)
