"""Realism and fault of every generator's attacks (docs/benchmarks.md, "Realism and fault").

How real, per plan (the headline): `model` judges each plan alone, a physical gate on its raw positions (`gate`),
and its kinematics' likelihood under the train logs' conditional on speed, as a percentile among held-out logs;
flags (`flags`: wrong-way along the lane graph, red light with right on red permitted). How real, pooled
(secondary): the adversary's per-frame features (`features`: speed, acceleration, jerk, yaw rate and acceleration,
signed road-edge distance, lane misalignment, nearest-object distance, time-to-collision; flags for crashes with
traffic other than the ego, off-road, wrong-way, red-light running) against the train split's logged opponents, or
for a pedestrian's or cyclist's plan the logged tracks of its type (`reference`, cached per bank): Wasserstein-1
distances and a WOSAC-style likelihood score (`score`). How fair: the geometry of the first contact and a braking
test (`fault`). `episode` computes one episode's share, `summary` a generator's figures over a split, one episode
at a time (its tallies hold counts, not episodes).

Modules sit in the bench stage: they read plans, the ego's driven trajectory and the scenario, never the env.
"""

from catbench.bench.realism.episode import REALISM_COLUMNS, VERDICT_COLUMNS, episode_realism
from catbench.bench.realism.fault import CONTACT_TYPES, avoidable_by_braking, classify_contact
from catbench.bench.realism.features import FEATURES, TrackFeatures, logged_others, map_segments, track_features
from catbench.bench.realism.model import RealismModel, Verdict, fit_model
from catbench.bench.realism.reference import (
    REFERENCE_TYPES,
    VEHICLE,
    logged_features,
    reference_model,
    reference_sample,
    reference_type,
    sample_of,
)
from catbench.bench.realism.score import HISTOGRAMS, WEIGHTS, FeatureSample, SampleTally, realism_score, wasserstein
from catbench.bench.realism.summary import (
    FaultTally,
    LogsTally,
    PlansTally,
    fault_shares,
    logs_realism,
    plans_sample,
    realism_figures,
    realistic_share,
    typed_figures,
)

__all__ = [
    "CONTACT_TYPES",
    "REFERENCE_TYPES",
    "VEHICLE",
    "FEATURES",
    "HISTOGRAMS",
    "REALISM_COLUMNS",
    "VERDICT_COLUMNS",
    "WEIGHTS",
    "FaultTally",
    "FeatureSample",
    "LogsTally",
    "PlansTally",
    "RealismModel",
    "SampleTally",
    "TrackFeatures",
    "Verdict",
    "avoidable_by_braking",
    "classify_contact",
    "episode_realism",
    "fault_shares",
    "fit_model",
    "logged_features",
    "logs_realism",
    "logged_others",
    "map_segments",
    "plans_sample",
    "realism_figures",
    "realism_score",
    "realistic_share",
    "reference_model",
    "reference_sample",
    "reference_type",
    "sample_of",
    "track_features",
    "typed_figures",
    "wasserstein",
]
