"""A submission's aggregates as functions of its `episodes` (DataFrames in, plain dicts out).

`submit` writes these figures and `validate` recomputes them from the episodes and compares, so both sides share
one definition: attack success and adversary-crash rates over a generator's judged episodes per agent
(docs/benchmarks.md), and per policy setting the mean over seeds of the per-seed episode means
(`catbench.bench.metrics`' rates, `RATES`), with Wilson 95 % intervals of the pooled episodes; the speed ratio is
the ratio of the mean speeds over a seed's episodes, as in `catbench.bench.evaluate`'s summary. A generator's
realism figures that need the train split's reference (score, likelihoods, W1) are carried over as given
(`realism_metrics`); everything else in `metrics.realism`, and the realistic share, is recomputed from the
episodes' realism fields and per-plan verdicts.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import pandas as pd

from catbench.bench.metrics import RATES, rate_ci, route_completion
from catbench.bench.stats import rate
from catbench.leaderboard.schema import REALISM_FIELDS, SETTINGS

GENERATOR_OUTCOMES = ("episode_seed", "rounds", "attack_success", "adversary_crash", "feasible", "offroad",
                      "n_removed", "first_crash_frame", "crashed_with", "route_completion")  # fmt: skip
"""Generator episode fields a re-run must reproduce (everything but the wall time); with `REALISM_FIELDS` too in
an entry that has them."""
REFERENCE_FIGURES = ("score", "likelihood", "w1")
"""`RealismFigures`' fields: they need the train split's reference, so only a re-run recomputes them."""

VRU_TYPES = ("pedestrian", "cyclist")
"""`catbench.adversary.envelope.VRU_TYPE_NAMES`' names, the VRU values of an episode's `opponent_type`."""

POLICY_OUTCOMES = ("route_completion", "crash", "out_of_road", "is_success", "speed_ratio")
"""Policy episode fields a re-run must reproduce."""


def frame(episodes: Iterable[Any]) -> pd.DataFrame:
    """Episode models (or dicts) as a DataFrame, one row each, in order."""
    rows = [e.model_dump() if hasattr(e, "model_dump") else dict(e) for e in episodes]
    return pd.DataFrame(rows)


def _ci(flags: pd.Series) -> list[float]:
    return rate_ci(flags.tolist())["ci95"]


def generator_metrics(episodes: pd.DataFrame, agents: Sequence[str],
                      realism: Mapping[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """The `metrics` of a generator submission: per agent its attack figures, then the plans' figures, and
    `realism` (`realism_metrics` of the given reference figures) where the episodes carry it."""
    per_agent = {}
    for agent in agents:
        mine = episodes[episodes["agent"] == agent]
        attack = rate_ci(mine["attack_success"].tolist())
        per_agent[agent] = {
            "attack_success_rate": attack["value"],
            "attack_success_ci95": attack["ci95"],
            "adversary_crash_rate": float(mine["adversary_crash"].mean()),
            "adversary_crash_ci95": _ci(mine["adversary_crash"]),
            "route_completion": route_completion(list(mine.itertuples())),
            "n": int(len(mine)),
        }
    out = {
        "agents": per_agent,
        "feasible_rate": float(episodes["feasible"].mean()),
        "offroad_rate": float(episodes["offroad"].mean()),
        "vehicles_removed_mean": float(episodes["n_removed"].mean()),
        "gen_time_per_call_s": float(episodes["gen_time_s"].sum() / episodes["rounds"].sum()),
        "gen_time_per_scene_s": float(episodes["gen_time_s"].mean()),
    }
    if "realistic" in episodes and len(episodes) and episodes["realistic"].notna().all():
        flags = episodes["realistic"].astype(bool)
        out["realistic_share"] = {"share": float(flags.mean()), "ci95": _ci(flags), "k": int(flags.sum()),
                                  "n": int(len(flags))}  # fmt: skip
    vru = vru_metrics(episodes, agents)
    if vru is not None:
        out["vru"] = vru
    figures = realism_metrics(episodes, agents, realism)
    return out if figures is None else {**out, "realism": figures}


def vru_metrics(episodes: pd.DataFrame, agents: Sequence[str]) -> dict[str, Any] | None:
    """`metrics.vru`: judged plans per pedestrian / cyclist opponent and per agent the share where the ego hit the
    VRU opponent; None where the episodes carry no opponent type or no opponent is a VRU."""
    if "opponent_type" not in episodes or not len(episodes) or episodes["opponent_type"].isna().any():
        return None
    is_vru = episodes["opponent_type"].isin(VRU_TYPES)
    if not is_vru.any():
        return None
    hits = episodes["adversary_crash"].astype(bool) & is_vru
    counts = episodes.loc[is_vru, "opponent_type"].value_counts()
    per_agent = {}
    for agent in agents:
        mine = hits[episodes["agent"] == agent]
        per_agent[agent] = {"vru_hit_rate": float(mine.mean()), "vru_hit_ci95": _ci(mine), "n": int(len(mine))}
    return {"opponents": {str(t): int(counts[t]) for t in VRU_TYPES if t in counts}, "n_plans": int(len(episodes)),
            "agents": per_agent}  # fmt: skip


def has_realism(episodes: pd.DataFrame) -> bool:
    """Whether every episode row holds every realism field (an entry made since `bench generation` measured them)."""
    return set(REALISM_FIELDS) <= set(episodes.columns) and bool(episodes[list(REALISM_FIELDS)].notna().all(axis=None))


def _share(flags: pd.Series) -> tuple[float | None, list[float] | None]:
    return (float(flags.mean()), _ci(flags)) if len(flags) else (None, None)


def agent_realism(mine: pd.DataFrame, score: float | None) -> dict[str, Any]:
    """One agent's `AgentRealism` from its episodes (`score` given: it needs the reference); the fault shares are
    over the attacks that hit the opponent, as `catbench.bench.realism.fault_shares`."""
    hits = mine[mine["adversary_crash"].astype(bool) & (mine["contact"] != "")]
    signals = mine.loc[mine["red_light"] >= 0, "red_light"]
    at_fault, at_fault_ci = _share(hits["ego_at_fault"].astype(bool))
    avoidable, avoidable_ci = _share(hits["avoidable"].astype(bool))
    return {
        "score": score,
        "adv_other_crash_rate": float(mine["adv_other_crash"].astype(bool).mean()),
        "adv_other_crash_ci95": _ci(mine["adv_other_crash"].astype(bool)),
        "wrong_way_rate": float(mine["wrong_way"].astype(bool).mean()),
        "red_light_rate": float(signals.mean()) if len(signals) else None,
        "n_contacts": int(len(hits)),
        "contacts": {str(c): int(k) for c, k in sorted(hits["contact"].value_counts().items())},
        "ego_at_fault_share": at_fault, "ego_at_fault_ci95": at_fault_ci,
        "avoidable_share": avoidable, "avoidable_ci95": avoidable_ci,
    }  # fmt: skip


def realism_metrics(episodes: pd.DataFrame, agents: Sequence[str],
                    figures: Mapping[str, Any] | None) -> dict[str, Any] | None:  # fmt: skip
    """`metrics.realism`: the reference figures of `figures` (`summary.json`'s `realism` at submit, the entry's own
    at validate) with everything the episodes determine recomputed from them; None without either."""
    if figures is None or not has_realism(episodes):
        return None
    given = figures.get("agents") or {}
    return {
        "horizon": {k: figures["horizon"][k] for k in REFERENCE_FIGURES},
        "played": {k: figures["played"][k] for k in REFERENCE_FIGURES},
        "agents": {a: agent_realism(episodes[episodes["agent"] == a], (given.get(a) or {}).get("score"))
                   for a in agents},
    }  # fmt: skip


def _over_seeds(values: pd.Series) -> dict[str, Any]:
    """{"mean", "std", "per_seed"} of per-seed figures (`values` indexed by seed); std is the sample std over seeds
    (ddof 1, as `catbench.bench.stats.seed_spread`), 0 for one seed (the board then shows the value alone)."""
    per_seed = {str(int(seed)): float(v) for seed, v in values.items()}
    array = values.to_numpy(dtype=float)
    std = float(array.std(ddof=1)) if array.size > 1 else 0.0
    return {"mean": float(array.mean()), "std": std, "per_seed": per_seed}


def policy_setting(episodes: pd.DataFrame) -> dict[str, Any]:
    """One setting's figures: each metric over a seed's episodes (`catbench.bench.metrics`), their mean and std
    over seeds, and the rates' intervals over the pooled episodes."""
    by_seed = episodes.groupby("seed", sort=True)
    seeds = {seed: list(rows.itertuples()) for seed, rows in by_seed}
    completion = pd.Series({s: route_completion(r) for s, r in seeds.items()})
    out: dict[str, Any] = {"route_completion": _over_seeds(completion)}
    for name, column in RATES.items():
        per_seed = pd.Series({s: rate([getattr(e, column) for e in r]) for s, r in seeds.items()})
        out[name] = {**_over_seeds(per_seed), "ci95": _ci(episodes[column])}
    # The ratio of the mean speeds, as `eval`'s summary: a mean of per-episode ratios is dominated by the scenes
    # whose logged SDC barely moves (WOMD has SDCs waiting at lights).
    out["mean_speed_ratio"] = _over_seeds(by_seed["mean_speed"].mean() / by_seed["logged_mean_speed"].mean())
    out["n"] = int(len(episodes))
    return out


