"""Import ScenarioNet / MetaDrive scenario descriptions (WOMD and other datasets) into a scenario bank.

Sources (`SceneSource`): a folder of `.pkl` files, a ScenarioNet dataset folder (`dataset_summary.pkl` lists the
scenes, `dataset_mapping.pkl` gives each file's sub-folder), a single `.pkl`, or a `.tar[.xz|.gz|.bz2]` / `.zip`
of any of these, read in one pass without unpacking to disk. Every pickle goes through the restricted unpickler.

Conversion (`convert_record`), per source scene of T frames:
- Scenes of fewer than `N_FRAMES` frames, or whose median frame interval (from `metadata["ts"]`) is not `DT`, are
  skipped with the reason. Isolated dropped frames (WOMD logs a few 0.2-0.3 s gaps) do not change the median:
  frames are indexed as 10 Hz, as the source does.
- Longer scenes are cut into windows of `N_FRAMES` frames starting every `window_stride` frames (default
  `N_FRAMES`: non-overlapping; trailing frames that fill no whole window are dropped), with ids
  `<scene>@w<start>`. A window whose SDC is not valid at its frame `CURRENT_INDEX` is skipped with the reason.
- Positions are recentred in float64 on the SDC's position at the window's current frame (kept as `offset`),
  z is dropped, then stored as float32. Headings are the logged ones, wrapped: a heading is never derived
  from the velocity (whose direction is noise below `SLOW_SPEED`); where a source has no velocity, it is
  derived from positions on consecutive valid frames. Invalid frames stay invalid and are zeroed, never
  interpolated. Agents with no valid frame in the window are left out.
- Box sizes: WOMD logs length/width/height per frame and a third of its tracks vary within the track (by up to
  10 m, estimation glitches), so each agent gets the median over its valid frames of the window. Other
  ScenarioNet converters write boxes that are not car-shaped; they are repaired, and every repair is listed per
  scenario (`Converted.repairs`, the manifest's `repairs`), never silently: a non-finite or non-positive size on
  a valid frame is left out of the median (the track's valid median stands in for it; `DEFAULT_SIZES` of the
  type where no frame is valid), and a vehicle whose median width exceeds its median length has the two swapped
  (a car 1.7 m long and 4.1 m wide would otherwise drive sideways).
- Agent types VEHICLE / PEDESTRIAN / CYCLIST keep theirs; every other type (cones, barriers, UNSET ...) is OTHER.
- Adversary: the first of `metadata["objects_of_interest"]` other than the SDC that is a vehicle valid at the
  current frame; else the rule "closest_to_sdc_path" documented on `Scenario`. Never an OTHER track (a cone or
  barrier, which the env reports as `crash_object`, not as a vehicle crash).
- Map: lanes (per-side half-widths, 0 = unknown and implausible values become NaN, see `MAX_LANE_HALF_WIDTH`;
  speed limit in m/s, 0 = unknown becomes NaN; entry/exit/neighbour links mapped from source ids to feature
  indices, links to ids that are not lanes of this map dropped), road lines, road edges (a ROAD_EDGE_SIDEWALK
  polygon becomes a closed ROAD_EDGE_UNKNOWN ring), crosswalk / speed bump / driveway polygons, stop signs as one
  point. Unknown feature types and features without points are left out.
- Traffic lights: controlled lane as a feature index (-1 if not in the map), stop point (the lane's first point
  where the source gives none), per-frame `LaneState` from "LANE_STATE_*" strings, the Waymo integer codes 0..8,
  or MetaDrive's "TRAFFIC_LIGHT_GREEN/YELLOW/RED/UNKNOWN"; anything else (None: not observed) is UNKNOWN.

Bank (`import_scenes`): bad files are listed in `skipped` with the field at fault and the rest kept; scene ids met
in several files are kept once (the first file in natural order) and listed in `duplicates`; splits follow
`split_rule` (see `SPLIT_RULES`).
"""

from __future__ import annotations

import lzma
import posixpath
import re
import tarfile
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from catbench.constants import (
    CURRENT_INDEX,
    DEFAULT_TEST_FRACTION,
    DEFAULT_VEHICLE_HEIGHT,
    DT,
    DT_TOLERANCE,
    N_FRAMES,
)
from catbench.kinematics import finite_difference_velocity
from catbench.scenario.bank import BankReport, hash_split, write_bank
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
from catbench.scenario.unpickle import safe_loads

SUMMARY_FILE = "dataset_summary.pkl"
MAPPING_FILE = "dataset_mapping.pkl"
MPH = 0.44704
"""Metres per second in one mile per hour."""

MAX_LANE_HALF_WIDTH = 8.0
"""Largest credible lane half-width (m). ScenarioNet's WOMD converter measures a half-width as the distance to the
nearest point of the boundary polyline after an index offset, which for about 5 % of known WOMD values lands on a far
part of the boundary (up to 200 m); larger values are treated as unknown (NaN)."""

