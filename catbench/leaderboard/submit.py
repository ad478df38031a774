"""Build submissions from a benchmark's output folder (`leaderboard submit`).

`bench generation` output (`run.json`, `summary.json`, `episodes.csv`) gives one generator submission per method:
its judged (final-round) episode per (scene, agent), the method's full generator options and the weight files' sha256
from `run.json`, and the aggregates recomputed from those episodes (`catbench.leaderboard.aggregate`), checked
against the folder's own `summary.json` so that a submission never disagrees with the run it came from. A run that
measured realism (run format 3) adds the episodes' realism fields and `metrics.realism`: the reference figures
(score, likelihoods, W1) from `summary.json`, the rest recomputed from the episodes and checked against it too.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from catbench import __version__
from catbench.bench.episodes import load_episodes
from catbench.errors import CatbenchError
from catbench.leaderboard import aggregate
from catbench.leaderboard.common import environment, pick, read_json, utc_now
from catbench.leaderboard.policy import is_eval_output, is_sweep_output
from catbench.leaderboard.schema import (
    REALISM_FIELDS,
    SCHEMA_VERSION,
    SUBMISSION,
    GeneratorEpisode,
    GeneratorSubmission,
)

GENERATION_PROTOCOL = (
    "catbench generation benchmark: per test scene and reference agent, the agent's logged rollout starts the "
    "scene's ego buffer; the method generates (cat5: 5 rounds) and the agent drives the generated scene; attack "
    "success = any ego crash at frame >= 11"
)


def detect_track(results: Path) -> str:
    """The track of a results folder: "generator" for `bench generation` output (its `run.json` says so),
    "policy" for `eval` or `bench training` output."""
    run = results / "run.json"
    if run.is_file() and read_json(run).get("format", "").startswith("catbench-generation/"):
        return "generator"
    if is_eval_output(results) or is_sweep_output(results):
        return "policy"
    raise CatbenchError(f"{results}: not the output of `bench generation`, `eval` or `bench training`")


def generator_episodes(table: pd.DataFrame, method: str, agents: Sequence[str], seed: int) -> pd.DataFrame:
    """A method's judged episode per (scene, agent), with its round count and summed generation time (and its
    realism fields where the run has them)."""
    mine = table[table["method"] == method]
    units = mine.groupby(["scene_index", "agent"], sort=False)
    totals = units.agg(rounds=("round", "size"), gen_time_s=("gen_time_s", "sum")).reset_index()
    final = mine[mine["final"]].drop(columns=["gen_time_s"]).merge(totals, on=["scene_index", "agent"])
    final["seed"] = seed
    rank = {a: i for i, a in enumerate(agents)}
    final = final.assign(_rank=final["agent"].map(rank)).sort_values(["scene_index", "_rank"], kind="stable")
    measured = set(REALISM_FIELDS) <= set(final.columns)
    fields = [f for f in GeneratorEpisode.model_fields if (measured or f not in REALISM_FIELDS)
              and (f not in ("realistic", "opponent_type") or f in final.columns)]  # fmt: skip
    return final[fields].reset_index(drop=True)


def _records(episodes: pd.DataFrame) -> list[dict[str, Any]]:
    """Rows as JSON-ready dicts (numpy scalars to Python ones)."""
    return json.loads(episodes.to_json(orient="records"))


def _check_against_summary(metrics: Mapping[str, Any], summary_method: Mapping[str, Any], where: str) -> None:
    for agent, figures in metrics["agents"].items():
        theirs = summary_method["agents"][agent]
        if figures["n"] != theirs["n"] or abs(figures["attack_success_rate"] - theirs["attack_success_rate"]) > 1e-9:
            raise CatbenchError(f"{where}: episodes.csv and summary.json disagree on {agent}'s attack success")
    realism = metrics.get("realism")
    for agent, figures in (realism["agents"] if realism else {}).items():
        theirs = summary_method["realism"]["agents"][agent]
        keys = ("n_contacts", "contacts", "ego_at_fault_share", "avoidable_share")
        if aggregate.differences({k: theirs[k] for k in keys}, {k: figures[k] for k in keys}):
            raise CatbenchError(f"{where}: episodes.csv and summary.json disagree on {agent}'s fault shares")


def generator_submissions(
    results: Path, name: str, fields: Mapping[str, Any], only: str | None = None
) -> list[GeneratorSubmission]:
    """One submission per method in a `bench generation` folder, or for the method `only`; `name` may hold
    "{method}" (needed for several).

    `fields` gives `description`, `authors`, `url` (None: the method's Table-1 label, [], None)."""
    run, summary = read_json(results / "run.json"), read_json(results / "summary.json")
    table = load_episodes(results)
    methods = pick(list(summary["methods"]), only, "method", results)
    if len(methods) > 1 and "{method}" not in name:
        raise ValueError(f"--name: {results} holds {len(methods)} methods ({', '.join(methods)}); put {{method}} in "
                         "it, or pick one with --method")  # fmt: skip
    agents = list(summary["provenance"]["agents"])
    seed = int(summary["seed"])
    out = []
    for method in methods:
        episodes = generator_episodes(table, method, agents, seed)
        metrics = aggregate.generator_metrics(episodes, agents, summary["methods"][method].get("realism"))
        _check_against_summary(metrics, summary["methods"][method], f"{results} ({method})")
        prov = summary["provenance"]
        record = {
            "schema_version": SCHEMA_VERSION,
            "track": "generator",
            "method": {
                "name": name.format(method=method),
                "description": fields.get("description") or summary["methods"][method]["label"],
                "authors": list(fields.get("authors") or []),
                "url": fields.get("url"),
                "parameters": {"method": method, "agents": agents, **run["methods"][method]},
                "num_parameters": None,
            },
            "benchmark": {
                "bank_sha256": summary["bank_sha256"],
                "split": summary["split"],
                "n_scenarios": int(summary["n_scenes"]),
                "catbench_version": prov.get("catbench_version", __version__),
                "protocol": GENERATION_PROTOCOL,
            },
            "seeds": [seed],
            "metrics": metrics,
            "episodes": _records(episodes),
            "artifacts": {"path": None, "url": None, "sha256": None, "weights_sha256": dict(run.get("weights", {}))},
            "environment": environment(),
            "code": {"git_sha": prov.get("git_sha"), "dirty": prov.get("git_dirty")},
            "created_utc": utc_now(),
            "status": "self-reported",
            "verification": None,
        }
        out.append(SUBMISSION.validate_json(json.dumps(record)))
    return out
