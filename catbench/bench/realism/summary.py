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
from catbench.bench.realism.reference import VEHICLE, measured_tracks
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


def logs_realism(scenarios: Iterable[Scenario], model: RealismModel, kind: str = VEHICLE) -> dict[str, Any]:
    """The per-plan realism and flags of the logged tracks of reference `kind` (default: the opponents):
    {"realistic_share", "unrealistic", "wrong_way", "red_light"}, the last three listing "scene_id/track_id" (with
    the reasons for "unrealistic")."""
    rows, unrealistic, flags = [], [], {"wrong_way": [], "red_light": []}
    for scenario, agent, feats, _ in measured_tracks(scenarios, kind):
        name = f"{scenario.scenario_id}/{scenario.track_id[agent]}"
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


def typed_figures(rows: Sequence[Mapping[str, Any]], stored: Sequence[Mapping[str, Any] | None],
                  references: Mapping[str, FeatureSample], played: bool = False) -> dict[str, Any]:  # fmt: skip
    """`realism_figures` of episodes' plans (as `plans_sample`), each plan against the reference of its type
    (`Stored["type"]`): with one type that type's figures; with several their means weighted by plans (each number
    over the types where it is measured), and under "by_type" each type's {"n_plans", "realistic_share", figures}."""
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(stored):
        if s is not None:
            groups.setdefault(s.get("type", VEHICLE), []).append(i)
    if len(groups) <= 1:
        kind = next(iter(groups), VEHICLE)
        return realism_figures(plans_sample(rows, stored, played), references[kind])
    by_type = {}
    for kind, index in sorted(groups.items()):
        mine = [rows[i] for i in index]
        figures = realism_figures(plans_sample(mine, [stored[i] for i in index], played), references[kind])
        by_type[kind] = {"n_plans": len(index), "realistic_share": realistic_share(mine), **figures}
    parts = [(t["n_plans"], {k: t[k] for k in ("score", "likelihood", "w1", "rates")}) for t in by_type.values()]
    return {**_weighted(parts), "by_type": by_type}


def _weighted(parts: Sequence[tuple[int, Any]]) -> Any:
    """The weighted mean of same-shaped figures (nested dicts of numbers), each number over the parts where it is
    finite (NaN where none is)."""
    if isinstance(parts[0][1], Mapping):
        keys = dict.fromkeys(k for _, f in parts for k in f)
        return {k: _weighted([(n, f.get(k)) for n, f in parts]) for k in keys}
    finite = [(n, float(v)) for n, v in parts if v is not None and math.isfinite(float(v))]
    total = sum(n for n, _ in finite)
    return sum(n * v for n, v in finite) / total if total else math.nan


def fault_shares(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Among judged episodes whose attack hit the opponent: contact counts, and the ego-at-fault and avoidable
    shares (NaN without such an attack)."""
    hits = [r for r in rows if r["adversary_crash"] and r["contact"]]
    counts = {c: sum(r["contact"] == c for r in hits) for c in sorted({r["contact"] for r in hits})}

    def share(key: str) -> float:
        return float(np.mean([r[key] for r in hits])) if hits else math.nan

    return {"n_contacts": len(hits), "contacts": counts, "ego_at_fault_share": share("ego_at_fault"),
            "avoidable_share": share("avoidable")}  # fmt: skip
