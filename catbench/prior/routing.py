"""Lane routing of the prior's modes: a mode that comes too close to a road edge is re-laid along the lane graph.

The decoder completes a trajectory from the frame-10 state towards its goal without seeing where the road goes, so
between the two it cuts corners and medians: on the WOMD test split, 97 % of the candidates whose box crossed a road
edge ended on the road. Routing keeps what the network predicted — where the mode ends and how far it has travelled
at every frame — and changes only the path in between:

1. the mode's path (frame-10 position, then its 80 positions) is checked against the road edges: a mode whose path
   comes within half its width plus `RoutingConfig.clearance_margin` of an edge sample is a routing candidate;
2. the lanes near the start (heading-aligned, within `match_distance`) and near the mode's end (aligned with its
   final direction of travel) are searched for the shortest route through the lanes' exit links (Dijkstra; a start
   or end lane next to the car's own is reached by a lane change of `lane_change_per_m` metres per metre of offset);
3. the routed path — frame-10 position, lane centrelines, the mode's own end point — is walked with the mode's own
   arc-length profile, scaled to the route's length (a route is refused when that scale leaves
   [`min_stretch`, `max_stretch`]);
4. the routed mode replaces the original only when its path stays clearer of the edges (fewer samples within the
   clearance); otherwise the network's mode is kept as it is.

Only vehicles are routed (pedestrians and cyclists do not follow lane centrelines), and bike lanes are not used.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from catbench.geometry import resample_segments
from catbench.prior.scene_cache import per_map
from catbench.scenario.types import MapFeatureType, RoadMap, wrap_angle

VEHICLE_LANE_TYPES = np.array(
    [MapFeatureType.LANE_FREEWAY, MapFeatureType.LANE_SURFACE_STREET, MapFeatureType.LANE_UNKNOWN], np.int16
)


@dataclass(frozen=True)
class RoutingConfig:
    """Thresholds of lane routing (see the module docstring).

    Attributes:
      clearance_margin: a path sample closer than half the car's width plus this margin (m) to a road edge counts
        against the path, so that the box, not just its centre, stays on the road.
      match_distance: lanes whose centreline passes within this distance (m) of a pose can start or end a route.
      match_angle: ... and whose direction is within this angle (rad) of the pose's heading at the start.
      end_match_distance: a routed mode ends at its own end point when the route passes this close (m) to it;
        otherwise at the reachable lane point nearest to it, if that lies within `snap_fraction` x the mode's
        travel (a mode whose goal no lane route reaches keeps its timing but ends where the lanes lead).
      lane_change_per_m: metres of travel per metre of lateral offset when joining or leaving a lane.
      min_lane_change: the shortest join (m).
      offset_cost: route cost (m) per metre of lateral offset at the start and the end, so that the car's own lane
        wins over a neighbour at the same length.
      min_stretch, max_stretch: bounds on route length / the mode's own path length.
      min_travel: modes that travel less than this (m) are never routed.
      sample_spacing: spacing (m) of the samples of paths and road edges in the clearance test.
    """

    clearance_margin: float = 0.3
    match_distance: float = 5.0
    match_angle: float = 0.6
    end_match_distance: float = 3.0
    snap_fraction: float = 0.25
    lane_change_per_m: float = 6.0
    min_lane_change: float = 4.0
    offset_cost: float = 3.0
    min_stretch: float = 0.7
    max_stretch: float = 1.5
    min_travel: float = 8.0
    sample_spacing: float = 0.5


@dataclass(frozen=True)
class LaneGraph:
    """A scene's vehicle lanes as one segment table plus their exit links (L lanes, S segments).

    Attributes:
      a, d: [S, 2] float64 segment starts and vectors (end - start).
      length: [S] segment lengths; arc: [S] arc length at each segment's start within its lane.
      owner: [S] the lane (0..L-1) of each segment; heading: [S] its direction (rad).
      lane_length: [L] lane lengths (m).
      polylines: L arrays [K, 2] float64; cum: L arrays [K], the arc length at each of their points.
      exits, neighbours: L arrays of lane indices (0..L-1), the lanes each lane leads to and its left and right
        neighbours.
    """

    a: np.ndarray
    d: np.ndarray
    length: np.ndarray
    arc: np.ndarray
    owner: np.ndarray
    heading: np.ndarray
    lane_length: np.ndarray
    polylines: tuple[np.ndarray, ...]
    cum: tuple[np.ndarray, ...]
    exits: tuple[np.ndarray, ...]
    neighbours: tuple[np.ndarray, ...]

    @classmethod
    def build(cls, road_map: RoadMap) -> LaneGraph:
        """The segment table of the map's vehicle lanes (of two points or more), in feature order."""
        features = road_map.features_of(VEHICLE_LANE_TYPES)
        start, end = road_map.feature_start[features], road_map.feature_start[features + 1]
        keep = end - start >= 2
        features, start, end = features[keep], start[keep], end[keep]
        if len(features) == 0:
            z2, z1 = np.zeros((0, 2)), np.zeros(0)
            return cls(z2, z2, z1, z1, np.zeros(0, np.int64), z1, z1, (), (), (), ())
        local = np.full(road_map.n_features, -1, np.int64)
        local[features] = np.arange(len(features))
        points = road_map.points.astype(np.float64)
        n_seg = end - start - 1
        owner = np.repeat(np.arange(len(features)), n_seg)
        first = np.repeat(start - (np.cumsum(n_seg) - n_seg), n_seg) + np.arange(int(n_seg.sum()))
        a, d = points[first], points[first + 1] - points[first]
        length = np.hypot(d[:, 0], d[:, 1])
        bounds = np.concatenate([[0], np.cumsum(n_seg)])
        cum = tuple(np.concatenate([[0.0], np.cumsum(length[bounds[j] : bounds[j + 1]])]) for j in range(len(n_seg)))
        return cls(
            a=a,
            d=d,
            length=length,
            arc=np.concatenate([c[:-1] for c in cum]),
            owner=owner,
            heading=np.arctan2(d[:, 1], d[:, 0]),
            lane_length=np.bincount(owner, weights=length, minlength=len(features)),
            polylines=tuple(points[s:e] for s, e in zip(start, end, strict=True)),
            cum=cum,
            exits=_links(road_map, "exit", features, local),
            neighbours=tuple(
                np.concatenate(pair)
                for pair in zip(*(_links(road_map, k, features, local) for k in ("left", "right")), strict=True)
            ),
        )

    @property
    def n_lanes(self) -> int:
        return len(self.polylines)

    def match(self, xy: np.ndarray, yaw: float, distance: float, angle: float) -> list[tuple[int, float, float]]:
        """(lane, arc length of the projection, lateral distance) of every lane that passes within `distance` of
        `xy` in a direction within `angle` of `yaw`; the nearest segment per lane."""
        if len(self.a) == 0:
            return []
        rel = np.asarray(xy, np.float64)[None] - self.a
        t = np.clip(np.einsum("ij,ij->i", rel, self.d) / np.maximum(self.length**2, 1e-12), 0.0, 1.0)
        dist = np.hypot(*(rel - t[:, None] * self.d).T)
        ok = (dist < distance) & (np.abs(wrap_angle(self.heading - yaw)) < angle)
        out: dict[int, tuple[int, float, float]] = {}
        for s in np.flatnonzero(ok)[np.argsort(dist[ok], kind="stable")]:
            lane = int(self.owner[s])
            if lane not in out:
                out[lane] = (lane, float(self.arc[s] + t[s] * self.length[s]), float(dist[s]))
        return list(out.values())

    def project(self, lane: int, xy: np.ndarray) -> tuple[float, float]:
        """(arc length, distance) of the point of a lane's centreline nearest to `xy`."""
        seg = slice(int(np.searchsorted(self.owner, lane)), int(np.searchsorted(self.owner, lane, side="right")))
        rel = np.asarray(xy, np.float64)[None] - self.a[seg]
        t = np.clip(np.einsum("ij,ij->i", rel, self.d[seg]) / np.maximum(self.length[seg] ** 2, 1e-12), 0.0, 1.0)
        dist = np.hypot(*(rel - t[:, None] * self.d[seg]).T)
        i = int(np.argmin(dist))
        return float(self.arc[seg][i] + t[i] * self.length[seg][i]), float(dist[i])

    def point_at(self, lane: int, s: float) -> np.ndarray:
        """The point at arc length `s` (clipped to the lane) of a lane's centreline."""
        line, cum = self.polylines[lane], self.cum[lane]
        return np.array([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])])

    def piece(self, lane: int, s0: float, s1: float) -> np.ndarray:
        """[K, 2] the centreline between arc lengths s0 < s1 (both end points included)."""
        line, cum = self.polylines[lane], self.cum[lane]
        inner = line[(cum > s0) & (cum < s1)]
        return np.concatenate([self.point_at(lane, s0)[None], inner, self.point_at(lane, s1)[None]])