SPLIT_RULES = ("auto", "cat500", "hash")
"""How `import_scenes` splits scenes into train and test:

- "cat500": the CAT paper's 500 WOMD files `<i>.pkl`: train = the scenes of files 0..399, test = those of files
  400..499 that are not in train, once each (the data README's leak-free split: 399 / 98).
- "hash": test when sha256 of the source scene id, read as a fraction of 2**64, is below `test_fraction`, so all
  windows of a scene share a split and the split does not depend on which other files are imported.
- "auto": "cat500" when the source files are exactly `0.pkl` .. `499.pkl` (optionally in one folder), else "hash".
"""

CAT500_FILES = 500
CAT500_TRAIN_FILES = 400
_CAT500_NAME = re.compile(r"^(?:[^/]+/)?(\d+)\.pkl$")

_AGENT_TYPES = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.CYCLIST}

DEFAULT_SIZES: dict[AgentType, tuple[float, float, float]] = {
    AgentType.VEHICLE: (4.5, 2.0, DEFAULT_VEHICLE_HEIGHT),
    AgentType.PEDESTRIAN: (0.6, 0.6, 1.7),
    AgentType.CYCLIST: (1.8, 0.6, 1.7),
    AgentType.OTHER: (0.4, 0.4, 0.8),
}
"""(length, width, height) in m given to a track with no usable size on any valid frame of a window: a mid-size
car, an adult, a bicycle with its rider, a traffic cone (OTHER tracks are mostly cones and barriers). Such a
repair is listed in the manifest, so a figure that depends on it can be traced."""

_SIZE_FIELDS = ("length", "width", "height")

_MAP_TYPES: dict[str, MapFeatureType] = {t.name: t for t in MapFeatureType}
_MAP_TYPES.update(
    {
        "LANE_SURFACE_UNSTRUCTURE": MapFeatureType.LANE_UNKNOWN,
        "UNKNOWN_LINE": MapFeatureType.ROAD_LINE_UNKNOWN,
        "UNKNOWN": MapFeatureType.ROAD_EDGE_UNKNOWN,
        "ROAD_EDGE_SIDEWALK": MapFeatureType.ROAD_EDGE_UNKNOWN,
    }
)
_POLYGON_TYPES = {MapFeatureType.CROSSWALK, MapFeatureType.SPEED_BUMP, MapFeatureType.DRIVEWAY}
_LINK_FIELDS = {"entry": "entry_lanes", "exit": "exit_lanes", "left": "left_neighbor", "right": "right_neighbor"}

_LANE_STATES: dict[object, LaneState] = {s.value: s for s in LaneState}
_LANE_STATES.update({f"LANE_STATE_{s.name}": s for s in LaneState})
_LANE_STATES.update(
    {
        "TRAFFIC_LIGHT_GREEN": LaneState.GO,
        "TRAFFIC_LIGHT_YELLOW": LaneState.CAUTION,
        "TRAFFIC_LIGHT_RED": LaneState.STOP,
        "TRAFFIC_LIGHT_UNKNOWN": LaneState.UNKNOWN,
    }
)


class RecordError(ScenarioError):
    """A source file that yields no scenario; `reason` names the field at fault."""

    def __init__(self, file: str, reason: str):
        super().__init__(f"{file}: {reason}")
        self.file = file
        self.reason = reason


def natural_key(name: str) -> tuple[tuple[int, int | str], ...]:
    """Sort key that orders "2.pkl" before "10.pkl" (digit runs compare as numbers)."""
    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", name) if part)


# ----------------------------------------------------------------------------------------------------------------
# Reading sources


def _is_scene_name(name: str) -> bool:
    base = posixpath.basename(name)
    return base.endswith(".pkl") and not base.startswith(".") and base not in (SUMMARY_FILE, MAPPING_FILE)


