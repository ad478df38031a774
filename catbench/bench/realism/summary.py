"""A generator's realism over a split (from its judged episodes' stored features) and its attacks' fault shares."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from catbench.bench.realism.features import FEATURES
from catbench.bench.realism.score import FeatureSample, flag_rates, realism_score, wasserstein


def plans_sample(rows: Sequence[Mapping[str, Any]], stored: Sequence[Mapping[str, Any] | None],
                 played: bool = False) -> FeatureSample:  # fmt: skip
    """The pooled features of episodes' plans: each row with its stored features (None: too short to measure),
    over the whole horizon or (`played`) the frames the episode played."""
    values, flags = [], []
    for row, s in zip(rows, stored, strict=True):
        if s is None:
            continue
        v = np.array([[np.nan if x is None else x for x in col] for col in s["values"]], np.float64)
        values.append(v[:, : s["n_played"]] if played else v)
        flags.append({
            "collision_other": row["adv_other_crash_played" if played else "adv_other_crash"],
            "offroad": row["offroad_played" if played else "offroad"],
            "wrong_way": row["wrong_way"],
            "red_light": None if row["red_light"] < 0 else bool(row["red_light"]),
        })  # fmt: skip
    if not values:
        values = [np.zeros((len(FEATURES), 0))]
    return FeatureSample.pool(values, flags)


def realism_figures(sample: FeatureSample, reference: FeatureSample) -> dict[str, Any]:
    """{"score", "likelihood": per feature, "w1": per feature, "rates": per flag} of a sample."""
    score, per = realism_score(sample, reference)
    return {"score": score, "likelihood": per, "w1": wasserstein(sample, reference), "rates": flag_rates(sample)}


def fault_shares(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Among judged episodes whose attack hit the opponent: contact counts, and the ego-at-fault and avoidable
    shares (NaN without such an attack)."""
    hits = [r for r in rows if r["adversary_crash"] and r["contact"]]
    counts = {c: sum(r["contact"] == c for r in hits) for c in sorted({r["contact"] for r in hits})}

    def share(key: str) -> float:
        return float(np.mean([r[key] for r in hits])) if hits else math.nan

    return {"n_contacts": len(hits), "contacts": counts, "ego_at_fault_share": share("ego_at_fault"),
            "avoidable_share": share("avoidable")}  # fmt: skip
