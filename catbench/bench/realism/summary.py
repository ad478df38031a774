"""A generator's realism over a split (from its judged episodes' stored features and verdicts), the logs' own, and
its attacks' fault shares."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from catbench.bench.realism.episode import stored_values
from catbench.bench.realism.features import FEATURES
from catbench.bench.realism.model import RealismModel
from catbench.bench.realism.reference import logged_features
from catbench.bench.realism.score import FeatureSample, flag_rates, realism_score, wasserstein
from catbench.scenario.types import Scenario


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


def realistic_share(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """{"share", "ci95" (Wilson), "k", "n"} of the judged rows' `realistic` (rows without a verdict left out)."""
    from catbench.bench.stats import wilson_interval

    flags = [bool(r["realistic"]) for r in rows if r.get("realistic") is not None]
    k, n = sum(flags), len(flags)
    return {"share": k / n if n else math.nan, "ci95": list(wilson_interval(k, n)), "k": k, "n": n}


def logs_realism(scenarios: Iterable[Scenario], model: RealismModel) -> dict[str, Any]:
    """The logged opponents' per-plan realism and flags: {"realistic_share", "unrealistic", "wrong_way",
    "red_light"}, the last three listing "scene_id/track_id" (with the reasons for "unrealistic")."""
    rows, unrealistic, flags = [], [], {"wrong_way": [], "red_light": []}
    for scenario in scenarios:
        measured = logged_features(scenario)
        if measured is None:
            continue
        feats = measured[0]
        name = f"{scenario.scenario_id}/{scenario.track_id[scenario.adversary]}"
        verdict = model.judge_stored({"values": stored_values(feats), "gate": feats.gate})
        rows.append({"realistic": verdict.realistic})
        if not verdict.realistic:
            unrealistic.append(f"{name}: {', '.join(verdict.gate_failures) or 'unlikely'} "
                               f"(percentile {verdict.percentile:.3f})")  # fmt: skip
        for flag in flags:
            if getattr(feats, flag):
                flags[flag].append(name)
    return {"realistic_share": realistic_share(rows), "unrealistic": unrealistic, **flags}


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
