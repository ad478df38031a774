"""Conversion of one ScenarioNet record into `Scenario`s, one per window (see the package doc)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from catbench.constants import CURRENT_INDEX, DT, DT_TOLERANCE, N_FRAMES
from catbench.scenario.importer.fields import RecordError, _field
from catbench.scenario.importer.repairs import _window_sizes
from catbench.scenario.importer.roadmap import _LightsSource, _MapSource, _parse_lights, _parse_map
from catbench.scenario.importer.tracks import _parse_tracks, _Tracks
from catbench.scenario.types import AgentType, Scenario, ScenarioError, wrap_angle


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


class Converted(NamedTuple):
    """The scenarios of one source record, why any of its windows produced none, the box repairs made
    (`{"scenario_id", "track_id", "field", "action", "detail"}`, action "median", "default" or "swap") and what
    was derived for the map where the source has none (`{"scenario_id", "field", "action", "detail"}` per
    scenario, see `catbench.scenario.importer.derive`)."""

    scene_id: str
    dataset: str
    scenarios: list[Scenario]
    skipped: list[str]
    repairs: list[dict[str, object]]
    derived: list[dict[str, object]]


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
    derived = [{"scenario_id": s.scenario_id, **d} for s in scenarios for d in road.derived]
    return Converted(scene_id, dataset, scenarios, skipped, repairs, derived)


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
