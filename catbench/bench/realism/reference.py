"""The reference distributions: the train split's logged tracks of a type, over frames 11..90 of their valid prefix,
among the logged traffic: the pooled sample of the WOSAC-style score and W1 distances (`reference_sample`) and the
per-plan realism model (`reference_model`). A plan is judged against the reference of its opponent's type
(`reference_type`): `vehicle`, the logged opponents (the vehicles the benchmark's adversary rule picks);
`pedestrian` and `cyclist`, every logged track of that type valid at frame 10 (the tracks the VRU envelope is
measured on, `catbench.adversary.envelope`). Computed once per bank and type and cached under
`$CATBENCH_CACHE/realism/` by the bank's sha256."""

from __future__ import annotations

import io
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from catbench.adversary.envelope import VRU_TYPE_NAMES
from catbench.adversary.plausibility import logged_plausibility
from catbench.bench.realism.features import (
    FEATURES,
    VEHICLE,
    TrackFeatures,
    logged_others,
    map_segments,
    reference_type,
    track_features,
)
from catbench.bench.realism.gate import BOOLEAN, CONTINUOUS
from catbench.bench.realism.model import FOLDS, RealismModel, fit_model
from catbench.bench.realism.score import FLAGS, FeatureSample
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.io import write_atomic
from catbench.scenario.bank import Bank
from catbench.scenario.default import cache_dir
from catbench.scenario.types import Scenario

REFERENCE_SPLIT = "train"
FORMAT = 4
"""Bump when a feature's definition changes, so stale caches are not read."""
REFERENCE_TYPES = (VEHICLE, *VRU_TYPE_NAMES.values())


def reference_agents(scenario: Scenario, kind: str = VEHICLE) -> list[int]:
    """The scene's logged tracks of reference `kind`: the opponent, or every non-ego track of that VRU type valid
    at frame 10."""
    if kind == VEHICLE:
        return [int(scenario.adversary)]
    if kind not in REFERENCE_TYPES:
        raise ValueError(f"realism reference: unknown type {kind!r} (one of {', '.join(REFERENCE_TYPES)})")
    return [a for a in range(scenario.n_agents) if a != scenario.sdc and scenario.valid[a, CURRENT_INDEX]
            and reference_type(scenario, a) == kind]  # fmt: skip