class SceneSource:
    """The scene pickles of a source, iterated once as `(source_file, bytes | ScenarioError)`.

    `source_file` is the path inside the source (e.g. "raw_scenes_500/12.pkl"). An entry that cannot be read
    comes as a `ScenarioError` in place of its bytes. Where the source is a ScenarioNet dataset, `listed` holds
    the source files its `dataset_summary.pkl` names (known once iteration has finished: an archive is read as
    one stream, so its summary may come after the scenes); only those belong to the source. `problems` collects
    source-level faults (a truncated archive) as `{"file", "reason"}`.
    """

    def __init__(self, src: str | Path):
        self.path = Path(src).expanduser()
        if not self.path.exists():
            raise ScenarioError(f"{self.path}: no such scene source")
        self.listed: set[str] | None = None
        self.problems: list[dict[str, str]] = []
        self.total: int | None = None
        if self.path.is_dir():
            self.kind = "folder"
        elif zipfile.is_zipfile(self.path):
            self.kind = "zip"
        elif self.path.suffix == ".pkl":
            self.kind = "pickle"
        elif tarfile.is_tarfile(self.path) or self._compressed_tar():
            self.kind = "tar"
        else:
            raise ScenarioError(f"{self.path}: not a folder, .pkl, .zip or .tar[.xz|.gz|.bz2] archive")
        self._names: list[str] | None = None
        if self.kind == "folder":
            self._names = self._folder_names()
            self.total = len(self._names)
        elif self.kind == "zip":
            self._names = self._zip_names()
            self.total = len(self._names)

    def _compressed_tar(self) -> bool:
        # tarfile.is_tarfile rejects an empty but well-formed compressed tar; recognise it by its name instead.
        return any(self.path.name.endswith(ext) for ext in (".tar", ".tar.xz", ".txz", ".tar.gz", ".tgz", ".tar.bz2"))

    def _summary_listing(self, summaries: Mapping[str, bytes], mappings: Mapping[str, bytes]) -> set[str] | None:
        """Source files named by the shallowest `dataset_summary.pkl`(s), resolved through the mapping."""
        if not summaries:
            return None
        depth = min(name.count("/") for name in summaries)
        listed: set[str] = set()
        for name, blob in summaries.items():
            if name.count("/") != depth:
                continue
            folder = posixpath.dirname(name)
            summary = safe_loads(blob, f"{self.path}:{name}")
            mapping_name = posixpath.join(folder, MAPPING_FILE)
            mapping = (
                safe_loads(mappings[mapping_name], f"{self.path}:{mapping_name}") if mapping_name in mappings else {}
            )
            if not isinstance(summary, Mapping) or not isinstance(mapping, Mapping):
                raise ScenarioError(f"{self.path}:{name}: dataset summary and mapping must be dicts")
            for file in summary:
                sub = str(mapping.get(file, ""))
                listed.add(posixpath.normpath(posixpath.join(folder, sub, str(file))))
        return listed

    def _folder_names(self) -> list[str]:
        names = [p.relative_to(self.path).as_posix() for p in self.path.rglob("*.pkl") if p.is_file()]
        summaries = {n: (self.path / n).read_bytes() for n in names if posixpath.basename(n) == SUMMARY_FILE}
        mappings = {n: (self.path / n).read_bytes() for n in names if posixpath.basename(n) == MAPPING_FILE}
        self.listed = self._summary_listing(summaries, mappings)
        if self.listed is not None:
            return sorted(self.listed, key=natural_key)
        return sorted((n for n in names if _is_scene_name(n)), key=natural_key)

    def _zip_names(self) -> list[str]:
        with zipfile.ZipFile(self.path) as archive:
            names = [i.filename for i in archive.infolist() if not i.is_dir() and i.filename.endswith(".pkl")]
            summaries = {n: archive.read(n) for n in names if posixpath.basename(n) == SUMMARY_FILE}
            mappings = {n: archive.read(n) for n in names if posixpath.basename(n) == MAPPING_FILE}
        self.listed = self._summary_listing(summaries, mappings)
        if self.listed is not None:
            return sorted(self.listed, key=natural_key)
        return sorted((n for n in names if _is_scene_name(n)), key=natural_key)

    def __iter__(self) -> Iterator[tuple[str, bytes | ScenarioError]]:
        if self.kind == "pickle":
            yield self.path.name, self.path.read_bytes()
        elif self.kind == "folder":
            for name in self._names or []:
                try:
                    yield name, (self.path / name).read_bytes()
                except OSError as err:
                    yield name, ScenarioError(f"{name}: cannot read ({err.strerror or err})")
        elif self.kind == "zip":
            with zipfile.ZipFile(self.path) as archive:
                members = set(archive.namelist())
                for name in self._names or []:
                    if name not in members:
                        yield name, ScenarioError(f"{name}: listed in {SUMMARY_FILE} but not in the archive")
                        continue
                    try:
                        yield name, archive.read(name)
                    except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as err:
                        yield name, ScenarioError(f"{name}: unreadable zip member ({err})")
        else:
            yield from self._iter_tar()

    def _iter_tar(self) -> Iterator[tuple[str, bytes | ScenarioError]]:
        summaries: dict[str, bytes] = {}
        mappings: dict[str, bytes] = {}
        last = "(start)"
        try:
            with tarfile.open(self.path, mode="r|*") as archive:
                for member in archive:
                    name = posixpath.normpath(member.name)
                    if not member.isfile() or not name.endswith(".pkl"):
                        continue
                    handle = archive.extractfile(member)
                    blob = handle.read() if handle is not None else b""
                    last = name
                    base = posixpath.basename(name)
                    if base == SUMMARY_FILE:
                        summaries[name] = blob
                    elif base == MAPPING_FILE:
                        mappings[name] = blob
                    elif _is_scene_name(name):
                        yield name, blob
        except (tarfile.TarError, EOFError, lzma.LZMAError, zlib.error, OSError) as err:
            reason = f"archive unreadable after member {last} ({type(err).__name__}: {err}); later members lost"
            self.problems.append({"file": self.path.name, "reason": reason})
        self.listed = self._summary_listing(summaries, mappings)


def iter_source_records(src: str | Path) -> Iterator[tuple[str, bytes | ScenarioError]]:
    """`(source_file, bytes | ScenarioError)` for every scene pickle of `src`; see `SceneSource`."""
    return iter(SceneSource(src))


# ----------------------------------------------------------------------------------------------------------------
# Field access with errors that name the field


def _field(container: object, key: str, path: str, file: str) -> object:
    if not isinstance(container, Mapping):
        raise RecordError(file, f"{path}: must be a dict, got {type(container).__name__}")
    if key not in container:
        raise RecordError(file, f"{path}.{key}: missing field" if path else f"{key}: missing field")
    return container[key]


