"""Realism and fault of one benchmark episode: the plan's features (stored for the split's score) and the row's
columns (adversary-vs-other crashes, wrong-way, red light, the contact's type and whether braking avoids it)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from catbench.bench.realism.fault import (
    avoidable_by_braking,
    classify_contact,
    deviation_frame,
    ego_at_fault,
    forward_speed,
)
from catbench.bench.realism.features import (
    FEATURES,
    Others,
    TrackFeatures,
    collides_with_others,
    logged_others,
    reference_type,
    track_features,
)
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.scenario.types import Scenario

REALISM_COLUMNS = ("adv_other_crash", "adv_other_crash_played", "wrong_way", "red_light", "contact", "ego_at_fault",
                   "avoidable")  # fmt: skip
"""Episode columns this pass adds (after the existing ones); `red_light` is 1 / 0, or -1 without signal states."""
VERDICT_COLUMNS = ("realistic", "realism_percentile")
"""Columns of the judged (final) rows that the per-plan realism model sets when the run is summarised
(`catbench.bench.realism.model`); empty on earlier rounds' rows."""


def _valid_prefix(valid: np.ndarray) -> int:
    return int(np.argmin(valid)) if not valid.all() else int(valid.shape[0])


def plan_features(scenario: Scenario, plan, others: Others,
                  segments: tuple[np.ndarray, np.ndarray]) -> TrackFeatures | None:  # fmt: skip
    """The plan's features over its valid prefix (frames 11..) among `others`; None under 2 valid frames."""
    n = _valid_prefix(plan.valid)
    if n < 2:
        return None
    xyyaw = np.stack([plan.x[:n], plan.y[:n], plan.yaw[:n]], axis=-1).astype(np.float64)
    return track_features(scenario, plan.opponent, xyyaw, others, *segments)


def played_frames(plan_valid: np.ndarray, frames: int) -> int:
    """Plan frames (11..) an episode ending at frame `frames` played."""
    return min(_valid_prefix(plan_valid), max(int(frames) - CURRENT_INDEX, 0))


def contact_columns(scenario: Scenario, plan, row: Mapping[str, Any], ego_trajectory: np.ndarray) -> dict[str, Any]:
    """`contact`, `ego_at_fault`, `avoidable` of an attack that hit the opponent ("" / False otherwise)."""
    frame = int(row["first_crash_frame"])
    if not row["adversary_crash"] or frame <= CURRENT_INDEX or frame - CURRENT_INDEX > _valid_prefix(plan.valid):
        return {"contact": "", "ego_at_fault": False, "avoidable": False}
    k = frame - CURRENT_INDEX - 1
    adv = np.array([plan.x[k], plan.y[k], plan.yaw[k]], np.float64)
    traj = np.asarray(ego_trajectory, np.float64)
    contact = classify_contact(traj[frame], adv, forward_speed(traj, frame))
    a, fut = plan.opponent, slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    logged = np.stack([scenario.x[a, fut], scenario.y[a, fut]], axis=-1)
    dev = deviation_frame(plan.xy(), logged, scenario.valid[a, fut])
    start = frame if dev is None else min(dev, frame)
    xyyaw = np.stack([plan.x, plan.y, plan.yaw], axis=-1)
    sizes = [np.array([scenario.length[i], scenario.width[i]], np.float64) for i in (scenario.sdc, a)]
    avoidable = avoidable_by_braking(traj, sizes[0], xyyaw, plan.valid, sizes[1], start)
    return {"contact": contact, "ego_at_fault": ego_at_fault(contact), "avoidable": avoidable}


Stored = dict[str, Any]
"""A plan's stored features: {"values": [len(FEATURES)][F] floats (None: not measured), "n_played": int,
"gate": the physical gate's measures (`catbench.bench.realism.gate.GATE`), "type": the reference it is judged
against (`catbench.bench.realism.features.reference_type`; absent: `vehicle`)}."""


def stored_values(feats: TrackFeatures) -> list[list[float | None]]:
    """The features as stored (4 decimals, None where not measured): what the per-plan verdict reads."""
    return [[_round(v) for v in feats.feature(f)] for f in FEATURES]


def episode_realism(scenario: Scenario, plan, row: Mapping[str, Any], ego_trajectory: np.ndarray,
                    segments: tuple[np.ndarray, np.ndarray]) -> tuple[dict[str, Any], Stored | None]:  # fmt: skip
    """(the row's `REALISM_COLUMNS`, the plan's `Stored` features) of one episode; `row` is its record so far."""
    others = logged_others(scenario, plan.opponent, tuple(plan.removed), ego_trajectory)
    feats = plan_features(scenario, plan, others, segments)
    n_played = played_frames(plan.valid, int(row["frames"]))
    columns: dict[str, Any] = {"adv_other_crash": False, "adv_other_crash_played": False, "wrong_way": False,
                               "red_light": -1}  # fmt: skip
    stored = None
    if feats is not None:
        xyyaw = np.stack([plan.x, plan.y, plan.yaw], axis=-1).astype(np.float64)[:n_played]
        size = np.array([scenario.length[plan.opponent], scenario.width[plan.opponent]], np.float64)
        played = collides_with_others(xyyaw, size, others.first(n_played)) if n_played else False
        columns.update({
            "adv_other_crash": feats.collision_other, "adv_other_crash_played": played, "wrong_way": feats.wrong_way,
            "red_light": -1 if feats.red_light is None else int(feats.red_light),
        })  # fmt: skip
        stored = {"values": stored_values(feats), "n_played": n_played, "gate": dict(feats.gate),
                  "type": reference_type(scenario, plan.opponent)}  # fmt: skip
    columns.update(contact_columns(scenario, plan, row, ego_trajectory))
    return columns, stored


def _round(value: float) -> float | None:
    return round(float(value), 4) if np.isfinite(value) else None
