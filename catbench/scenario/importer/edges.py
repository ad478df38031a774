"""Road edges and lane widths from lane outlines, for sources that have neither (ScenarioNet's nuScenes converter
writes each lane as a centreline plus a `polygon`, no `ROAD_EDGE_*` features and no `width`).

The road is the union of the lanes' areas: each lane's polygon, or its centreline buffered by its half-width where
it has none. The union, its boundary and the simplification are shapely's (GEOS): a hand-written polygon clipper
would have to get overlapping, touching and self-intersecting lane outlines right, which GEOS does. Then:

1. a morphological closing by `CLOSE_GAP` fills the slivers between lanes whose outlines almost touch (buffered
   centrelines of neighbour lanes are rarely flush), and holes smaller than `MIN_HOLE_AREA` are filled (gaps
   between turning lanes inside a junction are drivable; a traffic island larger than that stays an edge);
2. every ring is oriented with the road on its left, as WOMD draws its edges (`RoadMap.edge_segments`), simplified
   (Douglas-Peucker, `SIMPLIFY_TOLERANCE`) and given points `EDGE_SPACING` apart, WOMD's resolution;
3. where a lane ends with nothing after it (the end of the map, not a curb), the ring's stretch across the lane's
   end is cut out (`open_caps`), so that, as on WOMD, edges are open where the mapped road ends.

Lane widths: the distance from each centreline point to the polygon's outline along the left and the right normal.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry.polygon import orient

DEFAULT_HALF_WIDTH = 1.75
"""Half-width (m) of a lane with neither a polygon nor a width: a 3.5 m lane."""
CLOSE_GAP = 0.3
"""Radius (m) of the closing that joins lane areas less than twice this apart."""
MIN_HOLE_AREA = 20.0
"""Holes in the road smaller than this (m^2) are filled."""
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
"""Only edge segments at least this far (rad) from the lane's direction are part of a cap (not its sides)."""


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


def widths_from_polygon(line: np.ndarray, polygon: np.ndarray, max_half_width: float) -> np.ndarray:
    """[K, 2] half-widths (left, right) of a lane at its centreline points [K, 2]: how far the normal ray from the
    point runs inside the polygon; NaN where the point is outside it or the ray does not leave it within
    `max_half_width`."""
    out = np.full((len(line), 2), np.nan)
    area = polygon_area(polygon)
    if area is None:
        return out
    shapely.prepare(area)
    normal = _normals(line)
    for side, sign in enumerate((1.0, -1.0)):
        rays = shapely.linestrings(np.stack([line, line + sign * max_half_width * normal], axis=1))
        parts, ray = shapely.get_parts(shapely.intersection(rays, area), return_index=True)
        if len(parts) == 0:
            continue
        touching = shapely.distance(parts, shapely.points(line[ray])) <= 1e-6 * max(1.0, float(np.abs(line).max()))
        length = np.where(touching, shapely.length(parts), 0.0)
        best = np.zeros(len(line))
        np.maximum.at(best, ray, length)
        ok = (best > 0) & (best < max_half_width - 1e-6)
        out[ok, side] = best[ok]
    return out


def _oriented_rings(area: shapely.Geometry) -> list[np.ndarray]:
    """The closed rings [M + 1, 2] of the road's area, road on their left, simplified, points `EDGE_SPACING` apart."""
    road = area.buffer(CLOSE_GAP, quad_segs=4).buffer(-CLOSE_GAP, quad_segs=4)
    rings = []
    for poly in shapely.get_parts(road):
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            continue
        holes = [h for h in poly.interiors if shapely.Polygon(h).area >= MIN_HOLE_AREA]
        poly = shapely.simplify(shapely.Polygon(poly.exterior, holes), SIMPLIFY_TOLERANCE, preserve_topology=True)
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
    seg /= np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-12)[:, None]
    reach = CAP_DEPTH + CAP_MARGIN + float(caps[:, 4].max())
    near = cKDTree(caps[:, :2]).query_ball_point(mid, reach)
    s = np.repeat(np.arange(len(mid)), [len(g) for g in near])
    c = np.concatenate([np.asarray(g, np.int64) for g in near])
    u = caps[c, 2:4]
    rel = mid[s] - caps[c, :2]
    lon = (rel * u).sum(1)
    lat = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]
    across = np.abs((seg[s] * u).sum(1)) <= np.cos(CAP_ANGLE)
    hit = across & (np.abs(lon) <= CAP_DEPTH) & (np.abs(lat) <= caps[c, 4] + CAP_MARGIN)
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


def road_edges(areas: list[shapely.Geometry], caps: np.ndarray) -> list[np.ndarray]:
    """Edge polylines [K, 2] (road on their left) around the union of the lane `areas`, open at the lane ends
    `caps` [C, 5] (x, y, unit direction out of the lane, half-width) that lead nowhere."""
    if not areas:
        return []
    pieces = [p for ring in _oriented_rings(shapely.union_all(areas)) for p in open_caps(ring, caps)]
    return [p for p in pieces if np.hypot(*np.diff(p, axis=0).T).sum() >= MIN_EDGE_LENGTH]