def _array(value: object, path: str, file: str, dtype: type, n_frames: int, width: int | None = None) -> np.ndarray:
    """A per-frame array: [T] when `width` is None, else [T, >= width] cut to [T, width]."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise RecordError(file, f"{path}: not a numeric array ({err})") from None
    if width is None:
        arr = arr.reshape(-1) if arr.ndim == 2 and arr.shape[1] == 1 else arr
        ok = arr.shape == (n_frames,)
    else:
        ok = arr.ndim == 2 and arr.shape[0] == n_frames and arr.shape[1] >= width
    if not ok:
        want = f"[{n_frames}]" if width is None else f"[{n_frames}, >={width}]"
        raise RecordError(file, f"{path}: shape {arr.shape}, expected {want}")
    return arr if width is None else arr[:, :width]


def _finite_on_valid(arr: np.ndarray, valid: np.ndarray, path: str, file: str) -> None:
    bad = ~np.isfinite(arr[valid])
    if bad.any():
        frames = np.flatnonzero(valid)[bad.reshape(bad.shape[0], -1).any(axis=1)]
        raise RecordError(file, f"{path}: NaN or inf on {len(frames)} valid frame(s) (first: frame {frames[0]})")


# ----------------------------------------------------------------------------------------------------------------
# Conversion of one record


@dataclass(frozen=True)
class _Tracks:
    """All tracks of a source scene, [N, T] (positions in float64 source coordinates)."""

    track_id: np.ndarray
    agent_type: np.ndarray
    pos: np.ndarray
    heading: np.ndarray
    vel: np.ndarray
    valid: np.ndarray
    size: np.ndarray  # [N, T, 3] length, width, height


def _parse_tracks(tracks: object, n_frames: int, file: str) -> _Tracks:
    if not isinstance(tracks, Mapping) or not tracks:
        raise RecordError(file, "tracks: must be a non-empty dict of tracks")
    ids, types, pos, heading, vel, valid, size = [], [], [], [], [], [], []
    for key, track in tracks.items():
        path = f"tracks[{str(key)!r}]"
        state = _field(track, "state", path, file)
        spath = f"{path}.state"
        v = _array(_field(state, "valid", spath, file), f"{spath}.valid", file, float, n_frames) != 0
        p = _array(_field(state, "position", spath, file), f"{spath}.position", file, np.float64, n_frames, 2)
        h = _array(_field(state, "heading", spath, file), f"{spath}.heading", file, np.float64, n_frames)
        _finite_on_valid(p, v, f"{spath}.position", file)
        _finite_on_valid(h, v, f"{spath}.heading", file)
        if "velocity" in state:
            u = _array(state["velocity"], f"{spath}.velocity", file, np.float64, n_frames, 2)
            _finite_on_valid(u, v, f"{spath}.velocity", file)
        else:
            u = finite_difference_velocity(p, v)
        dims = []
        for name in ("length", "width", "height"):
            if name == "height" and name not in state:
                dims.append(np.full(n_frames, DEFAULT_VEHICLE_HEIGHT))
                continue
            dims.append(_array(_field(state, name, spath, file), f"{spath}.{name}", file, np.float64, n_frames))
        type_name = _field(track, "type", path, file)
        ids.append(str(key))
        types.append(_AGENT_TYPES.get(str(type_name), AgentType.OTHER))
        pos.append(p)
        heading.append(h)
        vel.append(u)
        valid.append(v)
        size.append(np.stack(dims, axis=-1))
    return _Tracks(
        track_id=np.array(ids),
        agent_type=np.array(types, np.int8),
        pos=np.stack(pos),
        heading=np.stack(heading),
        vel=np.stack(vel),
        valid=np.stack(valid),
        size=np.stack(size),
    )


@dataclass(frozen=True)
class _MapSource:
    """The map in float64 source coordinates; `road_map(offset)` recentres it for one window."""

    points: np.ndarray
    fields: dict[str, np.ndarray]
    lane_start: dict[str, int]  # source id of each lane -> point index of its first point

    def road_map(self, offset: np.ndarray) -> RoadMap:
        return RoadMap(points=(self.points - offset).astype(np.float32), **self.fields)


def _csr(rows: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    start = np.zeros(len(rows) + 1, np.int64)
    start[1:] = np.cumsum([len(r) for r in rows])
    index = np.array([i for r in rows for i in r], np.int64)
    return start, index


def _link_ids(value: object) -> list[str]:
    """Source ids of a link list: plain ids (entry/exit lanes) or dicts with "feature_id" (neighbours)."""
    if not isinstance(value, list | tuple | np.ndarray):
        return []
    return [str(v["feature_id"]) if isinstance(v, Mapping) and "feature_id" in v else str(v) for v in value]


def _speed_limit(feature: Mapping) -> float:
    for key, scale in (("speed_limit_mph", MPH), ("speed_limit_kmh", 1 / 3.6), ("speed_limit", 1.0)):
        value = feature.get(key)
        if isinstance(value, int | float | np.number) and np.isfinite(value) and value > 0:
            return float(value) * scale
    return float("nan")


def _feature_points(feature: Mapping, ftype: MapFeatureType, path: str, file: str) -> np.ndarray | None:
    if ftype == MapFeatureType.STOP_SIGN:
        keys = ("position", "polyline", "polygon")
    elif ftype in _POLYGON_TYPES:
        keys = ("polygon", "polyline")
    else:
        keys = ("polyline", "polygon")
    key = next((k for k in keys if k in feature and feature[k] is not None), None)
    if key is None:
        return None
    try:
        arr = np.asarray(feature[key], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise RecordError(file, f"{path}.{key}: not a numeric array ({err})") from None
    if key == "position" or arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise RecordError(file, f"{path}.{key}: shape {arr.shape}, expected [K, >=2]")
    pts = arr[:, :2]
    if not np.all(np.isfinite(pts)):
        raise RecordError(file, f"{path}.{key}: NaN or inf points")
    if ftype == MapFeatureType.STOP_SIGN:
        return pts[:1]
    if ftype in _POLYGON_TYPES and len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        return pts[:-1]  # RoadMap polygons do not repeat the first point
    if str(feature.get("type")) == "ROAD_EDGE_SIDEWALK" and len(pts) > 1 and not np.array_equal(pts[0], pts[-1]):
        return np.concatenate([pts, pts[:1]])  # a closed ring as an edge polyline
    return pts


def _parse_map(features: object, file: str) -> _MapSource:
    if not isinstance(features, Mapping):
        raise RecordError(file, f"map_features: must be a dict, got {type(features).__name__}")
    parts, widths, types, ids, limits, raw_links = [], [], [], [], [], []
    for key, feature in features.items():
        path = f"map_features[{str(key)!r}]"
        if not isinstance(feature, Mapping):
            raise RecordError(file, f"{path}: must be a dict")
        ftype = _MAP_TYPES.get(str(feature.get("type")))
        if ftype is None:
            continue
        pts = _feature_points(feature, ftype, path, file)
        if pts is None or len(pts) == 0:
            continue
        width = np.full((len(pts), 2), np.nan)
        links: dict[str, list[str]] = {}
        if ftype.is_lane:
            w = np.asarray(feature.get("width", ()), dtype=np.float64)
            if w.shape == (len(pts), 2):
                width = np.where(np.isfinite(w) & (w > 0) & (w <= MAX_LANE_HALF_WIDTH), w, np.nan)
            links = {kind: _link_ids(feature.get(name)) for kind, name in _LINK_FIELDS.items()}
        parts.append(pts)
        widths.append(width)
        types.append(int(ftype))
        ids.append(str(key))
        limits.append(_speed_limit(feature) if ftype.is_lane else np.nan)
        raw_links.append(links)
    n = len(parts)
    feature_start = np.zeros(n + 1, np.int64)
    feature_start[1:] = np.cumsum([len(p) for p in parts])
    lane_index = {ids[i]: i for i in range(n) if MapFeatureType(types[i]).is_lane}
    fields: dict[str, np.ndarray] = {
        "feature_start": feature_start,
        "feature_type": np.array(types, np.int16),
        "feature_id": np.array(ids, dtype=str) if ids else np.zeros(0, "<U1"),
        "lane_width": (np.concatenate(widths) if widths else np.zeros((0, 2))).astype(np.float32),
        "speed_limit": np.array(limits, np.float32),
    }
    for kind in RoadMap.LINKS:
        rows = [[lane_index[t] for t in links.get(kind, []) if t in lane_index] for links in raw_links]
        fields[f"{kind}_start"], fields[f"{kind}_index"] = _csr(rows)
    points = np.concatenate(parts) if parts else np.zeros((0, 2))
    lane_start = {fid: int(feature_start[i]) for fid, i in lane_index.items()}
    return _MapSource(points=points, fields=fields, lane_start=lane_start)


@dataclass(frozen=True)
class _LightsSource:
    lane: np.ndarray  # [S] feature index or -1
    stop_point: np.ndarray  # [S, 2] float64 source coordinates
    state: np.ndarray  # [S, T] int8

    def window(self, offset: np.ndarray, frames: slice) -> TrafficLights:
        return TrafficLights(
            lane=self.lane,
            stop_point=(self.stop_point - offset).astype(np.float32).reshape(-1, 2),
            state=self.state[:, frames],
        )


def _lane_state(value: object) -> int:
    if isinstance(value, np.generic):
        value = value.item()
    return int(_LANE_STATES.get(value, LaneState.UNKNOWN)) if isinstance(value, int | str) else 0


def _parse_lights(states: object, road: _MapSource, n_frames: int, file: str) -> _LightsSource:
    if not isinstance(states, Mapping):
        raise RecordError(file, f"dynamic_map_states: must be a dict, got {type(states).__name__}")
    lane_index = {str(fid): i for i, fid in enumerate(road.fields["feature_id"])}
    lanes, stops, frames = [], [], []
    for key, light in states.items():
        path = f"dynamic_map_states[{str(key)!r}]"
        if not isinstance(light, Mapping) or light.get("type", "TRAFFIC_LIGHT") != "TRAFFIC_LIGHT":
            continue
        lane_id = str(light.get("lane"))
        lane = lane_index.get(lane_id, -1)
        if lane >= 0 and not MapFeatureType(int(road.fields["feature_type"][lane])).is_lane:
            lane = -1
        stop = light.get("stop_point")
        if stop is not None:
            stop = np.asarray(stop, np.float64).reshape(-1)
        if stop is None or stop.shape[0] < 2 or not np.all(np.isfinite(stop[:2])):
            if lane < 0:
                continue  # neither a stop point nor a lane to place it on
            stop = road.points[road.lane_start[lane_id]]
        raw = _field(_field(light, "state", path, file), "object_state", f"{path}.state", file)
        if not isinstance(raw, list | tuple | np.ndarray) or len(raw) != n_frames:
            raise RecordError(file, f"{path}.state.object_state: needs {n_frames} entries")
        lanes.append(lane)
        stops.append(stop[:2])
        frames.append([_lane_state(v) for v in raw])
    return _LightsSource(
        lane=np.array(lanes, np.int64),
        stop_point=np.array(stops, np.float64).reshape(-1, 2),
        state=np.array(frames, np.int8).reshape(-1, n_frames),
    )


def _choose_adversary(
    agent_type: np.ndarray, pos: np.ndarray, valid: np.ndarray, sdc: int, preferred: list[int]
) -> tuple[int, str] | None:
    """(index, rule) of the opponent in one window; None if no vehicle but the SDC is valid at the current frame."""
    candidate = (agent_type == AgentType.VEHICLE) & valid[:, CURRENT_INDEX]
    candidate[sdc] = False
    for i in preferred:
        if candidate[i]:
            return i, "objects_of_interest"
    if not candidate.any():
        return None
    ego = pos[sdc][valid[sdc]]  # [S, 2]
    dist = np.full(len(pos), np.inf)
    for i in np.flatnonzero(candidate):
        mine = pos[i][valid[i]]
        dist[i] = np.sqrt(((mine[:, None, :] - ego[None, :, :]) ** 2).sum(-1).min())
    return int(np.argmin(dist)), "closest_to_sdc_path"


def _window_sizes(
    raw: np.ndarray, valid: np.ndarray, agent_type: np.ndarray, track_id: np.ndarray, scenario_id: str
) -> tuple[np.ndarray, list[dict[str, object]]]:
    """[N, 3] float32 (length, width, height) per agent of a window from its [N, T, 3] per-frame sizes, and the
    repairs made (see the module doc): bad values on valid frames are left out of the median, a size with none
    usable gets the type's default, a vehicle wider than long is turned round."""
    usable = np.isfinite(raw) & (raw > 0)
    good = valid[..., None] & usable  # [N, T, 3]
    has = good.any(axis=1)  # [N, 3]
    # An all-NaN slice would warn in nanmedian: such sizes are filled with zeros and replaced by the default.
    masked = np.where(good | ~has[:, None, :], np.where(good, raw, 0.0), np.nan)
    defaults = np.array([DEFAULT_SIZES[AgentType(t)] for t in agent_type], np.float64).reshape(-1, 3)
    size = np.where(has, np.nanmedian(masked, axis=1), defaults)
    repairs: list[dict[str, object]] = []
    n_bad = (valid[..., None] & ~usable).sum(axis=1)  # [N, 3]
    for a, k in zip(*np.nonzero(n_bad), strict=True):
        action = "median" if has[a, k] else "default"
        repairs.append(
            _repair(scenario_id, track_id[a], _SIZE_FIELDS[k], action, f"{n_bad[a, k]} of {valid[a].sum()} valid "
                    f"frames non-finite or non-positive; {action} {size[a, k]:.3g} m used")
        )  # fmt: skip
    wide = (agent_type == AgentType.VEHICLE) & (size[:, 1] > size[:, 0])
    for a in np.flatnonzero(wide):
        detail = f"median width {size[a, 1]:.3g} m > median length {size[a, 0]:.3g} m; swapped"
        repairs.append(_repair(scenario_id, track_id[a], "length/width", "swap", detail))
    size[wide, :2] = size[wide, 1::-1]
    return size.astype(np.float32), repairs


