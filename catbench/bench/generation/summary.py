"""The `summary.json` figures of a run's records, and the JSON clean-up every result file gets."""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from catbench.bench.generation.config import GenerationConfig
from catbench.bench.realism.summary import stored_array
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


def logs_figures(bank: Bank, scenario_ids: Iterable[str], references: Mapping[str, Any],
                 models: Mapping[str, Any]) -> dict[str, Any]:  # fmt: skip
    """The Logs row, from one pass over the scenes (each loaded once, none held): the logged opponent futures'
    {"feasible_rate", "offroad_rate", "n"}, their realism against the vehicle reference (`LogsTally.figures`) and
    its ceiling, and for each VRU type of `references` the split's logged tracks of that type (`vru.<type>`)."""
    from catbench.adversary.plausibility import logged_plausibility, rates
    from catbench.bench.realism import VEHICLE, LogsTally
    from catbench.bench.realism.score import ceiling

    tallies = {kind: LogsTally(kind, models.get(kind)) for kind in references}
    plausibility = []
    for sid in scenario_ids:
        scenario = bank.load(sid)
        measured = logged_plausibility(scenario)
        if measured is not None:
            plausibility.append(measured)
        for tally in tallies.values():
            tally.add(scenario)
    vehicle = tallies.pop(VEHICLE).figures(references[VEHICLE])
    logs = {**rates(plausibility), "realism": vehicle.pop("realism"),
            "realism_ceiling": ceiling(references[VEHICLE]), **vehicle}  # fmt: skip
    if tallies:
        logs["vru"] = {kind: tally.figures(references[kind]) for kind, tally in sorted(tallies.items())}
    return logs


def judge_plan(record: Mapping[str, Any], models: Mapping[str, Any]) -> dict[str, Any]:
    """The record with `catbench.bench.realism.VERDICT_COLUMNS` on every row, from its unit's stored plan features
    and the realism model of the plan's reference type (`models`; None without that model or stored features, and
    on earlier rounds' rows)."""
    stored = record.get("realism")
    model = models.get(stored.get("type", "vehicle")) if stored else None
    verdict = model.judge_stored(stored) if model is not None and "gate" in stored else None
    judged = {"realistic": None, "realism_percentile": None} if verdict is None else {
        "realistic": bool(verdict.realistic), "realism_percentile": round(verdict.percentile, 4)}  # fmt: skip
    none = dict.fromkeys(judged)
    return {**record, "rows": [{**row, **(judged if row["final"] else none)} for row in record["rows"]]}


class _AgentTally:
    """One (method, agent)'s final episodes: the counts of its rates and its route completions."""

    def __init__(self) -> None:
        self.n = self.attack = self.adversary_crash = self.crash_object = 0
        self.route = array("d")

    def add(self, row: Mapping[str, Any]) -> None:
        from catbench.bench.metrics import attack_success
        from catbench.episode import EpisodeRow

        episode = EpisodeRow.from_record(row)
        self.n += 1
        self.attack += attack_success(episode)
        self.adversary_crash += bool(row["adversary_crash"])
        self.crash_object += bool(episode.crash_object)
        self.route.append(float(episode.route_completion))

    def figures(self) -> dict[str, Any]:
        from catbench.bench.metrics import count_ci

        attack = count_ci(self.attack, self.n)
        return {"attack_success_rate": attack["value"], "attack_success_ci95": attack["ci95"],
                "adversary_crash_rate": _ratio(self.adversary_crash, self.n),
                "crash_object_rate": _ratio(self.crash_object, self.n), "n": self.n,
                "route_completion": float(np.mean(self.route)) if self.n else math.nan}  # fmt: skip


def _ratio(k: int, n: int) -> float:
    return k / n if n else math.nan


