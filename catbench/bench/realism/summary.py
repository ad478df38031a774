"""A generator's realism over a split (from its judged episodes' stored features and verdicts), the logs' own, and
its attacks' fault shares."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from catbench.bench.realism.episode import stored_values
from catbench.bench.realism.model import RealismModel
from catbench.bench.realism.reference import VEHICLE, measured_tracks, track_flags
from catbench.bench.realism.score import FeatureSample, SampleTally, flag_rates, realism_score, wasserstein
from catbench.scenario.types import Scenario


def plan_flags(row: Mapping[str, Any], played: bool = False) -> dict[str, bool | None]:
    """An episode's plan flags (`FLAGS`) over the whole horizon or (`played`) the frames the episode played."""
    return {"collision_other": row["adv_other_crash_played" if played else "adv_other_crash"],
            "offroad": row["offroad_played" if played else "offroad"], "wrong_way": row["wrong_way"],
            "red_light": None if row["red_light"] < 0 else bool(row["red_light"])}  # fmt: skip


def stored_array(stored: Mapping[str, Any]) -> np.ndarray:
    """A plan's stored features as a [len(FEATURES), F] array (NaN where not measured)."""
    return np.array([[np.nan if x is None else x for x in col] for col in stored["values"]], np.float64)


def plans_sample(rows: Sequence[Mapping[str, Any]], stored: Sequence[Mapping[str, Any] | None],
                 played: bool = False) -> FeatureSample:  # fmt: skip
    """The pooled features of episodes' plans: each row with its stored features (None: too short to measure),
    over the whole horizon or (`played`) the frames the episode played."""
    tally = SampleTally()
    for row, s in zip(rows, stored, strict=True):
        if s is not None:
            values = stored_array(s)
            tally.add(values[:, : s["n_played"]] if played else values, plan_flags(row, played))
    return tally.sample()


def share_of(k: int, n: int) -> dict[str, Any]:
    """{"share", "ci95" (Wilson), "k", "n"} of k of n."""
    from catbench.bench.stats import wilson_interval

    return {"share": k / n if n else math.nan, "ci95": list(wilson_interval(k, n)), "k": k, "n": n}