def _links(road_map: RoadMap, kind: str, features: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per lane of `features`, the local indices of its `kind` links that are lanes of the graph, in link order."""
    start, index = getattr(road_map, f"{kind}_start"), local[getattr(road_map, f"{kind}_index")]
    out = []
    for f in features:
        linked = index[start[f] : start[f + 1]]
        out.append(linked[linked >= 0])
    return tuple(out)


def lane_change_length(offset: float, config: RoutingConfig) -> float:
    """Travel (m) over which a car joins a lane `offset` metres to the side."""
    return max(config.min_lane_change, config.lane_change_per_m * offset)


@dataclass(frozen=True)
class Routes:
    """Shortest routes from a vehicle's start over exit links and lane changes (L lanes).

    Attributes:
      base: [L] route cost (m) of arc 0 of each lane, so arc s of lane l costs `base[l] + s` (inf: unreachable).
      entry: [L] the arc where a route enters a lane it starts on or changes into (NaN: entered at its start).
      prev: [L] the lane a route comes from (-1 at a start).
      switch: [L] for a lane entered by a lane change, the arc of `prev` where the change begins (NaN otherwise).
    """

    base: np.ndarray
    entry: np.ndarray
    prev: np.ndarray
    switch: np.ndarray


def shortest_routes(
    graph: LaneGraph, starts: list[tuple[int, float, float]], config: RoutingConfig, max_cost: float
) -> Routes:
    """Dijkstra from the start matches over exit links and, halfway along each traversed lane, changes to its
    neighbours (joined over `lane_change_length` of the offset, plus `offset_cost` per metre of it)."""
    n = graph.n_lanes
    r = Routes(np.full(n, np.inf), np.full(n, np.nan), np.full(n, -1, np.int64), np.full(n, np.nan))
    heap: list[tuple[float, int]] = []

    def enter(lane: int, cost: float, s_entry: float, prev: int, switch: float) -> None:
        if not s_entry >= graph.lane_length[lane] and cost < r.base[lane]:  # NaN: entered at its start
            r.base[lane], r.entry[lane], r.prev[lane], r.switch[lane] = cost, s_entry, prev, switch
            heapq.heappush(heap, (cost, lane))

    for lane, s, offset in starts:
        join = lane_change_length(offset, config)
        enter(lane, join + config.offset_cost * offset - (s + join), s + join, -1, np.nan)
    done = np.zeros(n, bool)
    while heap:
        cost, lane = heapq.heappop(heap)
        if done[lane] or cost > r.base[lane]:
            continue
        done[lane] = True
        s0 = 0.0 if np.isnan(r.entry[lane]) else float(r.entry[lane])
        if cost + graph.lane_length[lane] > max_cost:
            continue
        for nxt in graph.exits[lane]:
            if not done[nxt]:
                enter(int(nxt), cost + graph.lane_length[lane], np.nan, lane, np.nan)
        if r.prev[lane] >= 0 and not np.isnan(r.switch[lane]):
            continue  # one lane change per lane: no zig-zag between neighbours
        s_sw = 0.5 * (s0 + graph.lane_length[lane])
        at = graph.point_at(lane, s_sw)
        for nb in graph.neighbours[lane]:
            if done[nb]:
                continue
            s_nb, offset = graph.project(int(nb), at)
            join = lane_change_length(offset, config)
            reached = cost + s_sw + join + config.offset_cost * offset
            enter(int(nb), reached - (s_nb + join), s_nb + join, lane, s_sw)
    return r


def route_ends(
    graph: LaneGraph, routes: Routes, ends: np.ndarray, travels: np.ndarray, config: RoutingConfig
) -> list[tuple[int, float, float] | None]:
    """Per mode k, (lane, arc, distance) of the reachable lane point nearest to its end `ends[k]` among those whose
    route cost lies within [`min_stretch`, `max_stretch`] x `travels[k]`; None when none lies within the snap
    distance (`snap_fraction` x travel, at least `end_match_distance`) of the end. All modes in one array pass."""
    base, entry = routes.base, routes.entry
    reach = np.isfinite(base[graph.owner])
    if not reach.any():
        return [None] * len(ends)
    a, d, length = graph.a[reach], graph.d[reach], graph.length[reach]
    owner, arc = graph.owner[reach], graph.arc[reach]
    s_min = np.nan_to_num(entry[owner], nan=0.0)  # a start lane begins at its entry point
    seg = np.maximum(length, 1e-12)
    lo = np.clip((s_min - arc) / seg, 0.0, 1.0)
    cost0 = base[owner] + arc
    travel = np.asarray(travels, np.float64)[:, None]
    # The window's ends as fractions along each segment, intersected with [lo, 1].
    t_lo = np.maximum(lo, (config.min_stretch * travel - cost0) / seg)
    t_hi = np.minimum(1.0, (config.max_stretch * travel - cost0) / seg)
    rel = np.asarray(ends, np.float64)[:, None, :] - a
    t = (rel[..., 0] * d[:, 0] + rel[..., 1] * d[:, 1]) / np.maximum(length**2, 1e-12)
    t = np.clip(t, t_lo, np.maximum(t_lo, t_hi))
    dist = np.hypot(rel[..., 0] - t * d[:, 0], rel[..., 1] - t * d[:, 1])
    dist = np.where(t_lo <= t_hi, dist, np.inf)
    out: list[tuple[int, float, float] | None] = []
    for k, i in enumerate(np.argmin(dist, axis=1)):
        snap = max(config.end_match_distance, config.snap_fraction * float(travel[k, 0]))
        far = dist[k, i] > snap
        out.append(None if far else (int(owner[i]), float(arc[i] + t[k, i] * length[i]), float(dist[k, i])))
    return out


def route_path(
    graph: LaneGraph, routes: Routes, origin: np.ndarray, end: np.ndarray, found: tuple[int, float, float],
    config: RoutingConfig,
) -> np.ndarray:  # fmt: skip
    """[K, 2] the routed path from `origin` along the lanes to the lane point `found` (`route_ends`) nearest the
    mode's end, then to the end itself when that is within `end_match_distance`."""
    lane, s_exit, gap = found
    chain = [lane]
    while routes.prev[chain[-1]] >= 0:
        chain.append(int(routes.prev[chain[-1]]))
    chain.reverse()
    parts = [np.asarray(origin, np.float64)[None]]
    for i, ln in enumerate(chain):
        s0 = 0.0 if np.isnan(routes.entry[ln]) else float(routes.entry[ln])
        if i == len(chain) - 1:
            s1 = s_exit
        else:
            sw = routes.switch[chain[i + 1]]
            s1 = float(graph.lane_length[ln]) if np.isnan(sw) else float(sw)
        parts.append(graph.piece(ln, s0, s1))
    if gap <= config.end_match_distance:
        parts.append(np.asarray(end, np.float64)[None])
    return np.concatenate(parts)


def walk(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """[T, 2] the points at arc lengths `s` [T] along a polyline [K, 2] (clipped to its ends)."""
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    keep = np.concatenate([[True], np.diff(cum) > 1e-9])
    path, cum = path[keep], cum[keep]
    return np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], -1)


