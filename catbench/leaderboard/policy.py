"""The policy track: submissions from `python -m catbench eval` output, and their re-run.

One `eval --out DIR` folder is one seed; `submit --results DIR1 --results DIR2 ...` merges the seeds of one policy
(the same policy file or registered agent, bank and split) into one submission. For a `bench training` sweep, a
pipeline's submission is the `eval` of each run's final `runs/<pipeline>-s<seed>/policy.zip` with `--seed <seed>`
(the sweep's own evaluations keep summaries, not episodes). A policy file must lie inside the repository (an
actor-only copy, `leaderboard export-actor`, is what `eval` needs); `path: null` marks a seed whose file is not
shipped. `verify` re-evaluates every seed whose file is there with `catbench.bench.evaluate.evaluate` (the code of
`eval`) and names the seeds it skipped; a registered agent is re-run only with the weight files the entry pins.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from catbench import __version__
from catbench.bench.episodes import load_episodes
from catbench.bench.metrics import RATES
from catbench.errors import CatbenchError
from catbench.leaderboard import aggregate
from catbench.leaderboard.common import (
    VerifyReport,
    compare,
    environment,
    pick,
    rate_check,
    read_json,
    utc_now,
)
from catbench.leaderboard.schema import (
    POLICY_FILES,
    SCHEMA_VERSION,
    SETTINGS,
    SUBMISSION,
    PolicyEpisode,
    PolicySubmission,
)
from catbench.scenario.bank import Bank

EVAL_PROTOCOL = (
    "catbench eval: every test scene with logged traffic (log_replay), then against CAT (N = 1) generated against "
    "the trajectory the policy just drove there (safety_critical); crash = vehicle or VRU crash"
)


def is_eval_output(results: Path) -> bool:
    path = results / "summary.json"
    try:
        return path.is_file() and "settings" in json.loads(path.read_text())
    except json.JSONDecodeError:
        return False


def _relative(path: str) -> str:
    """A policy path relative to the checkout when it lies inside it (so the submission works in any clone)."""
    checkout = Path(__file__).resolve().parents[2]
    resolved = Path(path).resolve()
    return str(resolved.relative_to(checkout)) if resolved.is_relative_to(checkout) else str(path)


def _policy_file(results: Path, summary: Mapping[str, Any]) -> dict[str, Any]:
    """The entry's file for one seed: the actor-only export beside the run's record (`leaderboard export-actor`,
    its `actor.json` naming the evaluated policy's sha256) when there is one, else the evaluated policy's path (one
    outside the checkout is refused by `validate`: export its actor beside the record); no path where that file no
    longer exists (the seed cannot be re-run, and `verify` says so)."""
    record = Path(results).parent / "actor.json"
    if record.is_file():
        actor = read_json(record)
        if actor.get("source_sha256") == summary["policy_sha256"] and (record.parent / actor["actor"]).is_file():
            return {"path": _relative(str(record.parent / actor["actor"])), "sha256": actor["actor_sha256"]}
    path = _relative(summary["policy"])
    lost = Path(path).is_absolute() and not Path(path).is_file()  # kept outside the checkout: `validate` refuses it
    return {"path": None if lost else path, "sha256": summary["policy_sha256"]}


def _episodes(results: Path, seed: int) -> pd.DataFrame:
    table = load_episodes(results)
    if set(table["seed"]) != {seed}:
        raise CatbenchError(f"{results}/episodes.csv: seeds {sorted(set(table['seed']))}, summary.json says {seed}")
    return table[list(PolicyEpisode.model_fields)]  # a NaN speed ratio becomes null in JSON


def policy_submission(results: Sequence[Path], name: str, fields: Mapping[str, Any]) -> PolicySubmission:
    """One policy submission from one `eval` output folder per seed."""

    summaries = [read_json(r / "summary.json") for r in results]
    first = summaries[0]
    for key in ("agent", "bank_sha256", "split", "n_scenes"):  # a policy file per seed may differ (the sweep's runs)
        values = {json.dumps(s.get(key)) for s in summaries}
        if len(values) > 1:
            raise CatbenchError(f"--results: the folders disagree on {key!r} ({', '.join(sorted(values))})")
    seeds = [int(s["seed"]) for s in summaries]
    if len(set(seeds)) != len(seeds):
        raise CatbenchError(f"--results: seeds {seeds} repeat; one folder per seed")
    episodes = pd.concat([_episodes(r, s) for r, s in zip(results, seeds, strict=True)], ignore_index=True)
    if first.get("agent"):
        from catbench.leaderboard.trust import agent_weights

        params: dict[str, Any] = {"agent": first["agent"]}
        artifacts = {"path": None, "url": None, "sha256": None, "weights_sha256": agent_weights(first["agent"])}
    else:
        files = {str(s["seed"]): _policy_file(r, s) for r, s in zip(results, summaries, strict=True)}
        params = {"policy_files": files}
        shown = next((files[str(k)] for k in seeds if files[str(k)]["path"] is not None), files[str(seeds[0])])
        artifacts = {"path": shown["path"], "url": None, "sha256": shown["sha256"],
                     "weights_sha256": {}}
    record = {
        "schema_version": SCHEMA_VERSION,
        "track": "policy",
        "method": {"name": name, "description": fields.get("description") or (first.get("agent") or name),
                   "authors": list(fields.get("authors") or []), "url": fields.get("url"), "parameters": params,
                   "num_parameters": None},  # fmt: skip
        "benchmark": {"bank_sha256": first["bank_sha256"], "split": first["split"], "n_scenarios": first["n_scenes"],
                      "catbench_version": first.get("catbench_version", __version__), "protocol": EVAL_PROTOCOL},
        "seeds": seeds,
        "metrics": aggregate.policy_metrics(episodes),
        "episodes": json.loads(episodes.to_json(orient="records")),
        "artifacts": artifacts,
        "environment": environment(),
        "code": {"git_sha": first.get("git_sha"), "dirty": first.get("git_dirty")},
        "created_utc": utc_now(),
        "status": "self-reported",
        "verification": None,
    }  # fmt: skip
    return SUBMISSION.validate_json(json.dumps(record))


def is_sweep_output(results: Path) -> bool:
    return (results / "sweep.json").is_file() and (results / "runs").is_dir()


def sweep_submissions(
    results: Path, name: str, fields: Mapping[str, Any], only: str | None = None
) -> list[PolicySubmission]:
    """One policy submission per pipeline of a `bench training` folder (or for the pipeline `only`), from its
    finished runs' final evaluations (`runs/<pipeline>-s<seed>/eval/`); `name` and a given description may hold
    "{pipeline}". Unfinished runs are left out and listed."""
    finished: dict[str, list[Path]] = {}
    for run in sorted(p for p in (results / "runs").iterdir() if p.is_dir()):  # runs/ also holds MODEL_CARD.md
        pipeline, _, seed = run.name.rpartition("-s")
        if (run / "done.json").is_file() and is_eval_output(run / "eval") and pipeline and seed.isdigit():
            finished.setdefault(pipeline, []).append(run / "eval")
        else:
            print(f"{run}: not finished (no done.json and eval/ yet), left out", file=sys.stderr)
    if not finished:
        raise CatbenchError(f"{results}: no finished run (runs/*/done.json with runs/*/eval/)")
    finished = {p: finished[p] for p in pick(list(finished), only, "finished pipeline", results)}
    if len(finished) > 1 and "{pipeline}" not in name:
        raise ValueError(f"--name: {results} holds {len(finished)} pipelines ({', '.join(finished)}); "
                         "put {pipeline} in it, or pick one with --method")  # fmt: skip
    steps = json.loads((results / "sweep.json").read_text()).get("steps")
    out = []
    for pipeline, folders in finished.items():
        default = f"TD3 trained by the {pipeline} pipeline, {steps} env steps (bench training)"
        described = fields.get("description") or default
        mine = {**fields, "description": described.replace("{pipeline}", pipeline)}
        out.append(policy_submission(folders, name.format(pipeline=pipeline), mine))
    return out


def _agents(sub: PolicySubmission) -> tuple[dict[int, Any], list[str]]:
    """The agent of each seed that can be re-run, and why each other seed cannot: the registered agent (its
    weight files as the entry pins them), or the seed's shipped policy file (path and sha256 checked by
    `validate`)."""
    from catbench.agents import get_agent
    from catbench.agents.rl import TD3Agent
    from catbench.leaderboard.trust import agent_weights, repo_path

    params = sub.method.parameters
    if isinstance(params.get("agent"), str):
        mine = agent_weights(params["agent"])
        if mine != dict(sub.artifacts.weights_sha256):
            raise CatbenchError(f"$.artifacts.weights_sha256: {dict(sub.artifacts.weights_sha256)}, this checkout's "
                                f"{params['agent']!r} loads {mine}")  # fmt: skip
        return {seed: get_agent(params["agent"]) for seed in sub.seeds}, []
    files = POLICY_FILES.validate_python(params.get("policy_files"))
    agents, skipped = {}, []
    for seed in sub.seeds:
        entry = files[str(seed)]
        if entry.path is None:
            skipped.append(f"seed {seed}: its policy file (sha256 {entry.sha256[:12]}…) is not shipped")
        else:
            agents[seed] = TD3Agent(repo_path(entry.path, f"$.method.parameters.policy_files.{seed}.path"))
    return agents, skipped


def verify_policy(sub: PolicySubmission, bank: Bank, limit: int | None, file: Path,
                  scenario_ids: Sequence[str] | None = None):  # fmt: skip
    """Re-evaluate every seed that can be re-run (the first `limit` scenes, or `scenario_ids`: an episode's seeds
    do not depend on which scenes run beside it) and compare episode by episode."""
    from catbench.bench.evaluate import evaluate, write_outputs

    agents, skipped = _agents(sub)
    if not agents:
        raise CatbenchError(f"{file}: no seed can be re-run ({'; '.join(skipped)})")
    started = time.perf_counter()
    frames = []
    for seed, agent in agents.items():
        result = evaluate(agent, bank, sub.benchmark.split, seed=seed, limit=limit, scenario_ids=scenario_ids)
        with tempfile.TemporaryDirectory(prefix="catbench-verify-") as tmp:
            write_outputs(result, tmp, {})  # the same CSV rounding as the submitted episodes
            frames.append(_episodes(Path(tmp), seed))
    rerun = pd.concat(frames, ignore_index=True)
    claimed = aggregate.frame(sub.episodes)
    scenes = set(scenario_ids) if scenario_ids is not None else set(bank.ids(sub.benchmark.split)[: limit or None])
    claimed = claimed[claimed["scenario_id"].isin(scenes) & claimed["seed"].isin(set(agents))]
    differing, drifted = compare(claimed, rerun, ("scenario_id", "seed", "setting"), aggregate.POLICY_OUTCOMES)
    checks = [
        rate_check(f"{name} ({setting})", claimed.loc[claimed["setting"] == setting, column],
                    rerun.loc[rerun["setting"] == setting, column])
        for setting in SETTINGS for name, column in RATES.items()
    ]  # fmt: skip
    n = max(len(claimed), len(rerun))
    return VerifyReport(file, n, n - len(differing), differing, checks, time.perf_counter() - started,
                        seeds=list(agents), skipped=skipped, drifted=drifted)  # fmt: skip
