"""Hand-built ScenarioNet scenario descriptions for the importer tests (the format of other datasets and versions).

Geometry is chosen so that expectations are easy to compute by hand: the SDC drives along +x at `SDC_SPEED`
from `ORIGIN`, so at frame t it is at ORIGIN + (SDC_SPEED * DT * t, 0) and its recentred x at frame t of a
window starting at s is SDC_SPEED * DT * (t - 10).
"""

from __future__ import annotations

import io
import pickle
import tarfile
import zipfile
from pathlib import Path

import numpy as np

DT = 0.1
ORIGIN = np.array([12_000.0, -3_000.0])
SDC_SPEED = 10.0


def track(
    xy: np.ndarray,
    heading: np.ndarray,
    valid: np.ndarray,
    kind: str = "VEHICLE",
    size: tuple[float, float, float] = (4.5, 2.0, 1.6),
    velocity: np.ndarray | None = None,
) -> dict:
    """A ScenarioNet track; invalid frames hold (0, 0) positions as in WOMD, sizes are per frame."""
    n = len(valid)
    position = np.zeros((n, 3), np.float32)
    position[:, :2] = np.where(valid[:, None], xy, 0.0)
    position[:, 2] = np.where(valid, 15.0, 0.0)
    if velocity is None:
        velocity = np.gradient(xy, DT, axis=0)
    state = {
        "position": position,
        "heading": np.where(valid, heading, 0.0).astype(np.float32),
        "velocity": np.where(valid[:, None], velocity, 0.0).astype(np.float32),
        "valid": valid.astype(bool),
        "length": np.full(n, size[0], np.float32),
        "width": np.full(n, size[1], np.float32),
        "height": np.full(n, size[2], np.float32),
    }
    return {"type": kind, "state": state, "metadata": {"type": kind, "track_length": n}}


def straight(start: np.ndarray, velocity: tuple[float, float], n: int) -> np.ndarray:
    t = np.arange(n)[:, None] * DT
    return start[None, :] + t * np.asarray(velocity)[None, :]


def make_record(
    scene_id: str = "scene-a",
    n_frames: int = 91,
    dt: float = DT,
    objects_of_interest: bool = True,
    dataset: str = "testset",
) -> dict:
    """A ScenarioNet scene: SDC "sdc", vehicle "adv" (an object of interest), a pedestrian, a cyclist, a cone.

    - "sdc": +x at 10 m/s; logged heading 4 pi + small wiggle (unwrapped, as WOMD); length 4.0 on most frames
      but 9.0 on 10 frames (median 4.0).
    - "adv": starts 30 m ahead in the next lane, drives +x at 5 m/s; valid except frames 40..44 (a gap).
    - "ped": crosses at 1 m/s, invalid before frame 5; "cyc": CYCLIST; "cone": TRAFFIC_CONE (becomes OTHER).
    """
    n = n_frames
    all_valid = np.ones(n, bool)
    sdc_xy = straight(ORIGIN, (SDC_SPEED, 0.0), n)
    sdc_heading = 4 * np.pi + 0.01 * np.sin(np.arange(n))
    sdc = track(sdc_xy, sdc_heading, all_valid, size=(4.0, 1.9, 1.5))
    sdc["state"]["length"][20:30] = 9.0
    adv_valid = all_valid.copy()
    adv_valid[40:45] = False
    adv = track(straight(ORIGIN + [30.0, 3.5], (5.0, 0.0), n), np.full(n, -2 * np.pi), adv_valid)
    ped_valid = np.arange(n) >= 5
    ped = track(straight(ORIGIN + [20.0, -8.0], (0.0, 1.0), n), np.full(n, np.pi / 2), ped_valid, "PEDESTRIAN")
    ped["state"]["length"][:] = 0.6
    ped["state"]["width"][:] = 0.6
    cyc = track(straight(ORIGIN + [-15.0, -5.0], (4.0, 0.0), n), np.zeros(n), all_valid, "CYCLIST", (1.8, 0.6, 1.7))
    cone = track(np.tile(ORIGIN + [10.0, -6.0], (n, 1)), np.zeros(n), all_valid, "TRAFFIC_CONE", (0.4, 0.4, 0.8))
    tracks = {"sdc": sdc, "adv": adv, "ped": ped, "cyc": cyc, "cone": cone}

    ts = (np.arange(n) * dt).astype(np.float32)
    metadata = {
        "ts": ts,
        "sdc_id": "sdc",
        "dataset": dataset,
        "scenario_id": scene_id,
        "coordinate": "waymo",
        "metadrive_processed": False,
        "current_time_index": 10,
    }
    if objects_of_interest:
        metadata["objects_of_interest"] = ["sdc", "adv"]
    return {
        "id": scene_id,
        "version": "test",
        "length": n,
        "tracks": tracks,
        "dynamic_map_states": make_lights(n),
        "map_features": make_map(),
        "metadata": metadata,
    }


