"""A "nuScenes-style view" of WOMD scenes, to measure what catbench's derived maps (docs/other_sources.md) give
without nuScenes data: each lane keeps its centreline and gets a `polygon` (the centreline offset by its half-widths,
as nuScenes draws a lane's outline), and the `ROAD_EDGE_*` features, the lanes' `width`, `entry_lanes` /
`exit_lanes`, neighbours and boundaries are removed, as ScenarioNet's nuScenes converter writes none of them.
Everything else (tracks, road lines, crosswalks, lights, objects of interest) is kept, so the two banks differ
only by the map and results can be compared scene by scene.

    python scripts/nuscenes_style.py convert --src ../shared/data/womd_cat500/raw_scenes_500.tar.xz \
        --bank WOMD_BANK --split test --out ~/.cache/catbench/nuscenes_style/scenes
    python -m catbench scenarios import --src ~/.cache/catbench/nuscenes_style/scenes --split-rule cat500 \
        --out ~/.cache/catbench/nuscenes_style/bank
    python scripts/nuscenes_style.py compare WOMD_BANK ~/.cache/catbench/nuscenes_style/bank --split test

The WOMD scenes are licensed for non-commercial use: write the converted scenes outside the repository (the
default is under the catbench cache) and never commit them. `compare` prints how close the derived maps come to
WOMD's own: road edges (share of each within 1 m of the other), exit links and neighbours (precision and recall
against WOMD's), and the share of logged positions (the SDC's; vehicles that drive) beyond an edge.
"""

from __future__ import annotations

import argparse
import pickle
import posixpath
import tarfile
from pathlib import Path

import numpy as np

HALF_WIDTH_RANGE = (1.5, 4.0)
"""Half-widths (m) the outlines use, clipped: WOMD's widths run to the lane's boundary line or edge, and 5 % of
them land on a far part of it (see `catbench.scenario.importer.MAX_LANE_HALF_WIDTH`)."""
REMOVED_LANE_FIELDS = ("width", "entry_lanes", "exit_lanes", "left_neighbor", "right_neighbor")


def _half_widths(feature: dict, n: int) -> np.ndarray:
    """[n, 2] (left, right) half-widths for a lane's outline: its own where known, else its median, else 1.75 m."""
    from catbench.scenario.importer.edges import DEFAULT_HALF_WIDTH

    w = np.asarray(feature.get("width", ()), np.float64)
    w = np.where(np.isfinite(w) & (w > 0) & (w <= 8.0), w, np.nan) if w.shape == (n, 2) else np.full((n, 2), np.nan)
    known = w[np.isfinite(w)]
    fill = float(np.median(np.clip(known, *HALF_WIDTH_RANGE))) if len(known) else DEFAULT_HALF_WIDTH
    return np.clip(np.where(np.isfinite(w), w, fill), *HALF_WIDTH_RANGE)


def lane_polygon(feature: dict) -> np.ndarray | None:
    """[2K, 3] a lane's outline: left boundary forwards, right boundary backwards (z 0); None under 2 points."""
    line = np.asarray(feature["polyline"], np.float64)[:, :2]
    keep = np.concatenate([[True], np.any(np.diff(line, axis=0) != 0, axis=1)])
    line = line[keep]
    if len(line) < 2:
        return None
    half = _half_widths(feature, len(keep))[keep]
    tangent = np.gradient(line, axis=0)
    tangent /= np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    outline = np.concatenate([line + half[:, :1] * normal, (line - half[:, 1:] * normal)[::-1]])
    return np.concatenate([outline, np.zeros((len(outline), 1))], axis=1)


def nuscenes_style(record: dict) -> dict:
    """The record as ScenarioNet's nuScenes converter would write its map (see the module doc)."""
    features = {}
    for key, feature in record["map_features"].items():
        kind = str(feature.get("type"))
        if kind.startswith("ROAD_EDGE"):
            continue
        if kind.startswith("LANE") and "polyline" in feature:
            feature = {k: v for k, v in feature.items() if k not in REMOVED_LANE_FIELDS and "boundar" not in k}
            polygon = lane_polygon(record["map_features"][key])
            if polygon is not None:
                feature["polygon"] = polygon
        features[key] = feature
    metadata = {**record["metadata"], "dataset": "nuscenes-style-womd"}
    return {**record, "map_features": features, "metadata": metadata}