class _MethodTally:
    """One method's records, one at a time: its generate calls' times, its final plans' rates, per agent the
    `_AgentTally` and, with the realism references, its plans' realism (`PlansTally`) and fault shares."""

    FINAL = ("feasible", "offroad", "offroad_played", "fallback")

    def __init__(self, agents: Sequence[str], realism: bool) -> None:
        from catbench.bench.realism import FaultTally, PlansTally

        self.times = {"gen_time_s": array("d"), "gen_cpu_s": array("d")}
        self.per_unit, self.removed = array("d"), array("d")
        self.final = dict.fromkeys(self.FINAL, 0)
        self.skipped: set[str] = set()
        self.agents = {a: _AgentTally() for a in agents}
        self.realism = {a: (PlansTally(binned=True), FaultTally()) for a in agents} if realism else None
        self.pooled = PlansTally() if realism else None

    def add(self, record: Mapping[str, Any]) -> None:
        if record["error"]:
            self.skipped.add(f"{record['scene_id']}/{record['agent']}: {record['error']}")
        if record["rows"]:
            self.per_unit.append(sum(row["gen_time_s"] for row in record["rows"]))
        for row in record["rows"]:
            for key, values in self.times.items():
                values.append(row[key])
            if not row["final"]:
                continue
            self.removed.append(row["n_removed"])
            for key in self.FINAL:
                self.final[key] += bool(row[key])
            self.agents[row["agent"]].add(row)
            if self.realism is not None:
                plans, faults = self.realism[row["agent"]]
                stored = record.get("realism")
                values = None if stored is None else stored_array(stored)
                plans.add(row, stored, values)
                self.pooled.add(row, stored, values)
                faults.add(row)

    def figures(self, references: Mapping[str, Any] | None) -> dict[str, Any]:
        from catbench.bench.stats import describe

        n_final = len(self.removed)
        out = {
            "gen_time_s": describe(self.times["gen_time_s"]), "gen_time_per_scene_s": describe(self.per_unit),
            "gen_cpu_s": describe(self.times["gen_cpu_s"]), "n_generate_calls": len(self.times["gen_time_s"]),
            **{f"{key}_rate": _ratio(self.final[key], n_final) for key in self.FINAL},
            "vehicles_removed_mean": float(np.mean(self.removed)) if n_final else math.nan,
            "skipped": sorted(self.skipped), "agents": {a: t.figures() for a, t in self.agents.items()},
        }  # fmt: skip
        if references is not None and self.pooled is not None:
            out["realism"] = self._realism(references)
            out["realistic_share"] = out["realism"]["realistic_share"]
        return out

    def _realism(self, references: Mapping[str, Any]) -> dict[str, Any]:
        """The plans' realism (whole horizon, and the played frames), each against the reference sample of its
        type, pooled over the agents and per agent, with each agent's fault shares (`catbench.bench.realism`)."""
        out = {"realistic_share": self.pooled.share(), "horizon": self.pooled.figures(references),
               "played": self.pooled.figures(references, played=True), "agents": {}}  # fmt: skip
        for agent, (plans, faults) in self.realism.items():
            out["agents"][agent] = {"score": plans.score(references),
                                    "realistic_share": plans.share()["share"], **faults.shares()}  # fmt: skip
        return out


class GenerationTally:
    """The `summary.json` figures of a run's judged records (`judge_plan`), added one at a time, so that a run of
    any size is summarised in the memory of its counts: per record a few numbers (the generate times, whose median
    needs them) and the realism tallies' feature grid, never the records."""

    def __init__(self, config: GenerationConfig, references: Mapping[str, Any] | None = None) -> None:
        self.config, self.references = config, references
        self.methods = {m: _MethodTally(config.agents, references is not None) for m in config.methods}

    def add(self, record: Mapping[str, Any]) -> None:
        """One judged record; records of other methods or agents are left out."""
        if record["method"] in self.methods and record["agent"] in self.config.agents:
            self.methods[record["method"]].add(record)

    def summary(self, n_scenes: int, logs: Mapping[str, Any]) -> dict[str, Any]:
        """The `summary.json` contract: per method its plans' figures and per agent its attack success
        (`catbench.bench.metrics`); with the reference samples per type (`catbench.bench.realism.reference_sample`)
        also each method's `realism`."""
        methods = {m: {"label": self.config.spec(m).label, **t.figures(self.references)}
                   for m, t in self.methods.items()}  # fmt: skip
        return nan_to_none({"split": self.config.split, "n_scenes": int(n_scenes), "seed": int(self.config.seed),
                            "logs": dict(logs), "methods": methods})  # fmt: skip


def generation_summary(
    records: Iterable[Mapping[str, Any]],
    config: GenerationConfig,
    n_scenes: int,
    logs: Mapping[str, Any],
    references: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """`GenerationTally.summary` of judged records."""
    tally = GenerationTally(config, references)
    for record in records:
        tally.add(record)
    return tally.summary(n_scenes, logs)
