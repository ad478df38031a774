"""Pedestrians on crosswalks and sidewalks, kept clear of the other agents."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from catbench.constants import DT, N_FRAMES
from catbench.geometry import boxes_overlap, make_boxes
from catbench.scenario.synth.roads import _Map, _polyline_path
from catbench.scenario.synth.shapes import _offset, _resample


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
                if both.any() and boxes_overlap(
                    make_boxes(x[both], y[both], yaw[both], size + 3.0, size + 3.0),
                    make_boxes(xo[both], yo[both], yawo[both], lo, wo),
                ).any():
                    clear = False
                    break
            if clear:
                out.append((x, y, yaw, np.full(N_FRAMES, speed), valid, size, size, rng.uniform(1.5, 1.9)))
                break
    return out
