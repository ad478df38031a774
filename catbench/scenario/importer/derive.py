"""What the importer derives where a source's map lacks it, and the list of what it derived (never silent).

Only a map that has none of a kind is given one, so a map that has its own (every WOMD scene) is left as it is:
- `lane_width` / `width_from_lane_polygon`: a lane with no usable width but a `polygon` gets its half-widths
  measured across the polygon (`edges.widths_from_polygon`);
- `entry_lanes/exit_lanes` / `lane_graph_from_geometry`: where no lane has an entry or exit link, links between
  lanes whose ends meet (`lanegraph.exit_links`); bike lanes are linked among themselves only;
- `left_neighbor/right_neighbor` / `neighbours_from_geometry`: where no lane has a neighbour, parallel lanes about
  one lane width apart (`lanegraph.neighbours`);
- `road_edges` / `edges_from_lane_polygons` (or `edges_from_lane_centrelines` where no lane has a polygon): where
  the map has no road edge at all, ROAD_EDGE_BOUNDARY features around the union of the lanes (`edges.road_edges`),
  with ids `DERIVED_PREFIX` + "road_edge:<k>", appended after the source's features.
Each derivation is one `{"field", "action", "detail"}` row; the importer lists it for every scenario of the map.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from catbench.scenario.importer import edges, lanegraph
from catbench.scenario.types import MapFeatureType

DERIVED_PREFIX = "derived:"
"""Feature ids of features the importer derived (the source has no such feature) start with this."""


@dataclass
class MapParts:
    """A map's features in source coordinates before packing, one entry per feature (float64 [K, 2] points,
    [K, 2] half-widths, NaN where unknown), and its links as feature indices per kind of `RoadMap.LINKS`."""

    points: list[np.ndarray] = field(default_factory=list)
    width: list[np.ndarray] = field(default_factory=list)
    types: list[int] = field(default_factory=list)
    ids: list[str] = field(default_factory=list)
    limits: list[float] = field(default_factory=list)
    polygons: list[np.ndarray | None] = field(default_factory=list)
    links: dict[str, list[list[int]]] = field(default_factory=dict)

    def lanes(self, bike: bool | None = None) -> list[int]:
        """Indices of the lanes with at least two points (only bike lanes / only the others, when `bike` is set)."""
        out = []
        for i, t in enumerate(self.types):
            kind = MapFeatureType(t)
            is_bike = kind == MapFeatureType.LANE_BIKE_LANE
            if kind.is_lane and len(self.points[i]) >= 2 and (bike is None or bike == is_bike):
                out.append(i)
        return out

    def half_width(self, i: int, side: int | None = None) -> float:
        """A lane's typical half-width: the median of its known half-widths (on one side: 0 left, 1 right), else
        `edges.DEFAULT_HALF_WIDTH`."""
        width = self.width[i] if side is None else self.width[i][:, side]
        known = width[np.isfinite(width)]
        return float(np.median(known)) if len(known) else edges.DEFAULT_HALF_WIDTH


def _derive_widths(parts: MapParts, max_half_width: float) -> list[dict[str, str]]:
    """Half-widths across the polygon of every lane that has one but no width."""
    measured = []
    for i in parts.lanes():
        polygon = parts.polygons[i]
        if polygon is None or np.isfinite(parts.width[i]).any():
            continue
        width = edges.widths_from_polygon(parts.points[i], polygon, max_half_width)
        if np.isfinite(width).any():
            parts.width[i] = width
            measured.append(float(np.nanmedian(width)))
    if not measured:
        return []
    detail = (
        f"{len(measured)} of {len(parts.lanes())} lanes had no width: half-widths measured across their polygons "
        f"(median {np.median(measured):.2f} m)"
    )
    return [{"field": "lane_width", "action": "width_from_lane_polygon", "detail": detail}]


def _derive_exits(parts: MapParts) -> list[dict[str, str]]:
    """Entry and exit links where no lane has one (bike lanes linked among themselves)."""
    lanes = parts.lanes()
    if not lanes or any(parts.links[k][i] for k in ("entry", "exit") for i in lanes):
        return []
    n = 0
    for group in (parts.lanes(bike=False), parts.lanes(bike=True)):
        exits = lanegraph.exit_links([parts.points[i] for i in group])
        for kind, rows in (("exit", exits), ("entry", lanegraph.entry_links(exits))):
            for i, row in zip(group, rows, strict=True):
                parts.links[kind][i] = [group[j] for j in row]
        n += sum(len(r) for r in exits)
    detail = (
        f"{n} exit links between {len(lanes)} lanes: a lane's end within {lanegraph.LINK_DISTANCE:g} m of the "
        f"next one's start, turning less than {np.degrees(lanegraph.LINK_ANGLE):.0f} deg"
    )
    return [{"field": "entry_lanes/exit_lanes", "action": "lane_graph_from_geometry", "detail": detail}]


def _derive_neighbours(parts: MapParts) -> list[dict[str, str]]:
    """Left and right neighbours where no lane has one (bike lanes among themselves)."""
    lanes = parts.lanes()
    if not lanes or any(parts.links[k][i] for k in ("left", "right") for i in lanes):
        return []
    n = 0
    for group in (parts.lanes(bike=False), parts.lanes(bike=True)):
        half = np.array([[parts.half_width(i, 0), parts.half_width(i, 1)] for i in group]).reshape(-1, 2)
        left, right = lanegraph.neighbours([parts.points[i] for i in group], half)
        for kind, rows in (("left", left), ("right", right)):
            for i, row in zip(group, rows, strict=True):
                parts.links[kind][i] = [group[j] for j in row]
        n += sum(len(r) for r in left)
    low, high = lanegraph.NEIGHBOUR_SPACING
    detail = f"{n} left/right neighbour pairs between {len(lanes)} lanes: parallel, {low:g}-{high:g} lane widths apart"
    return [{"field": "left_neighbor/right_neighbor", "action": "neighbours_from_geometry", "detail": detail}]


def _dead_ends(parts: MapParts, lanes: list[int]) -> np.ndarray:
    """[C, 5] (x, y, direction out of the lane, half-width) of the lane ends no link continues."""
    caps = []
    for i in lanes:
        line, half = parts.points[i], parts.half_width(i)
        if not parts.links["exit"][i]:
            caps.append([*line[-1], *lanegraph.end_direction(line, True), half])
        if not parts.links["entry"][i]:
            caps.append([*line[0], *(-lanegraph.end_direction(line, False)), half])
    return np.array(caps, np.float64).reshape(-1, 5)


def _derive_edges(parts: MapParts) -> list[dict[str, str]]:
    """ROAD_EDGE_BOUNDARY features around the lanes where the map has no road edge (after the links: the lane ends
    that lead nowhere are where the edges open)."""
    lanes = parts.lanes()
    if not lanes or any(MapFeatureType(t).is_road_edge for t in parts.types):
        return []
    areas = [edges.lane_area(parts.points[i], parts.polygons[i], parts.half_width(i)) for i in lanes]
    n_polygons = sum(parts.polygons[i] is not None for i in lanes)
    samples = np.concatenate([lanegraph.samples(parts.points[i], 1.0)[0] for i in lanes])
    lines = edges.road_edges([a for a in areas if a is not None], _dead_ends(parts, lanes), samples)
    for k, line in enumerate(lines):
        parts.points.append(line)
        parts.width.append(np.full((len(line), 2), np.nan))
        parts.types.append(int(MapFeatureType.ROAD_EDGE_BOUNDARY))
        parts.ids.append(f"{DERIVED_PREFIX}road_edge:{k}")
        parts.limits.append(np.nan)
        parts.polygons.append(None)
        for rows in parts.links.values():
            rows.append([])
    action = "edges_from_lane_polygons" if n_polygons else "edges_from_lane_centrelines"
    detail = (
        f"{len(lines)} ROAD_EDGE_BOUNDARY edges ({sum(len(p) for p in lines)} points) around the union of "
        f"{n_polygons} lane polygons and {len(lanes) - n_polygons} centrelines buffered by their half-width"
    )
    return [{"field": "road_edges", "action": action, "detail": detail}]


def derive_missing(parts: MapParts, max_half_width: float) -> list[dict[str, str]]:
    """Fill in what the map lacks (see the module doc), in place; the derivations made, in order."""
    return [
        *_derive_widths(parts, max_half_width),
        *_derive_exits(parts),
        *_derive_neighbours(parts),
        *_derive_edges(parts),
    ]
