"""The tracks of one ScenarioNet record as [N, T] arrays in float64 source coordinates."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from catbench.constants import DEFAULT_VEHICLE_HEIGHT
from catbench.kinematics import finite_difference_velocity
from catbench.scenario.importer.fields import RecordError, _array, _field, _finite_on_valid
from catbench.scenario.types import AgentType

_AGENT_TYPES = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.CYCLIST}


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