def convert(src: Path, bank: Path, split: str, out: Path) -> None:
    from catbench.scenario.bank import Bank
    from catbench.scenario.unpickle import safe_loads

    wanted = {e.source_file for e in Bank(bank).entries if e.split == split}
    out.mkdir(parents=True, exist_ok=True)
    written = 0
    with tarfile.open(src, mode="r|*") as archive:
        for member in archive:
            if member.isfile() and member.name in wanted:
                record = safe_loads(archive.extractfile(member).read(), member.name)
                (out / posixpath.basename(member.name)).write_bytes(pickle.dumps(nuscenes_style(record), protocol=4))
                written += 1
    print(f"{written} of {len(wanted)} {split} scenes written to {out}")


def _near(a: np.ndarray, b: np.ndarray, tol: float = 1.0) -> tuple[float, float]:
    """Share of the points of a [N, 2] within `tol` of a point of b [M, 2] (both sampled every 0.5 m or finer), and
    their median distance to b."""
    from scipy.spatial import cKDTree

    if len(a) == 0 or len(b) == 0:
        return float("nan"), float("nan")
    dist = cKDTree(b).query(a, k=1)[0]
    return float(np.mean(dist <= tol)), float(np.median(dist))


def _links(scenario, kinds: tuple[str, ...]) -> set[tuple[str, str]]:
    from catbench.scenario.types import LANE_TYPES

    road = scenario.road_map
    ids = road.feature_id
    return {(str(ids[f]), str(ids[e])) for f in road.features_of(LANE_TYPES) for k in kinds for e in road.links(k, f)}


def compare(womd: Path, derived: Path, split: str) -> None:
    from catbench.geometry import resample_segments
    from catbench.prior.metrics import beyond_edge
    from catbench.scenario.bank import Bank

    a, b = Bank(womd), Bank(derived)
    rows = []
    for sid in b.ids(split):
        s, t = a.load(sid), b.load(sid)
        pa = resample_segments(s.road_map.edge_segments(), 0.5)[0]
        pb = resample_segments(t.road_map.edge_segments(), 0.5)[0]
        travel = np.array([np.ptp(s.x[i][s.valid[i]]) + np.ptp(s.y[i][s.valid[i]]) for i in range(s.n_agents)])
        moving = ((s.agent_type == 0) & (travel > 5.0))[:, None] & s.valid  # vehicles that drive, not parked
        sdc = np.stack([s.x[s.sdc][s.valid[s.sdc]], s.y[s.sdc][s.valid[s.sdc]]], axis=1)
        xy = np.stack([s.x[moving], s.y[moving]], axis=1)
        row = [*_near(pb, pa), *_near(pa, pb)]
        for kinds in (("exit",), ("left", "right")):
            truth, got = _links(s, kinds), _links(t, kinds)
            row += [len(truth & got) / max(len(got), 1), len(truth & got) / max(len(truth), 1)]
        for points in (sdc, xy):
            row += [beyond_edge(points, scene.road_map.edge_segments()).mean() for scene in (s, t)]
        rows.append(row)
    rows = np.array(rows)
    m = np.nanmean(rows, axis=0) * 100
    d = np.nanmedian(rows[:, [1, 3]], axis=0)
    print(f"{len(rows)} {split} scenes (means over scenes, %; distances: median over scenes of the median, m):")
    print(f"  derived edge points within 1 m of a WOMD edge: {m[0]:.1f} ({d[0]:.2f} m away); WOMD edge points within "
          f"1 m of a derived one: {m[2]:.1f} ({d[1]:.2f} m)")  # fmt: skip
    print(f"  exit links: precision {m[4]:.1f}, recall {m[5]:.1f}; neighbours: precision {m[6]:.1f}, recall {m[7]:.1f}")
    print(f"  logged SDC positions beyond an edge: WOMD edges {m[8]:.2f}, derived edges {m[9]:.2f}")
    print(f"  positions of logged vehicles that drive (> 5 m): WOMD edges {m[10]:.2f}, derived edges {m[11]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    conv = commands.add_parser("convert", help="write the nuScenes-style pickles of one split of a WOMD bank")
    conv.add_argument("--src", type=Path, required=True, help="the WOMD archive (raw_scenes_500.tar.xz)")
    conv.add_argument("--bank", type=Path, required=True, help="the WOMD bank imported from it (picks the files)")
    conv.add_argument("--split", default="test", choices=("train", "test"))
    conv.add_argument("--out", type=Path, default=Path("~/.cache/catbench/nuscenes_style/scenes").expanduser())
    comp = commands.add_parser("compare", help="derived maps against WOMD's own, scene by scene")
    comp.add_argument("womd", type=Path)
    comp.add_argument("derived", type=Path)
    comp.add_argument("--split", default="test", choices=("train", "test"))
    args = parser.parse_args()
    if args.command == "convert":
        convert(args.src, args.bank, args.split, args.out)
    else:
        compare(args.womd, args.derived, args.split)


if __name__ == "__main__":
    main()
