"""The reference distributions: the train split's logged opponents (the vehicles the benchmark's adversary rule
picks), over frames 11..90 of their valid prefix, among the logged traffic: the pooled sample of the WOSAC-style
score and W1 distances (`reference_sample`) and the per-plan realism model (`reference_model`). Computed once per
bank and cached under `$CATBENCH_CACHE/realism/` by the bank's sha256."""

from __future__ import annotations

import io

import numpy as np

from catbench.adversary.plausibility import logged_plausibility
from catbench.bench.realism.features import FEATURES, TrackFeatures, logged_others, map_segments, track_features
from catbench.bench.realism.gate import CONTINUOUS
from catbench.bench.realism.model import RealismModel, fit_model
from catbench.bench.realism.score import FLAGS, FeatureSample
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.io import write_atomic
from catbench.scenario.bank import Bank
from catbench.scenario.default import cache_dir
from catbench.scenario.types import Scenario

REFERENCE_SPLIT = "train"
FORMAT = 2
"""Bump when a feature's definition changes, so stale caches are not read."""


def logged_features(scenario: Scenario, agent: int | None = None) -> tuple[TrackFeatures, bool] | None:
    """(features, off-road) of an agent's logged future (default: the opponent); None when under
    `MIN_LOGGED_FRAMES` frames after frame 10 are valid (as `logged_plausibility`)."""
    a = scenario.adversary if agent is None else int(agent)
    plaus = logged_plausibility(scenario, a)
    if plaus is None:
        return None
    fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    n = plaus.n_frames
    xyyaw = np.stack([scenario.x[a, fut][:n], scenario.y[a, fut][:n], scenario.yaw[a, fut][:n]], axis=-1)
    feats = track_features(scenario, a, xyyaw, logged_others(scenario, a), *map_segments(scenario))
    return feats, plaus.offroad


def sample_of(scenarios) -> FeatureSample:
    """The pooled features of the measurable logged opponents of `scenarios`."""
    values, flags = [], []
    for scenario in scenarios:
        measured = logged_features(scenario)
        if measured is None:
            continue
        feats, offroad = measured
        values.append(feats.values)
        flags.append({"collision_other": feats.collision_other, "offroad": offroad, "wrong_way": feats.wrong_way,
                      "red_light": feats.red_light})  # fmt: skip
    return FeatureSample.pool(values, flags)


def model_of(scenarios) -> RealismModel:
    """The per-plan realism model (`catbench.bench.realism.model`) of the measurable logged opponents."""
    tracks = []
    for scenario in scenarios:
        measured = logged_features(scenario)
        if measured is not None:
            tracks.append((measured[0].values, measured[0].gate))
    return fit_model(tracks)


def reference_model(bank: Bank, split: str = REFERENCE_SPLIT) -> RealismModel:
    """The bank's realism model of `split`'s logs (cached as `reference_sample`); ValueError under 5 tracks."""
    path = cache_dir() / "realism" / f"model-{bank.sha256}-{split}-v{FORMAT}.npz"
    if path.exists():
        with np.load(path) as data:
            limits = {k: float(data[f"limit_{k}"]) for k in CONTINUOUS}
            return RealismModel(data["log_density"], data["calibration"], limits)
    model = model_of(bank.load(s) for s in bank.ids(split))
    blob = io.BytesIO()
    np.savez(blob, log_density=model.log_density, calibration=model.calibration,
             **{f"limit_{k}": v for k, v in model.limits.items()})  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, blob.getvalue())
    return model


def reference_sample(bank: Bank, split: str = REFERENCE_SPLIT) -> FeatureSample:
    """The bank's reference sample (cached by bank sha256, split and `FORMAT`)."""
    path = cache_dir() / "realism" / f"reference-{bank.sha256}-{split}-v{FORMAT}.npz"
    if path.exists():
        with np.load(path) as data:
            return FeatureSample({n: data[f"v_{n}"] for n in FEATURES}, {n: data[f"f_{n}"] for n in FLAGS}).validate()
    sample = sample_of(bank.load(s) for s in bank.ids(split))
    blob = io.BytesIO()
    np.savez(blob, **{f"v_{n}": v for n, v in sample.values.items()}, **{f"f_{n}": v for n, v in sample.flags.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, blob.getvalue())
    return sample