def _repair(scenario_id: str, track_id: object, field: str, action: str, detail: str) -> dict[str, object]:
    return {"scenario_id": scenario_id, "track_id": str(track_id), "field": field, "action": action, "detail": detail}


class Converted(NamedTuple):
    """The scenarios of one source record, why any of its windows produced none, and the box repairs made
    (`{"scenario_id", "track_id", "field", "action", "detail"}`, action "median", "default" or "swap")."""

    scene_id: str
    dataset: str
    scenarios: list[Scenario]
    skipped: list[str]
    repairs: list[dict[str, object]]


def convert_record(record: object, source_file: str, window_stride: int | None = None) -> Converted:
    """Convert one ScenarioNet scenario-description dict into `Scenario`s (one per window; see the module doc).

    Raises:
      RecordError: the record as a whole cannot be used (missing or malformed field, NaN positions on valid
        frames, no SDC, too short, not 10 Hz); the message names the file and the field.
    """
    file = source_file
    stride = N_FRAMES if window_stride is None else int(window_stride)
    if stride < 1:
        raise ScenarioError(f"window_stride must be >= 1, got {stride}")
    scene_id = str(_field(record, "id", "", file))
    metadata = _field(record, "metadata", "", file)
    ts = _field(metadata, "ts", "metadata", file)
    try:
        ts = np.asarray(ts, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise RecordError(file, "metadata.ts: not a numeric array") from None
    n_frames = len(ts)
    if n_frames < N_FRAMES:
        raise RecordError(file, f"scene {scene_id} has {n_frames} frames, needs at least {N_FRAMES}")
    interval = float(np.median(np.diff(ts)))
    if not abs(interval - DT) <= DT_TOLERANCE:
        raise RecordError(file, f"scene {scene_id} is not at 10 Hz: median frame interval {interval:.4g} s")
    if "sdc_id" not in metadata:
        raise RecordError(file, "metadata.sdc_id: missing field (no SDC)")
    sdc_id = str(metadata["sdc_id"])
    tracks = _parse_tracks(_field(record, "tracks", "", file), n_frames, file)
    sdc_rows = np.flatnonzero(tracks.track_id == sdc_id)
    if len(sdc_rows) == 0:
        raise RecordError(file, f"metadata.sdc_id: SDC track {sdc_id!r} is not in tracks (no SDC)")
    road = _parse_map(_field(record, "map_features", "", file), file)
    lights = _parse_lights(_field(record, "dynamic_map_states", "", file), road, n_frames, file)
    interest = metadata.get("objects_of_interest") or []
    interest = [str(i) for i in interest] if isinstance(interest, list | tuple | set | np.ndarray) else []
    dataset = str(metadata.get("dataset") or "scenarionet")

    scenarios, skipped, repairs = [], [], []
    windowed = n_frames > N_FRAMES
    for start in range(0, n_frames - N_FRAMES + 1, stride):
        frames = slice(start, start + N_FRAMES)
        window_id = f"{scene_id}@w{start}" if windowed else scene_id
        try:
            scenario, fixed = _window(
                tracks, road, lights, frames, int(sdc_rows[0]), interest, window_id, scene_id, f"{dataset}:{file}"
            )
        except ScenarioError as err:
            skipped.append(f"window {window_id}: {err}")
            continue
        scenarios.append(scenario)
        repairs.extend(fixed)
    return Converted(scene_id, dataset, scenarios, skipped, repairs)


def _window(
    tracks: _Tracks,
    road: _MapSource,
    lights: _LightsSource,
    frames: slice,
    sdc_row: int,
    interest: list[str],
    scenario_id: str,
    scene_id: str,
    source: str,
) -> tuple[Scenario, list[dict[str, object]]]:
    valid = tracks.valid[:, frames]
    if not valid[sdc_row, CURRENT_INDEX]:
        raise ScenarioError(f"SDC not valid at frame {CURRENT_INDEX} of the window")
    rows = np.flatnonzero(valid.any(axis=1))
    valid = valid[rows]
    sdc = int(np.searchsorted(rows, sdc_row))
    offset = tracks.pos[sdc_row, frames.start + CURRENT_INDEX].copy()
    pos = tracks.pos[rows, frames] - offset
    agent_type = tracks.agent_type[rows]
    track_id = tracks.track_id[rows]
    where = {tid: i for i, tid in enumerate(track_id)}
    preferred = [where[t] for t in interest if t in where and where[t] != sdc]
    chosen = _choose_adversary(agent_type, pos, valid, sdc, preferred)
    if chosen is None:
        raise ScenarioError(f"no vehicle other than the SDC is valid at frame {CURRENT_INDEX}")

    def frame_array(values: np.ndarray) -> np.ndarray:
        return np.where(valid, values, 0.0).astype(np.float32)

    size, repairs = _window_sizes(tracks.size[rows, frames], valid, agent_type, track_id, scenario_id)
    vel = tracks.vel[rows, frames]
    scenario = Scenario(
        scenario_id=scenario_id,
        source_scene_id=scene_id,
        source=source,
        dt=DT,
        current_index=CURRENT_INDEX,
        offset=offset,
        x=frame_array(pos[..., 0]),
        y=frame_array(pos[..., 1]),
        yaw=frame_array(wrap_angle(tracks.heading[rows, frames])),
        vx=frame_array(vel[..., 0]),
        vy=frame_array(vel[..., 1]),
        valid=valid,
        length=size[:, 0].copy(),
        width=size[:, 1].copy(),
        height=size[:, 2].copy(),
        agent_type=agent_type,
        track_id=track_id,
        sdc=sdc,
        adversary=chosen[0],
        adversary_rule=chosen[1],
        road_map=road.road_map(offset),
        traffic_lights=lights.window(offset, frames),
    )
    return scenario.validate(), repairs


# ----------------------------------------------------------------------------------------------------------------
# Splits and the bank


def resolve_split_rule(split_rule: str, source_files: Iterable[str]) -> str:
    """The concrete rule ("cat500" or "hash") for `split_rule` given every source file name (good or bad)."""
    if split_rule not in SPLIT_RULES:
        raise ScenarioError(f"split_rule {split_rule!r} is not one of {SPLIT_RULES}")
    files = list(source_files)
    matches = [_CAT500_NAME.match(f) for f in files]
    if split_rule == "cat500":
        bad = [f for f, m in zip(files, matches, strict=True) if m is None]
        if bad:
            raise ScenarioError(f"split rule cat500 needs files named <index>.pkl; got {bad[0]!r}")
        return "cat500"
    if split_rule == "hash":
        return "hash"
    indices = sorted(int(m.group(1)) for m in matches if m is not None)
    folders = {posixpath.dirname(f) for f in files}
    return "cat500" if indices == list(range(CAT500_FILES)) and len(folders) == 1 else "hash"


def _cat500_split(source_file: str) -> str:
    match = _CAT500_NAME.match(source_file)
    assert match is not None  # resolve_split_rule checked every name
    return "train" if int(match.group(1)) < CAT500_TRAIN_FILES else "test"


def _convert_files(
    source: SceneSource, window_stride: int | None, progress: bool
) -> tuple[dict[str, Converted], dict[str, str]]:
    """Every file of `source` converted, or the reason it was not (a file a dataset summary lists but the source
    lacks included); only the files the summary lists, when it has one."""
    results: dict[str, Converted] = {}
    failures: dict[str, str] = {}
    bar = tqdm(source, total=source.total, unit="file", desc="import", disable=not progress, leave=False)
    for source_file, data in bar:
        try:
            if isinstance(data, ScenarioError):
                raise data
            results[source_file] = convert_record(safe_loads(data, source_file), source_file, window_stride)
        except RecordError as err:
            failures[source_file] = err.reason
        except ScenarioError as err:
            failures[source_file] = str(err).removeprefix(f"{source_file}: ")
    bar.close()
    if source.listed is not None:  # a dataset summary defines which files belong to the source
        results = {f: r for f, r in results.items() if f in source.listed}
        failures = {f: r for f, r in failures.items() if f in source.listed}
        seen = set(results) | set(failures)
        for missing in source.listed - seen:
            failures[missing] = f"listed in {SUMMARY_FILE} but not found in the source"
    return results, failures


def import_scenes(
    src: str | Path,
    out: str | Path,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    window_stride: int | None = None,
    progress: bool = True,
    split_rule: str = "auto",
) -> Path:
    """Import every scene of `src` (see `SceneSource`) into a bank at `out`, written atomically; returns `out`.

    Bad files are skipped and listed with the reason in the manifest's `skipped`; duplicate scene ids are kept once
    (first file in natural order) and listed in `duplicates`; box repairs of the kept scenarios are listed, with
    their source file, in `repairs` (see `Converted`). Raises `ScenarioError` when `src` holds no scene
    pickle (e.g. an empty archive) or none of them yields a scenario.
    """
    if not 0.0 <= test_fraction <= 1.0:
        raise ScenarioError(f"test_fraction must be in [0, 1], got {test_fraction}")
    if window_stride is not None and window_stride < 1:
        raise ScenarioError(f"window_stride must be >= 1, got {window_stride}")
    source = SceneSource(src)
    results, failures = _convert_files(source, window_stride, progress)
    files = sorted(set(results) | set(failures), key=natural_key)
    if not files:
        problems = "".join(f"; {p['reason']}" for p in source.problems)
        raise ScenarioError(f"{source.path}: no scene pickles (*.pkl) found (empty archive or folder?){problems}")
    rule = resolve_split_rule(split_rule, files)

    skipped = list(source.problems)
    by_scene: dict[str, list[str]] = {}
    for file in files:
        if file in failures:
            skipped.append({"file": file, "reason": failures[file]})
            continue
        conv = results[file]
        skipped.extend({"file": file, "reason": reason} for reason in conv.skipped)
        if conv.scenarios:
            by_scene.setdefault(conv.scene_id, []).append(file)
    duplicates: list[dict[str, object]] = [
        {"scene_id": scene, "files": kept_files, "kept": kept_files[0]}
        for scene, kept_files in by_scene.items()
        if len(kept_files) > 1
    ]
    items, repairs = [], []
    for scene, scene_files in by_scene.items():
        file = scene_files[0]
        split = _cat500_split(file) if rule == "cat500" else hash_split(scene, test_fraction)
        items.extend((scenario, split, file) for scenario in results[file].scenarios)
        repairs.extend({**r, "file": file} for r in results[file].repairs)
    if not items:
        first = "; ".join(f"{s['file']}: {s['reason']}" for s in skipped[:3])
        raise ScenarioError(f"{source.path}: no scenario could be imported ({len(skipped)} skipped; {first})")
    datasets = "+".join(sorted({results[f[0]].dataset for f in by_scene.values()}))
    extra = {
        "split_rule": rule,
        "test_fraction": test_fraction if rule == "hash" else None,
        "window_stride": window_stride or N_FRAMES,
        "n_source_files": len(files),
    }
    written = tqdm(items, unit="scenario", desc="write", disable=not progress, leave=False)
    return write_bank(
        written,
        out,
        source=f"{datasets}:{source.path.resolve()}",
        report=BankReport(skipped, duplicates, repairs),
        extra=extra,
    )