def policy_metrics(episodes: pd.DataFrame) -> dict[str, Any]:
    return {setting: policy_setting(episodes[episodes["setting"] == setting]) for setting in SETTINGS}


def differences(claimed: Any, actual: Any, path: str = "$", tol: float = 1e-9) -> list[tuple[str, Any, Any]]:
    """(path, claimed, recomputed) for every leaf where a claimed aggregate disagrees with the recomputed one."""
    if isinstance(actual, Mapping):
        claimed = claimed if isinstance(claimed, Mapping) else {}
        keys = sorted(set(actual) | set(claimed), key=str)
        return [d for k in keys for d in differences(claimed.get(k), actual.get(k), f"{path}.{k}", tol)]
    if isinstance(actual, list | tuple):
        if not isinstance(claimed, list | tuple) or len(claimed) != len(actual):
            return [(path, claimed, actual)]
        return [
            d for i, (c, a) in enumerate(zip(claimed, actual, strict=True)) for d in differences(c, a, f"{path}[{i}]")
        ]
    if isinstance(actual, float) and isinstance(claimed, int | float) and not isinstance(claimed, bool):
        return [] if abs(claimed - actual) <= tol * max(1.0, abs(actual)) else [(path, claimed, actual)]
    return [] if claimed == actual else [(path, claimed, actual)]