def lane_polyline(y: float, x0: float = -100.0, x1: float = 300.0, k: int = 5) -> np.ndarray:
    pts = np.zeros((k, 3), np.float32)
    pts[:, 0] = ORIGIN[0] + np.linspace(x0, x1, k)
    pts[:, 1] = ORIGIN[1] + y
    return pts


def make_map() -> dict:
    """Lanes "100" (y 0) -> "101" (y 0, further on) with neighbour "102" (y 3.5), plus one of every other kind."""
    width = np.full((5, 2), 1.75, np.float32)
    width[0] = 0.0  # unknown
    lane_a = {
        "type": "LANE_SURFACE_STREET",
        "polyline": lane_polyline(0.0, -100.0, 300.0),
        "width": width,
        "speed_limit_mph": 25.0,
        "entry_lanes": [],
        "exit_lanes": [101, 999],  # 999 is not in the map: dropped
        "left_neighbor": [{"feature_id": "102", "self_start_index": "0", "self_end_index": "4"}],
        "right_neighbor": [],
    }
    lane_b = {
        "type": "LANE_FREEWAY",
        "polyline": lane_polyline(0.0, 300.0, 500.0),
        "width": np.full((5, 2), 1.8, np.float32),
        "speed_limit_mph": 0.0,  # unknown
        "entry_lanes": ["100"],
        "exit_lanes": [],
        "left_neighbor": [],
        "right_neighbor": [],
    }
    lane_c = {
        "type": "LANE_SURFACE_STREET",
        "polyline": lane_polyline(3.5, -100.0, 300.0),
        "speed_limit_kmh": 36.0,
        "right_neighbor": [{"feature_id": "100"}],
    }
    crosswalk = np.array([[0, 0, 0], [4, 0, 0], [4, 3, 0], [0, 3, 0], [0, 0, 0]], np.float32)
    crosswalk[:, :2] += ORIGIN + [40.0, -6.0]
    sidewalk = np.array([[0, 0], [5, 0], [5, 2]], np.float32) + ORIGIN + [0.0, -12.0]
    return {
        "100": lane_a,
        "101": lane_b,
        "102": lane_c,
        "200": {"type": "ROAD_LINE_BROKEN_SINGLE_WHITE", "polyline": lane_polyline(1.75)},
        "201": {"type": "ROAD_EDGE_BOUNDARY", "polyline": lane_polyline(-2.0)[:, :2]},
        "202": {"type": "UNKNOWN_LINE", "polyline": lane_polyline(5.0)},
        "300": {"type": "CROSSWALK", "polygon": crosswalk},
        "301": {"type": "STOP_SIGN", "lane": [100], "position": np.array([*(ORIGIN + [35.0, -2.0]), 15.0])},
        "302": {"type": "ROAD_EDGE_SIDEWALK", "polygon": sidewalk},
        "303": {"type": "GUARDRAIL", "polyline": lane_polyline(-3.0)},  # unknown type: left out
        "304": {"type": "SPEED_BUMP", "polygon": crosswalk[:4] + [10.0, 0.0, 0.0]},
    }