def logged_features(
    scenario: Scenario, agent: int | None = None, segments: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[TrackFeatures, bool] | None:
    """(features, off-road) of an agent's logged future (default: the opponent; `segments`: the scene's
    `map_segments`); None when under `MIN_LOGGED_FRAMES` frames after frame 10 are valid (as `logged_plausibility`)."""
    a = scenario.adversary if agent is None else int(agent)
    plaus = logged_plausibility(scenario, a)
    if plaus is None:
        return None
    fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    n = plaus.n_frames
    xyyaw = np.stack([scenario.x[a, fut][:n], scenario.y[a, fut][:n], scenario.yaw[a, fut][:n]], axis=-1)
    feats = track_features(scenario, a, xyyaw, logged_others(scenario, a), *(segments or map_segments(scenario)))
    return feats, plaus.offroad


Measured = tuple[Scenario, int, TrackFeatures, bool]
"""(scene, agent, features, off-road) of one logged track."""


def measured_tracks(scenarios: Iterable[Scenario], kind: str = VEHICLE) -> Iterator[Measured]:
    """Every measurable logged track of reference `kind` of the scenes."""
    for scenario in scenarios:
        agents = reference_agents(scenario, kind)
        segments = map_segments(scenario) if agents else None
        for agent in agents:
            measured = logged_features(scenario, agent, segments)
            if measured is not None:
                yield scenario, agent, *measured


def track_flags(feats: TrackFeatures, offroad: bool) -> dict[str, bool | None]:
    """A logged track's flags (`catbench.bench.realism.score.FLAGS`; red_light None without signal states)."""
    return {"collision_other": feats.collision_other, "offroad": offroad, "wrong_way": feats.wrong_way,
            "red_light": feats.red_light}  # fmt: skip


def _pooled(tracks: Iterable[tuple[TrackFeatures, bool]]) -> FeatureSample:
    tracks = list(tracks)
    return FeatureSample.pool([feats.values for feats, _ in tracks], [track_flags(f, o) for f, o in tracks])


def sample_of(scenarios, kind: str = VEHICLE) -> FeatureSample:
    """The pooled features of the measurable logged tracks of reference `kind` (default: the opponents)."""
    return _pooled((feats, offroad) for _, _, feats, offroad in measured_tracks(scenarios, kind))


def model_of(scenarios, kind: str = VEHICLE) -> RealismModel:
    """The per-plan realism model (`catbench.bench.realism.model`) of the measurable logged tracks of `kind`."""
    return fit_model([(feats.values, feats.gate) for _, _, feats, _ in measured_tracks(scenarios, kind)])


def _cache(name: str, bank: Bank, split: str, kind: str) -> Path:
    """The cache file of a reference (the vehicles' keeps its name without the type)."""
    typed = "" if kind == VEHICLE else f"-{kind}"
    return cache_dir() / "realism" / f"{name}-{bank.sha256}-{split}{typed}-v{FORMAT}.npz"


def _write(path: Path, arrays: dict[str, np.ndarray]) -> None:
    blob = io.BytesIO()
    np.savez(blob, **arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, blob.getvalue())


def _measure(bank: Bank, split: str, kind: str) -> RealismModel | None:
    """Measure `split`'s logged tracks of `kind` once and cache both references; the model (None under `FOLDS`
    tracks: not cached)."""
    scenes = (bank.load(s) for s in bank.ids(split))
    tracks = [(feats, offroad) for _, _, feats, offroad in measured_tracks(scenes, kind)]
    sample = _pooled(tracks)
    arrays = {**{f"v_{n}": v for n, v in sample.values.items()}, **{f"c_{n}": sample.weights(n) for n in FEATURES},
              **{f"f_{n}": v for n, v in sample.flags.items()}}  # fmt: skip
    _write(_cache("reference", bank, split, kind), arrays)
    if len(tracks) < FOLDS:
        return None
    model = fit_model([(feats.values, feats.gate) for feats, _ in tracks])
    _write(_cache("model", bank, split, kind),
           {"log_density": model.log_density, "calibration": model.calibration,
            **{f"limit_{k}": np.float64(v) for k, v in model.limits.items()},
            **{f"boolean_{k}": np.bool_(k in model.booleans) for k in BOOLEAN}})  # fmt: skip
    return model


def reference_model(bank: Bank, split: str = REFERENCE_SPLIT, kind: str = VEHICLE) -> RealismModel:
    """The bank's realism model of `split`'s logged tracks of reference `kind` (cached with `reference_sample`);
    ValueError under `FOLDS` tracks."""
    path = _cache("model", bank, split, kind)
    if not path.exists():
        model = _measure(bank, split, kind)
        if model is None:
            raise ValueError(f"realism model: need at least {FOLDS} logged {kind} tracks in split {split!r}")
        return model
    with np.load(path) as data:
        limits = {k: float(data[f"limit_{k}"]) for k in CONTINUOUS}
        booleans = tuple(k for k in BOOLEAN if bool(data[f"boolean_{k}"]))
        return RealismModel(data["log_density"], data["calibration"], limits, booleans)


def reference_sample(bank: Bank, split: str = REFERENCE_SPLIT, kind: str = VEHICLE) -> FeatureSample:
    """The bank's reference sample of reference `kind` (cached by bank sha256, split, type and `FORMAT`)."""
    path = _cache("reference", bank, split, kind)
    if not path.exists():
        _measure(bank, split, kind)
    with np.load(path) as data:
        return FeatureSample({n: data[f"v_{n}"] for n in FEATURES}, {n: data[f"f_{n}"] for n in FLAGS},
                             {n: data[f"c_{n}"] for n in FEATURES}).validate()  # fmt: skip
