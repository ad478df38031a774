"""One scenario <-> one `.npz` file (no pickles: `allow_pickle=False` both ways, byte-identical for equal input)."""

from __future__ import annotations

import dataclasses
import io
import zipfile
from pathlib import Path

import numpy as np

from catbench.io import write_atomic
from catbench.scenario.types import RoadMap, Scenario, ScenarioError, TrafficLights

FORMAT_VERSION = 1
_SCALARS = ("scenario_id", "source_scene_id", "source", "dt", "current_index", "sdc", "adversary", "adversary_rule")
_NESTED = {"road_map": RoadMap, "traffic_lights": TrafficLights}


def scenario_to_arrays(scenario: Scenario) -> dict[str, np.ndarray]:
    """Flatten a scenario into named arrays (nested dataclasses become `road_map.points`, ...)."""
    out: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION, np.int32)}
    for field in dataclasses.fields(scenario):
        value = getattr(scenario, field.name)
        if field.name in _NESTED:
            for sub in dataclasses.fields(value):
                out[f"{field.name}.{sub.name}"] = np.asarray(getattr(value, sub.name))
        else:
            out[field.name] = np.asarray(value)
    return out


def scenario_from_arrays(arrays: dict[str, np.ndarray], origin: str = "<arrays>") -> Scenario:
    """Inverse of `scenario_to_arrays`; a missing field raises `ScenarioError` naming `origin` and the field."""
    try:
        version = int(arrays["format_version"])
        if version != FORMAT_VERSION:
            raise ScenarioError(f"{origin}: format_version {version}, this catbench reads {FORMAT_VERSION}")
        kwargs: dict[str, object] = {}
        for field in dataclasses.fields(Scenario):
            if field.name in _NESTED:
                cls = _NESTED[field.name]
                kwargs[field.name] = cls(**{s.name: arrays[f"{field.name}.{s.name}"] for s in dataclasses.fields(cls)})
            elif field.name in _SCALARS:
                value = arrays[field.name].item()
                kwargs[field.name] = value
            else:
                kwargs[field.name] = arrays[field.name]
    except KeyError as err:
        raise ScenarioError(f"{origin}: missing field {err.args[0]!r}") from None
    kwargs["dt"] = float(kwargs["dt"])  # type: ignore[arg-type]
    for name in ("current_index", "sdc", "adversary"):
        kwargs[name] = int(kwargs[name])  # type: ignore[call-overload]
    for name in ("scenario_id", "source_scene_id", "source", "adversary_rule"):
        kwargs[name] = str(kwargs[name])
    return Scenario(**kwargs)  # type: ignore[arg-type]


def scenario_bytes(scenario: Scenario) -> bytes:
    """The `.npz` encoding of a scenario: deterministic (zip entries carry a fixed 1980 timestamp)."""
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **scenario_to_arrays(scenario))
    return buffer.getvalue()


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    write_atomic(path, scenario_bytes(scenario))


def load_scenario(path: str | Path, validate: bool = True) -> Scenario:
    """Read one scenario file; a corrupt or incomplete file raises `ScenarioError` naming it."""
    try:
        blob = Path(path).read_bytes()
    except OSError as err:
        raise ScenarioError(f"{path}: unreadable scenario file ({err})") from None
    return scenario_from_bytes(blob, str(path), validate)


def scenario_from_bytes(blob: bytes, origin: str, validate: bool = True) -> Scenario:
    """Inverse of `scenario_bytes` (a file's or a shard member's bytes); errors name `origin`."""
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise ScenarioError(f"{origin}: unreadable scenario file ({err})") from None
    scenario = scenario_from_arrays(arrays, origin=origin)
    if validate:
        try:
            scenario.validate()
        except ScenarioError as err:
            raise ScenarioError(f"{origin}: {err}") from None
    return scenario
