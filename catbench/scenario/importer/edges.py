"""Road edges and lane widths from lane outlines, for sources that have neither (ScenarioNet's nuScenes converter
writes each lane as a centreline plus a `polygon`, no `ROAD_EDGE_*` features and no `width`).

The road is the union of the lanes' areas (each lane's polygon, or its centreline buffered by its half-width where
it has none), grown by `ROAD_MARGIN`. The union, its boundary and the simplification are shapely's (GEOS): a
hand-written polygon clipper would have to get overlapping, touching and self-intersecting lane outlines right,
which GEOS does. Then:

1. a morphological closing by `CLOSE_GAP` fills the slivers between lanes whose outlines almost touch (buffered
   centrelines of neighbour lanes are rarely flush), and holes smaller than `MIN_HOLE_AREA` or narrower than
   `MIN_HOLE_WIDTH` are filled (gaps between turning lanes inside a junction, or between two lanes' outlines, are
   drivable; a traffic island larger and wider than that stays an edge);
2. every ring is oriented with the road on its left, as WOMD draws its edges (`RoadMap.edge_segments`), simplified
   (Douglas-Peucker, `SIMPLIFY_TOLERANCE`) and given points `EDGE_SPACING` apart, WOMD's resolution;
3. where a lane ends with nothing after it and no lane beside it goes on (the end of the map, not a curb:
   `map_ends`), the ring's stretch across the lane's end is cut out (`open_caps`), so that, as on WOMD, edges are
   open where the mapped road ends; a stretch across only part of the lane's width (a step where the road widens)
   stays.

Lane widths: the distance from each centreline point to the polygon's outline along the left and the right normal.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry.polygon import orient

DEFAULT_HALF_WIDTH = 1.75
"""Half-width (m) of a lane with neither a polygon nor a width: a 3.5 m lane."""
ROAD_MARGIN = 0.5
"""The road reaches this far (m) beyond the lanes' outlines: a curb stands past the outermost lane line (a gutter),
and logged cars cut the inside of turns past a turning lane's outline. On a nuScenes-style view of the 98 WOMD test
scenes (docs/other_sources.md) the logged opponent's future box crosses a derived edge in 20 scenes with no margin,
10 with 0.5 m and 5 with 1 m (4 on WOMD's own edges); a wider margin also merges roads and islands that close."""
CLOSE_GAP = 0.3
"""Radius (m) of the closing that joins lane areas less than twice this apart."""
MIN_HOLE_AREA = 20.0
"""Holes in the road smaller than this (m^2) are filled ..."""
MIN_HOLE_WIDTH = 2.0
"""... and so are holes narrower than this (m) everywhere: slivers between lane outlines that do not quite meet."""
SIMPLIFY_TOLERANCE = 0.1
"""Douglas-Peucker tolerance (m) of the derived edges."""
EDGE_SPACING = 0.5
"""Largest distance (m) between consecutive points of a derived edge: WOMD's road edges have points every 0.5 m."""
MIN_EDGE_LENGTH = 1.0
"""Derived edge pieces shorter than this (m) are left out."""
CAP_DEPTH = 1.0
"""A lane end's cap is cut out within this distance (m) along the lane of its last (or first) point ..."""
CAP_MARGIN = 0.5
"""... and within the lane's half-width plus this margin (m) across it."""
CAP_ANGLE = np.radians(60.0)
"""Only edge segments at least this far (rad) from the lane's direction are part of a cap (not its sides) ..."""
CAP_MIN_FRACTION = 0.75
"""... and only where they span at least this fraction of the lane's width."""
CONTINUE_REACH = 4.0
"""A lane end is a map end unless another lane goes on within this distance (m) past it (`map_ends`)."""
_BLOCK = 32
"""Centreline points whose width rays are measured together."""


def polygon_area(coords: np.ndarray) -> shapely.Geometry | None:
    """A lane outline [K, 2] as a valid (multi)polygon, or None when it encloses no area."""
    if len(coords) < 3:
        return None
    geom = shapely.make_valid(shapely.Polygon(coords))
    parts = [p for p in shapely.get_parts(geom) if isinstance(p, shapely.Polygon) and p.area > 0]
    return shapely.union_all(parts) if parts else None


def lane_area(line: np.ndarray, polygon: np.ndarray | None, half_width: float) -> shapely.Geometry | None:
    """A lane's area: its polygon, else its centreline [K, 2] buffered by `half_width` (flat ends)."""
    area = polygon_area(polygon) if polygon is not None else None
    if area is not None:
        return area
    if len(line) < 2 or not np.any(np.diff(line, axis=0)):
        return None
    return shapely.LineString(line).buffer(half_width, cap_style="flat")


def _normals(line: np.ndarray) -> np.ndarray:
    """[K, 2] unit left normals of a centreline (direction from the neighbouring points)."""
    tangent = np.gradient(line, axis=0) if len(line) > 1 else np.array([[1.0, 0.0]])
    norm = np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    tangent = np.where(norm > 0, tangent / np.where(norm > 0, norm, 1.0), [1.0, 0.0])
    return np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def _first_hits(origin: np.ndarray, direction: np.ndarray, a: np.ndarray, b: np.ndarray, reach: float) -> np.ndarray:
    """[K] distance along each ray (origin [K, 2], unit direction [K, 2]) to the first outline segment a -> b
    [E, 2] it meets beyond its origin within `reach` (inf where none). Rays go in blocks of consecutive points,
    each against the segments near it, so that a long lane costs no [K, E] matrix."""
    out = np.full(len(origin), np.inf)
    lo_ab, hi_ab = np.minimum(a, b), np.maximum(a, b)
    for k in range(0, len(origin), _BLOCK):
        o, d = origin[k : k + _BLOCK], direction[k : k + _BLOCK]
        near = np.all((lo_ab <= o.max(0) + reach) & (hi_ab >= o.min(0) - reach), axis=1)
        sa, e = a[near], (b - a)[near]
        denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # [k, E']
        w = sa[None] - o[:, None]
        safe = np.where(np.abs(denom) > 1e-12, denom, 1.0)
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / safe
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / safe
        hit = (np.abs(denom) > 1e-12) & (u >= -1e-9) & (u <= 1.0 + 1e-9) & (t > 1e-6)
        out[k : k + _BLOCK] = np.where(hit, t, np.inf).min(axis=1, initial=np.inf)
    return out


def widths_from_polygon(line: np.ndarray, polygon: np.ndarray, max_half_width: float) -> np.ndarray:
    """[K, 2] half-widths (left, right) of a lane at its centreline points [K, 2]: how far the normal ray from the
    point runs before it meets the polygon's outline; NaN where the point lies outside the polygon or the ray
    runs farther than `max_half_width`. At a centreline end on the outline, the ray runs along the end's edge to
    its corner, which is that end's half-width."""
    out = np.full((len(line), 2), np.nan)
    area = polygon_area(polygon)
    if area is None:
        return out
    rings = [shapely.get_coordinates(r) for p in shapely.get_parts(area) for r in (p.exterior, *p.interiors)]
    a = np.concatenate([r[:-1] for r in rings])
    b = np.concatenate([r[1:] for r in rings])
    inside = shapely.intersects_xy(area, line[:, 0], line[:, 1])
    normal = _normals(line)
    for side, sign in enumerate((1.0, -1.0)):
        t = _first_hits(line, sign * normal, a, b, max_half_width)
        ok = inside & (t <= max_half_width)
        out[ok, side] = t[ok]
    return out


def _sliver(hole: shapely.Polygon) -> bool:
    """Whether a hole in the road is too small or too narrow to be a traffic island (see `MIN_HOLE_AREA`)."""
    return hole.area < MIN_HOLE_AREA or hole.buffer(-0.5 * MIN_HOLE_WIDTH, quad_segs=2).is_empty


def _oriented_rings(area: shapely.Geometry) -> list[np.ndarray]:
    """The closed rings [M + 1, 2] of the road (the lanes' `area` grown by `ROAD_MARGIN`, closed by `CLOSE_GAP`),
    road on their left, simplified, points `EDGE_SPACING` apart."""
    road = area.buffer(CLOSE_GAP + ROAD_MARGIN, quad_segs=4).buffer(-CLOSE_GAP, quad_segs=4)
    rings = []
    for poly in shapely.get_parts(road):
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            continue
        holes = [h for h in map(shapely.Polygon, poly.interiors) if not _sliver(h)]
        poly = shapely.Polygon(poly.exterior, [h.exterior for h in holes])
        poly = shapely.simplify(poly, SIMPLIFY_TOLERANCE, preserve_topology=True)
        for part in shapely.get_parts(poly):
            if isinstance(part, shapely.Polygon) and not part.is_empty:
                part = orient(part, sign=1.0)  # exterior anticlockwise, holes clockwise: the road on the left
                for ring in (part.exterior, *part.interiors):
                    rings.append(shapely.get_coordinates(shapely.segmentize(ring, EDGE_SPACING)))
    return rings


def _cap_mask(ring: np.ndarray, caps: np.ndarray) -> np.ndarray:
    """[M] bool: the ring's segments that lie across one of the lane ends `caps` [C, 5] (x, y, ux, uy, half-width)."""
    a, b = ring[:-1], ring[1:]
    mid = 0.5 * (a + b)
    seg = b - a
    length = np.hypot(seg[:, 0], seg[:, 1])
    seg /= np.maximum(length, 1e-12)[:, None]
    reach = CAP_DEPTH + CAP_MARGIN + 2.0 * ROAD_MARGIN + float(caps[:, 4].max())
    near = cKDTree(caps[:, :2]).query_ball_point(mid, reach)
    s = np.repeat(np.arange(len(mid)), [len(g) for g in near])
    c = np.concatenate([np.asarray(g, np.int64) for g in near])
    u = caps[c, 2:4]
    rel = mid[s] - caps[c, :2]
    lon = (rel * u).sum(1) - ROAD_MARGIN  # the road reaches ROAD_MARGIN past the lane's end and sides
    lat = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]
    half = caps[c, 4] + ROAD_MARGIN
    across = np.abs((seg[s] * u).sum(1)) <= np.cos(CAP_ANGLE)
    hit = across & (np.abs(lon) <= CAP_DEPTH) & (np.abs(lat) <= half + CAP_MARGIN)
    # a cap runs across the whole lane: a shorter stretch across its end is a step in the road's side, kept
    across_length = np.bincount(c[hit], weights=length[s[hit]], minlength=len(caps))
    hit &= across_length[c] >= CAP_MIN_FRACTION * 2.0 * half
    mask = np.zeros(len(mid), bool)
    mask[s[hit]] = True
    return mask