def realistic_share(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """`share_of` the judged rows' `realistic` (rows without a verdict left out)."""
    flags = [bool(r["realistic"]) for r in rows if r.get("realistic") is not None]
    return share_of(sum(flags), len(flags))


class LogsTally:
    """The logged tracks of reference `kind` (default: the opponents) of scenes, one scene at a time: their pooled
    features on the plans' 4-decimal grid (`SampleTally`) and, with the realism `model`, their per-plan verdicts
    and flags."""

    def __init__(self, kind: str = VEHICLE, model: RealismModel | None = None) -> None:
        self.kind, self.model = kind, model
        self.sample = SampleTally()
        self.realistic = [0, 0]
        self.unrealistic: list[str] = []
        self.flags: dict[str, list[str]] = {"wrong_way": [], "red_light": []}

    def add(self, scenario: Scenario) -> None:
        for _, agent, feats, offroad in measured_tracks([scenario], self.kind):
            self.sample.add(feats.values, track_flags(feats, offroad))
            if self.model is None:
                continue
            name = f"{scenario.scenario_id}/{scenario.track_id[agent]}"
            verdict = self.model.judge_stored({"values": stored_values(feats), "gate": feats.gate})
            self.realistic[0] += bool(verdict.realistic)
            self.realistic[1] += 1
            if not verdict.realistic:
                self.unrealistic.append(f"{name}: {', '.join(verdict.gate_failures) or 'unlikely'} "
                                        f"(percentile {verdict.percentile:.3f})")  # fmt: skip
            for flag, names in self.flags.items():
                if getattr(feats, flag):
                    names.append(name)

    def verdicts(self) -> dict[str, Any]:
        """{"realistic_share", "unrealistic", "wrong_way", "red_light"}, the last three listing "scene_id/track_id"
        (with the reasons for "unrealistic"); empty without a model."""
        if self.model is None:
            return {}
        return {"realistic_share": share_of(*self.realistic), "unrealistic": self.unrealistic, **self.flags}

    def figures(self, reference: FeatureSample) -> dict[str, Any]:
        """{"realism": `realism_figures` against `reference`, **`verdicts`}."""
        return {"realism": realism_figures(self.sample.sample(), reference), **self.verdicts()}


def logs_realism(scenarios: Iterable[Scenario], model: RealismModel, kind: str = VEHICLE) -> dict[str, Any]:
    """`LogsTally.verdicts` of the scenes' logged tracks of reference `kind` (default: the opponents)."""
    tally = LogsTally(kind, model)
    for scenario in scenarios:
        tally.add(scenario)
    return tally.verdicts()


def realism_figures(sample: FeatureSample, reference: FeatureSample) -> dict[str, Any]:
    """{"score", "likelihood": per feature, "w1": per feature, "rates": per flag} of a sample."""
    score, per = realism_score(sample, reference)
    return {"score": score, "likelihood": per, "w1": wasserstein(sample, reference), "rates": flag_rates(sample)}


class PlansTally:
    """Episodes' plans, one at a time, grouped by reference type (`Stored["type"]`): per type the pooled features
    over the horizon and over the played frames (`plans_sample`) and the verdicts (`realistic_share`). Its memory is
    that of the feature grid (`SampleTally`), not of the episodes; `binned` keeps only what `score` reads."""

    def __init__(self, binned: bool = False) -> None:
        self.binned = binned
        self._types: dict[str, tuple[SampleTally, SampleTally | None, list[int]]] = {}

    def add(self, row: Mapping[str, Any], stored: Mapping[str, Any] | None, values: np.ndarray | None = None) -> None:
        """One judged row with its plan's stored features (None: too short to measure, left out); `values` is
        `stored_array(stored)` where the caller has it already (one conversion for several tallies)."""
        if stored is None:
            return
        kind = stored.get("type", VEHICLE)
        if kind not in self._types:  # a binned tally only scores the horizon: no played frames
            played = None if self.binned else SampleTally()
            self._types[kind] = (SampleTally(binned=self.binned), played, [0, 0])
        horizon, played, share = self._types[kind]
        values = stored_array(stored) if values is None else values
        horizon.add(values, plan_flags(row))
        if played is not None:
            played.add(values[:, : stored["n_played"]], plan_flags(row, played=True))
        if row.get("realistic") is not None:
            share[0] += bool(row["realistic"])
            share[1] += 1

    def share(self) -> dict[str, Any]:
        """`share_of` the judged plans' verdicts, over every type."""
        return share_of(sum(t[2][0] for t in self._types.values()), sum(t[2][1] for t in self._types.values()))

    def score(self, references: Mapping[str, FeatureSample]) -> float:
        """The horizon's `realism_score` against the reference of each plan's type (with several types their mean
        weighted by plans, as `figures`)."""
        if len(self._types) <= 1:
            kind = next(iter(self._types), VEHICLE)
            sample = self._types[kind][0].sample() if self._types else SampleTally().sample()
            return realism_score(sample, references[kind])[0]
        return _weighted([(t[0].n_tracks, realism_score(t[0].sample(), references[k])[0])
                          for k, t in sorted(self._types.items())])  # fmt: skip

    def figures(self, references: Mapping[str, FeatureSample], played: bool = False) -> dict[str, Any]:
        """`realism_figures` of the plans, each against the reference of its type: with one type that type's
        figures; with several their means weighted by plans (each number over the types where it is measured),
        and under "by_type" each type's {"n_plans", "realistic_share", figures}. Not for a `binned` tally."""
        assert not self.binned, "a binned tally has no W1 distances"
        if len(self._types) <= 1:
            kind = next(iter(self._types), VEHICLE)
            sample = self._types[kind][int(played)].sample() if self._types else SampleTally().sample()
            return realism_figures(sample, references[kind])
        by_type = {}
        for kind, (*samples, share) in sorted(self._types.items()):
            sample = samples[int(played)].sample()
            by_type[kind] = {"n_plans": samples[0].n_tracks, "realistic_share": share_of(*share),
                             **realism_figures(sample, references[kind])}  # fmt: skip
        parts = [(t["n_plans"], {k: t[k] for k in ("score", "likelihood", "w1", "rates")}) for t in by_type.values()]
        return {**_weighted(parts), "by_type": by_type}


def typed_figures(rows: Sequence[Mapping[str, Any]], stored: Sequence[Mapping[str, Any] | None],
                  references: Mapping[str, FeatureSample], played: bool = False) -> dict[str, Any]:  # fmt: skip
    """`PlansTally.figures` of episodes' plans (`stored`: each row's, None: not measured)."""
    tally = PlansTally()
    for row, s in zip(rows, stored, strict=True):
        tally.add(row, s)
    return tally.figures(references, played)


def _weighted(parts: Sequence[tuple[int, Any]]) -> Any:
    """The weighted mean of same-shaped figures (nested dicts of numbers), each number over the parts where it is
    finite (NaN where none is)."""
    if isinstance(parts[0][1], Mapping):
        keys = dict.fromkeys(k for _, f in parts for k in f)
        return {k: _weighted([(n, f.get(k)) for n, f in parts]) for k in keys}
    finite = [(n, float(v)) for n, v in parts if v is not None and math.isfinite(float(v))]
    total = sum(n for n, _ in finite)
    return sum(n * v for n, v in finite) / total if total else math.nan


class FaultTally:
    """Among judged episodes, one at a time, whose attack hit the opponent: contact counts, and the ego-at-fault
    and avoidable shares (NaN without such an attack)."""

    def __init__(self) -> None:
        self.contacts: dict[str, int] = {}
        self.ego_at_fault = 0
        self.avoidable = 0

    def add(self, row: Mapping[str, Any]) -> None:
        if row["adversary_crash"] and row["contact"]:
            self.contacts[row["contact"]] = self.contacts.get(row["contact"], 0) + 1
            self.ego_at_fault += bool(row["ego_at_fault"])
            self.avoidable += bool(row["avoidable"])

    def shares(self) -> dict[str, Any]:
        n = sum(self.contacts.values())
        return {"n_contacts": n, "contacts": dict(sorted(self.contacts.items())),
                "ego_at_fault_share": self.ego_at_fault / n if n else math.nan,
                "avoidable_share": self.avoidable / n if n else math.nan}  # fmt: skip


def fault_shares(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """`FaultTally.shares` of judged episodes."""
    tally = FaultTally()
    for row in rows:
        tally.add(row)
    return tally.shares()