def arc_profile(origin: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """[T] cumulative distance travelled at each position of xy [T, 2] from `origin`."""
    path = np.concatenate([np.asarray(origin, np.float64)[None], xy])
    return np.cumsum(np.hypot(*np.diff(path, axis=0).T))


class EdgeClearance:
    """Road edges sampled every `spacing` metres in a k-d tree: how many samples of a path come closer than a
    clearance to an edge (the count is a bound within `spacing` of the exact segment distance)."""

    def __init__(self, segments: np.ndarray, spacing: float):
        pts, _ = resample_segments(np.asarray(segments, np.float64).reshape(-1, 2, 2), spacing)
        self.spacing = spacing
        self._tree = cKDTree(pts, balanced_tree=False, compact_nodes=False) if len(pts) else None

    def violations(self, path: np.ndarray, clearance: float) -> int:
        """Samples of the polyline [K, 2] (every `spacing` m) closer than `clearance` to a road edge."""
        return int(self.counts([path], clearance)[0])

    def counts(self, paths: list[np.ndarray], clearance: float) -> np.ndarray:
        """[len(paths)] `violations` of each polyline, in one k-d tree query (samples are per segment, so the
        batch gives each path's own count)."""
        out = np.zeros(len(paths), np.int64)
        keep = [i for i, p in enumerate(paths) if len(p) >= 2]
        if self._tree is None or not keep:
            return out
        seg = np.concatenate([np.stack([paths[i][:-1], paths[i][1:]], axis=1) for i in keep])
        path_of = np.repeat(np.array(keep, np.int64), [len(paths[i]) - 1 for i in keep])
        pts, owner = resample_segments(seg, self.spacing)
        d, _ = self._tree.query(pts, k=1, distance_upper_bound=clearance)
        return np.bincount(path_of[owner], weights=np.isfinite(d), minlength=len(paths)).astype(np.int64)


def route_modes(
    graph: LaneGraph,
    edges: EdgeClearance,
    origin: np.ndarray,
    heading: float,
    trajectories: np.ndarray,
    width: float,
    config: RoutingConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """(trajectories [M, T, 2] with the edge-hugging modes re-laid along lanes, [M] bool routed) for modes
    [M, T, 2] (scene frame) of a vehicle `width` metres wide at `origin` facing `heading` at frame 10. Each mode
    is decided on its own; the modes share one route search and batched edge queries."""
    out = np.array(trajectories, np.float64, copy=True)
    routed = np.zeros(len(out), bool)
    starts = graph.match(origin, heading, config.match_distance, config.match_angle) if graph.n_lanes else []
    if not starts:
        return out, routed
    origin = np.asarray(origin, np.float64)
    clearance = 0.5 * width + config.clearance_margin
    profiles = [arc_profile(origin, xy) for xy in out]
    travel = np.array([p[-1] for p in profiles])
    moving = np.flatnonzero(travel >= config.min_travel)
    before = edges.counts([np.concatenate([origin[None], out[m]]) for m in moving], clearance)
    hugging = moving[before > 0]
    if len(hugging) == 0:
        return out, routed
    routes = shortest_routes(graph, starts, config, max_cost=config.max_stretch * float(travel.max()) + 50.0)
    tried, paths, stretches = [], [], []
    for m, found in zip(hugging, route_ends(graph, routes, out[hugging, -1], travel[hugging], config), strict=True):
        if found is None:
            continue
        path = route_path(graph, routes, origin, out[m, -1], found, config)
        stretch = float(np.sum(np.hypot(*np.diff(path, axis=0).T))) / travel[m]
        if config.min_stretch <= stretch <= config.max_stretch:
            tried.append(m)
            paths.append(path)
            stretches.append(stretch)
    after = edges.counts(paths, clearance)
    limit = dict(zip(moving.tolist(), before.tolist(), strict=True))
    for m, path, stretch, n in zip(tried, paths, stretches, after, strict=True):
        if n < limit[m]:
            out[m] = walk(path, profiles[m] * stretch)
            routed[m] = True
    return out, routed


def scene_lanes(road_map: RoadMap) -> tuple[LaneGraph, EdgeClearance]:
    """A map's lane graph and road-edge samples, built once per map object (`catbench.prior.scene_cache`)."""
    return per_map(
        road_map,
        "lanes",
        lambda: (LaneGraph.build(road_map), EdgeClearance(road_map.edge_segments(), RoutingConfig().sample_spacing)),
    )