def open_caps(ring: np.ndarray, caps: np.ndarray) -> list[np.ndarray]:
    """A closed ring [M + 1, 2] cut where it runs across a lane end (`_cap_mask`), as open polylines in order."""
    removed = _cap_mask(ring, caps) if len(caps) else np.zeros(len(ring) - 1, bool)
    if not removed.any():
        return [ring]
    m = len(removed)
    k = int(np.argmax(removed))
    order = (k + np.arange(m)) % m  # segments from the first removed one, so no kept run wraps round
    pieces, run = [], []
    for s in order:
        if removed[s]:
            if run:
                pieces.append(ring[[*run, run[-1] + 1]])
            run = []
        else:
            run.append(int(s))
    if run:
        pieces.append(ring[[*run, run[-1] + 1]])
    return pieces


def map_ends(caps: np.ndarray, lane_points: np.ndarray) -> np.ndarray:
    """The lane ends of `caps` [C, 5] where the mapped road ends: no lane centreline (points [P, 2], about 1 m
    apart) goes on past the end within `CONTINUE_REACH` metres ahead and one lane width to either side. A lane
    that begins or ends beside a lane that goes on (a lane added where the road widens) ends at a step in the
    road's side, which stays an edge."""
    if len(caps) == 0 or len(lane_points) == 0:
        return caps
    tree = cKDTree(lane_points)
    keep = np.ones(len(caps), bool)
    for k, (x, y, ux, uy, half) in enumerate(caps):
        ahead = np.array([x, y]) + (CAP_DEPTH + 0.5 * CONTINUE_REACH) * np.array([ux, uy])
        near = lane_points[tree.query_ball_point(ahead, 0.5 * CONTINUE_REACH + 2.0 * half + 1.0)]
        rel = near - [x, y]
        lon = rel @ [ux, uy]
        lat = np.abs(ux * rel[:, 1] - uy * rel[:, 0])
        keep[k] = not np.any((lon > CAP_DEPTH) & (lon <= CAP_DEPTH + CONTINUE_REACH) & (lat <= 2.0 * half + 1.0))
    return caps[keep]


def road_edges(areas: list[shapely.Geometry], caps: np.ndarray, lane_points: np.ndarray) -> list[np.ndarray]:
    """Edge polylines [K, 2] (road on their left) around the union of the lane `areas`, open at the lane ends
    `caps` [C, 5] (x, y, unit direction out of the lane, half-width) that lead nowhere and where no other lane
    goes on (`map_ends`; `lane_points` [P, 2] sample every lane's centreline)."""
    if not areas:
        return []
    caps = map_ends(caps, lane_points)
    pieces = [p for ring in _oriented_rings(shapely.union_all(areas)) for p in open_caps(ring, caps)]
    return [p for p in pieces if np.hypot(*np.diff(p, axis=0).T).sum() >= MIN_EDGE_LENGTH]
