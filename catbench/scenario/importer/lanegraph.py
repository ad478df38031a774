"""A lane graph from geometry, for sources whose lanes carry no links (ScenarioNet's nuScenes converter writes no
`entry_lanes` / `exit_lanes`): the prior routes its modes through exit links and CAT's on-road rule needs routes,
so without links every mode and plan would be judged on a map with no roads to follow.

- Exit links: lane j follows lane i when j's first point lies within `LINK_DISTANCE` of i's last point and j starts
  within `LINK_ANGLE` of the direction i ends in (on WOMD, where the links are known, 99 % of linked lanes meet
  exactly and within 3 degrees). Entry links are the same links read backwards.
- Neighbours: lane j is a left (right) neighbour of lane i when, along at least `NEIGHBOUR_OVERLAP` metres of i
  (or half of a shorter lane), j runs within `NEIGHBOUR_ANGLE` of i's direction at a lateral offset to the left
  (right) of about one lane width: `NEIGHBOUR_SPACING` x (i's left (right) half-width + j's right (left) one), at
  most `NEIGHBOUR_MAX_OFFSET`. Left and right are kept consistent (j left of i makes i right of j).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

LINK_DISTANCE = 1.0
"""Largest gap (m) between a lane's last point and the first point of a lane it leads to."""
LINK_ANGLE = np.radians(30.0)
"""Largest turn (rad) between a lane's final direction and the starting direction of a lane it leads to."""
NEIGHBOUR_ANGLE = np.radians(20.0)
"""Largest angle (rad) between two neighbour lanes' directions at a sample."""
NEIGHBOUR_SPACING = (0.6, 1.5)
"""Lateral offset of a neighbour, as a fraction of the sum of the two lanes' half-widths (one lane width)."""
NEIGHBOUR_MAX_OFFSET = 6.0
"""... and never farther than this (m) centre to centre: no lane is wider."""
NEIGHBOUR_OVERLAP = 8.0
"""Length (m) over which two lanes must run side by side to be neighbours (half of a shorter lane suffices)."""
SAMPLE_SPACING = 2.0
"""Spacing (m) of the centreline samples compared for neighbours."""
DIRECTION_BASE = 0.5
"""A lane's end direction is taken over at least this distance (m) back from its end."""


def end_direction(line: np.ndarray, at_end: bool) -> np.ndarray:
    """Unit direction of travel at a lane's last (`at_end`) or first point, over at least `DIRECTION_BASE` metres."""
    pts = line[::-1] if at_end else line
    dist = np.hypot(*(pts - pts[0]).T)
    far = np.flatnonzero(dist >= DIRECTION_BASE)
    other = pts[far[0]] if len(far) else pts[-1]
    vec = (pts[0] - other) if at_end else (other - pts[0])
    norm = float(np.hypot(*vec))
    return vec / norm if norm > 0 else np.array([1.0, 0.0])


def exit_links(lines: list[np.ndarray]) -> list[list[int]]:
    """exits[i]: the lanes (indices into `lines`, centrelines [K, 2] with K >= 2) lane i leads to."""
    if not lines:
        return []
    ends = np.array([line[-1] for line in lines])
    starts = np.array([line[0] for line in lines])
    end_dir = np.array([end_direction(line, True) for line in lines])
    start_dir = np.array([end_direction(line, False) for line in lines])
    near = cKDTree(starts).query_ball_point(ends, LINK_DISTANCE)
    cos_max = np.cos(LINK_ANGLE)
    return [sorted(j for j in near[i] if j != i and end_dir[i] @ start_dir[j] >= cos_max) for i in range(len(lines))]


def entry_links(exits: list[list[int]]) -> list[list[int]]:
    """The exit links read backwards: entries[j] holds every i with j in exits[i]."""
    entries: list[list[int]] = [[] for _ in exits]
    for i, row in enumerate(exits):
        for j in row:
            entries[j].append(i)
    return entries


def samples(line: np.ndarray, spacing: float = SAMPLE_SPACING) -> tuple[np.ndarray, np.ndarray]:
    """Points no more than `spacing` apart along a centreline [K, 2], and the unit direction at each."""
    seg = np.diff(line, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    seg, line0 = seg[length > 0], line[:-1][length > 0]
    length = length[length > 0]
    if len(seg) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    counts = np.maximum(np.ceil(length / spacing).astype(np.int64), 1)
    owner = np.repeat(np.arange(len(seg)), counts)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)) / counts[owner]
    return line0[owner] + t[:, None] * seg[owner], seg[owner] / length[owner, None]


def neighbours(lines: list[np.ndarray], half_width: np.ndarray) -> tuple[list[list[int]], list[list[int]]]:
    """(left, right): each lane's neighbour lanes (indices into `lines`); `half_width` [L, 2] (left, right) per lane
    (m): a left neighbour's expected offset is the lane's left half-width plus the neighbour's right one."""
    n = len(lines)
    sampled = [samples(line) for line in lines]
    counts = np.array([len(p) for p, _ in sampled], np.int64)
    left: list[set[int]] = [set() for _ in range(n)]
    right: list[set[int]] = [set() for _ in range(n)]
    if counts.sum() == 0:
        return [[] for _ in range(n)], [[] for _ in range(n)]
    pts = np.concatenate([p for p, _ in sampled])
    dirs = np.concatenate([d for _, d in sampled])
    owner = np.repeat(np.arange(n), counts)
    pairs = cKDTree(pts).query_pairs(np.hypot(NEIGHBOUR_MAX_OFFSET, SAMPLE_SPACING), output_type="ndarray")
    a, b = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
    keep = (owner[a] != owner[b]) & ((dirs[a] * dirs[b]).sum(1) >= np.cos(NEIGHBOUR_ANGLE))
    a, b = a[keep], b[keep]
    rel = pts[b] - pts[a]
    lon = (rel * dirs[a]).sum(1)
    lat = dirs[a, 0] * rel[:, 1] - dirs[a, 1] * rel[:, 0]
    for side, sign, mine, theirs in ((left, 1.0, 0, 1), (right, -1.0, 1, 0)):
        spacing = half_width[owner[a], mine] + half_width[owner[b], theirs]
        offset = sign * lat
        hit = (np.abs(lon) <= 0.5 * SAMPLE_SPACING) & (offset >= NEIGHBOUR_SPACING[0] * spacing)
        hit &= offset <= np.minimum(NEIGHBOUR_SPACING[1] * spacing, NEIGHBOUR_MAX_OFFSET)
        pairs = np.unique(np.stack([a[hit], owner[b[hit]]], axis=1), axis=0)  # (sample of i, lane j)
        lanes, shared = np.unique(np.stack([owner[pairs[:, 0]], pairs[:, 1]], axis=1), axis=0, return_counts=True)
        for (i, j), k in zip(lanes, shared, strict=True):
            if k >= min(NEIGHBOUR_OVERLAP / SAMPLE_SPACING, 0.5 * min(counts[i], counts[j])):
                side[int(i)].add(int(j))
    for i in range(n):  # j left of i <=> i right of j
        for j in left[i]:
            right[j].add(i)
        for j in right[i]:
            left[j].add(i)
    return [sorted(s) for s in left], [sorted(s) for s in right]
