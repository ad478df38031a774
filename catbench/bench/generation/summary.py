"""The `summary.json` figures of a run's records, and the JSON clean-up every result file gets."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from catbench.bench.generation.config import GenerationConfig
from catbench.scenario.bank import Bank


def json_safe(value: Any) -> Any:
    """Options as JSON: plain values as they are, anything else (e.g. a prior object) by its type name."""
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return f"<{type(value).__module__}.{type(value).__qualname__}>"


def nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [nan_to_none(v) for v in value]
    return value


def logs_plausibility(bank: Bank, scenario_ids: Iterable[str]) -> dict[str, Any]:
    """{"feasible_rate", "offroad_rate", "n"} of the logged opponent futures of the scenes (the Logs row)."""
    from catbench.adversary.plausibility import logged_plausibility, rates

    records = [p for p in (logged_plausibility(bank.load(s)) for s in scenario_ids) if p is not None]
    return rates(records)


def judge_plans(records: Sequence[Mapping[str, Any]], models: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The records with `catbench.bench.realism.VERDICT_COLUMNS` on every row, from its unit's stored plan features
    and the realism model of the plan's reference type (`models`; None without that model or stored features, and
    on earlier rounds' rows)."""
    out = []
    for record in records:
        stored = record.get("realism")
        model = models.get(stored.get("type", "vehicle")) if stored else None
        verdict = model.judge_stored(stored) if model is not None and "gate" in stored else None
        judged = {"realistic": None, "realism_percentile": None} if verdict is None else {
            "realistic": bool(verdict.realistic), "realism_percentile": round(verdict.percentile, 4)}  # fmt: skip
        none = dict.fromkeys(judged)
        out.append({**record, "rows": [{**row, **(judged if row["final"] else none)} for row in record["rows"]]})
    return out


def method_realism(mine: Sequence[Mapping[str, Any]], agents: Sequence[str], references) -> dict[str, Any]:
    """A method's realism over its judged plans (whole horizon, and the played frames), each against the reference
    sample of its type (`references`), pooled over the agents and per agent, with each agent's fault shares
    (`catbench.bench.realism`)."""
    from catbench.bench.realism import fault_shares, realistic_share, typed_figures

    def judged(units):
        pairs = [(row, r.get("realism")) for r in units for row in r["rows"] if row["final"]]
        return [p[0] for p in pairs], [p[1] for p in pairs]

    rows, stored = judged(mine)
    out = {"realistic_share": realistic_share(rows), "horizon": typed_figures(rows, stored, references),
           "played": typed_figures(rows, stored, references, played=True), "agents": {}}  # fmt: skip
    for agent in agents:
        a_rows, a_stored = judged([r for r in mine if r["agent"] == agent])
        score = typed_figures(a_rows, a_stored, references)["score"]
        out["agents"][agent] = {"score": score, "realistic_share": realistic_share(a_rows)["share"],
                                **fault_shares(a_rows)}  # fmt: skip
    return out


def generation_summary(
    records: Sequence[Mapping[str, Any]],
    config: GenerationConfig,
    n_scenes: int,
    logs: Mapping[str, Any],
    references: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The `summary.json` contract: per method its plans' figures and per agent its attack success
    (`catbench.bench.metrics`); with the
    reference samples per type (`catbench.bench.realism.reference_sample`) also each method's `realism`."""
    from catbench.bench.metrics import attack_success, object_crash_rate, rate_ci, route_completion
    from catbench.bench.stats import describe, rate
    from catbench.episode import from_records

    methods: dict[str, Any] = {}
    for method in config.methods:
        mine = [r for r in records if r["method"] == method and r["agent"] in config.agents]
        rows = [row for r in mine for row in r["rows"]]
        final = [row for row in rows if row["final"]]
        per_unit = [sum(row["gen_time_s"] for row in r["rows"]) for r in mine if r["rows"]]
        agents = {}
        for agent in config.agents:
            fa = [row for row in final if row["agent"] == agent]
            episodes = from_records(fa)
            attack = rate_ci([attack_success(e) for e in episodes])
            agents[agent] = {
                "attack_success_rate": attack["value"],
                "attack_success_ci95": attack["ci95"],
                "adversary_crash_rate": rate([row["adversary_crash"] for row in fa]),
                "crash_object_rate": object_crash_rate(episodes),
                "n": len(fa),
                "route_completion": route_completion(episodes),
            }
        methods[method] = {
            "label": config.spec(method).label,
            "gen_time_s": describe([row["gen_time_s"] for row in rows]),
            "gen_time_per_scene_s": describe(per_unit),
            "gen_cpu_s": describe([row["gen_cpu_s"] for row in rows]),
            "n_generate_calls": len(rows),
            "feasible_rate": rate([row["feasible"] for row in final]),
            "offroad_rate": rate([row["offroad"] for row in final]),
            "offroad_played_rate": rate([row["offroad_played"] for row in final]),
            "vehicles_removed_mean": float(np.mean([row["n_removed"] for row in final])) if final else math.nan,
            "fallback_rate": rate([row["fallback"] for row in final]),
            "skipped": sorted({f"{r['scene_id']}/{r['agent']}: {r['error']}" for r in mine if r["error"]}),
            "agents": agents,
        }
        if references is not None:
            methods[method]["realism"] = method_realism(mine, config.agents, references)
            methods[method]["realistic_share"] = methods[method]["realism"]["realistic_share"]
    return nan_to_none(
        {
            "split": config.split,
            "n_scenes": int(n_scenes),
            "seed": int(config.seed),
            "logs": dict(logs),
            "methods": methods,
        }
    )