def make_lights(n: int) -> dict:
    """Light "100" with WOMD strings (None = unobserved), light "102" with integer codes and no stop point."""
    strings = ["LANE_STATE_STOP"] * 30 + ["LANE_STATE_GO"] * (n - 40) + [None] * 10
    codes = np.array([6] * (n // 2) + [4] * (n - n // 2), np.int64)
    return {
        "100": {
            "type": "TRAFFIC_LIGHT",
            "lane": 100,
            "stop_point": np.array([*(ORIGIN + [38.0, 0.0]), 15.0], np.float32),
            "state": {"object_state": strings},
            "metadata": {"type": "TRAFFIC_LIGHT"},
        },
        "102": {"type": "TRAFFIC_LIGHT", "lane": "102", "state": {"object_state": codes}},
        "555": {"type": "TRAFFIC_LIGHT", "lane": 555, "state": {"object_state": ["TRAFFIC_LIGHT_RED"] * n}},
    }


def dumps(record: object, protocol: int = 4, numpy1: bool = False) -> bytes:
    """Pickle bytes; `numpy1` rewrites numpy 2's `numpy._core` paths to numpy 1's `numpy.core` (protocol 2 only)."""
    data = pickle.dumps(record, protocol=2 if numpy1 else protocol)
    return data.replace(b"cnumpy._core.", b"cnumpy.core.") if numpy1 else data


def write_folder(folder: Path, files: dict[str, bytes]) -> Path:
    for name, blob in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(blob)
    return folder


def write_tar(path: Path, files: dict[str, bytes], mode: str = "w:gz") -> Path:
    with tarfile.open(path, mode) as archive:
        for name, blob in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(blob)
            archive.addfile(info, io.BytesIO(blob))
    return path


def write_zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, blob in files.items():
            archive.writestr(name, blob)
    return path


OTHER_SOURCE_FRAMES = 201
"""20 s at 10 Hz, as ScenarioNet's nuScenes converter writes its scenes (the importer cuts two 91-frame windows)."""


def make_other_source_record(scene_id: str = "scene-n", dataset: str = "otherset") -> dict:
    """A scene as ScenarioNet's other converters (nuScenes, ...) write it: 20 s at 10 Hz, no objects_of_interest,
    no traffic lights, road-side cones and barriers, boxes that are not car-shaped. Geometry (source frame,
    ORIGIN-relative; the SDC drives along y = 0 at `SDC_SPEED`, 1 m a frame):

    - "ego": the SDC, logged 1.9 m long and 4.6 m wide (swapped: repaired to 4.6 x 1.9, half-width 0.95 m).
    - "car": a vehicle 30 m ahead in the next lane (y = 3.5) at 5 m/s; length NaN on frames 50..59 and width 0 on
      frame 60 (left out of the median: 4.5 x 2.0 as on its other frames). Never touched.
    - "walker": a pedestrian on the sidewalk (y = -15) whose sizes are NaN on every frame (type default).
    - "cone": TRAFFIC_CONE 0.4 x 0.4 at (40, -0.9): the repaired ego (right side at -0.95) brushes it by 0.25 m
      around frame 40, in the first window only. The closest track to the SDC's path.
    - "barrier": TRAFFIC_BARRIER 2.0 x 0.4 at (70, -1.6): clear of the repaired ego by 0.45 m, touched by the
      swapped one (right side at -2.3).
    """
    n = OTHER_SOURCE_FRAMES
    every = np.ones(n, bool)
    ego = track(straight(ORIGIN, (SDC_SPEED, 0.0), n), np.zeros(n), every, size=(1.9, 4.6, 1.7))
    car = track(straight(ORIGIN + [30.0, 3.5], (5.0, 0.0), n), np.zeros(n), every, size=(4.5, 2.0, 1.6))
    car["state"]["length"][50:60] = np.nan
    car["state"]["width"][60] = 0.0
    walker = track(straight(ORIGIN + [0.0, -15.0], (1.0, 0.0), n), np.zeros(n), every, "PEDESTRIAN")
    for name in ("length", "width", "height"):
        walker["state"][name][:] = np.nan
    cone = track(np.tile(ORIGIN + [40.0, -0.9], (n, 1)), np.zeros(n), every, "TRAFFIC_CONE", (0.4, 0.4, 0.8))
    barrier = track(np.tile(ORIGIN + [70.0, -1.6], (n, 1)), np.zeros(n), every, "TRAFFIC_BARRIER", (2.0, 0.4, 1.0))
    return {
        "id": scene_id,
        "version": "test",
        "length": n,
        "tracks": {"ego": ego, "car": car, "walker": walker, "cone": cone, "barrier": barrier},
        "dynamic_map_states": {},
        "map_features": make_map(),
        "metadata": {
            "ts": (np.arange(n) * DT).astype(np.float32),
            "sdc_id": "ego",
            "dataset": dataset,
            "scenario_id": scene_id,
            "coordinate": "right-handed",
            "metadrive_processed": False,
        },
    }
