"""`leaderboard verify`: re-run a submission on the bank it names and compare it episode by episode.

catbench's episodes are deterministic on a CPU (seeds from `SeedSequence`, one torch thread), so a re-run with the
submission's seeds should give the same episodes. Across CPUs a float difference can flip a borderline episode
(measured: 1 of the 2,940 Table-1 episodes differed between two machines), so a re-run *agrees* when
- at least 99 % of its episodes are identical in every outcome field (`aggregate.GENERATOR_OUTCOMES`; wall times
  are not outcomes; an episode whose discrete outcomes all agree and whose floats drifted by at most
  `DRIFT_TOLERANCE` counts as identical and is listed apart), and
- every binary aggregate of the re-run (per agent: attack success, adversary crash and, in an entry with realism,
  the adversary's crashes with other traffic; the plans' feasible and off-road rates) lies inside the submission's
  own Wilson 95 % interval over the same episodes, and
- the generation time per call (the board's "Time / call", a wall time) is within `TIME_FACTOR` of the re-run's,
  and
- in an entry with realism, on a re-run of the whole split, each figure that needs the train split's reference
  (`metrics.realism`'s scores, likelihoods and W1 distances, which `validate` cannot recompute) lies within
  `REALISM_TOLERANCE` of the re-run's (a partial re-run pools other plans, so it says they were not compared)
(`catbench.leaderboard.common`; floats within `FLOAT_TOLERANCE`; the realism episode fields are outcomes too).
With `--limit N` only the first N scenes of the split are re-run and compared; `--write` marks an agreeing file
`verified` with a `verification` record that states what was re-run (scenes, seeds, commit, weights) and holds the
digest of the entry's content (`catbench.leaderboard.digest`).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from catbench.errors import CatbenchError
from catbench.leaderboard import aggregate
from catbench.leaderboard.checks import check_submission, parse
from catbench.leaderboard.common import AggregateCheck, VerifyReport, compare, environment, rate_check, utc_now
from catbench.leaderboard.digest import Submission, digest, pinned_weights
from catbench.leaderboard.policy import verify_policy
from catbench.leaderboard.schema import REALISM_FIELDS, GeneratorSubmission, Verification, dump
from catbench.leaderboard.submit import generator_episodes
from catbench.scenario.bank import Bank


def generator_spec(params: dict[str, Any]):
    """The submission's method as a `MethodSpec`: a benchmark method checked against this checkout's options, or
    a registered generator (built in or an installed plug-in) with the submitted options. Registered names only:
    nothing the entry names is imported."""
    from catbench.adversary.registry import GENERATORS
    from catbench.bench.generation import METHODS, MethodSpec

    name, generator = params.get("method"), params.get("generator")
    if not isinstance(name, str) or not name or not isinstance(generator, str) or not generator:
        raise CatbenchError("$.method.parameters: needs 'method' and 'generator' to re-run")
    if generator not in GENERATORS:
        raise CatbenchError(f"$.method.parameters.generator: {generator!r} is not a registered generator here "
                            f"({', '.join(GENERATORS)}); install its plug-in (docs/extending.md)")  # fmt: skip
    options = dict(params.get("options") or {})
    rounds = int(params.get("rounds", 1))
    return METHODS.get(name) or MethodSpec(name, generator, options, rounds, name), name not in METHODS


def check_parameters(sub: GeneratorSubmission, config) -> None:
    """Refuse a re-run that would not run what was submitted: other options or other weight files."""
    from catbench.bench.generation import generator_options, weight_digests

    method = config.methods[0]
    try:
        mine = generator_options(config)[method]
    except TypeError as err:  # an option the registered generator does not take
        raise CatbenchError(f"$.method.parameters.options: {err}") from None
    theirs = {k: sub.method.parameters.get(k) for k in ("generator", "rounds", "options")}
    if mine != theirs:
        raise CatbenchError(f"$.method.parameters: this checkout runs {method!r} as {mine}, the submission {theirs}")
    for name, loaded in weight_digests(config).items():
        claimed = sub.artifacts.weights_sha256.get(name)
        if claimed != loaded:
            raise CatbenchError(f"$.artifacts.weights_sha256.{name}: {claimed}, this checkout loads {loaded}")


REALISM_TOLERANCE = (1e-3, 0.01)
"""(absolute, relative): a re-run's realism figure agrees within abs + rel * |submitted|. The plans' features are
stored to 4 decimals, so identical episodes give figures equal to about 1e-4; the relative part lets the 1 % of
episodes that may differ across CPUs move a pooled figure."""


def _near(name: str, claimed: float | None, rerun: float | None) -> list[AggregateCheck]:
    """A realism figure's check: none where both are None (not measurable: NaN in `summary.json`), a failing one
    where only one is."""
    if claimed is None and rerun is None:
        return []
    if claimed is None or rerun is None:
        return [AggregateCheck(name, math.nan if claimed is None else claimed, math.nan if rerun is None else rerun,
                               (math.nan, math.nan))]  # fmt: skip
    tol = REALISM_TOLERANCE[0] + REALISM_TOLERANCE[1] * abs(claimed)
    return [AggregateCheck(name, claimed, rerun, (claimed - tol, claimed + tol))]


def realism_checks(sub: GeneratorSubmission, summary_method: dict[str, Any]) -> list[AggregateCheck]:
    """The entry's reference figures against a whole-split re-run's `summary.json` figures of the method."""
    claimed, rerun = sub.metrics.realism, summary_method["realism"]
    checks = []
    for part in ("horizon", "played"):
        mine, theirs = getattr(claimed, part), rerun[part]
        checks += _near(f"realism {part} score", mine.score, theirs["score"])
        for kind in ("likelihood", "w1"):
            for name, value in sorted(getattr(mine, kind).items()):
                checks += _near(f"realism {part} {kind} {name}", value, theirs[kind].get(name))
    for agent, a in claimed.agents.items():
        checks += _near(f"realism score ({agent})", a.score, rerun["agents"][agent]["score"])
    return checks


TIME_FACTOR = 10.0
"""A re-run's generation time per call agrees within this factor either way (and `TIME_SLACK_S`): a wall time
differs between machines and loads, but not by an order of magnitude."""
TIME_SLACK_S = 0.005
"""Seconds a call may differ by on top of `TIME_FACTOR`: the cheapest generators take well under a millisecond."""


def time_check(claimed: pd.DataFrame, rerun: pd.DataFrame) -> AggregateCheck:
    """The board's "Time / call" against the re-run's over the same episodes (summed wall time over calls)."""
    mine = float(claimed["gen_time_s"].sum() / claimed["rounds"].sum())
    theirs = float(rerun["gen_time_s"].sum() / rerun["rounds"].sum())
    return AggregateCheck("generation time per call (s)", mine, theirs,
                          (mine / TIME_FACTOR - TIME_SLACK_S, mine * TIME_FACTOR + TIME_SLACK_S))  # fmt: skip


def generation_config(sub: GeneratorSubmission, limit: int | None, workers: int):
    """The generation benchmark's config that re-runs the entry (its method alone), checked against what it names."""
    from catbench.bench.generation import GenerationConfig

    spec, custom = generator_spec(dict(sub.method.parameters))
    config = GenerationConfig(
        split=sub.benchmark.split,
        agents=tuple(sub.method.parameters.get("agents") or sub.metrics.agents),
        methods=(spec.name,),
        seed=sub.seeds[0],
        limit=limit,
        workers=1 if custom else workers,
        custom_methods={spec.name: spec} if custom else {},
    ).validate()
    check_parameters(sub, config)
    return config


def run_methods(bank: Bank, config) -> tuple[pd.DataFrame, dict[str, Any]]:
    """(every episode row, summary.json) of one generation run: what `compare_generator` reads per entry."""
    from catbench.bench.episodes import load_episodes
    from catbench.bench.generation import run_generation

    with tempfile.TemporaryDirectory(prefix="catbench-verify-") as tmp:
        result = run_generation(bank, tmp, config, progress=True)
        return load_episodes(tmp), result.summary


def compare_generator(sub: GeneratorSubmission, bank: Bank, limit: int | None, table: pd.DataFrame,
                      summary: dict[str, Any], elapsed: float) -> VerifyReport:  # fmt: skip
    """The entry against a generation run that included its method (see the module docstring)."""
    name = sub.method.parameters["method"]
    agents = tuple(sub.method.parameters.get("agents") or sub.metrics.agents)
    rerun = generator_episodes(table, name, agents, sub.seeds[0])
    claimed = aggregate.frame(sub.episodes)
    claimed = claimed[claimed["scenario_id"].isin(set(bank.ids(sub.benchmark.split)[: limit or None]))]
    measured = sub.metrics.realism is not None
    outcomes = aggregate.GENERATOR_OUTCOMES + (REALISM_FIELDS if measured else ())
    differing, drifted = compare(claimed, rerun, ("scenario_id", "agent", "seed"), outcomes)
    columns = ("attack_success", "adversary_crash") + (("adv_other_crash",) if measured else ())
    checks = [rate_check(f"{column} ({agent})", claimed.loc[claimed["agent"] == agent, column],
                          rerun.loc[rerun["agent"] == agent, column])
              for agent in agents for column in columns]  # fmt: skip
    checks += [rate_check(column, claimed[column], rerun[column]) for column in ("feasible", "offroad")]
    checks.append(time_check(claimed, rerun))
    whole = len(bank.ids(sub.benchmark.split)[: limit or None]) == sub.benchmark.n_scenarios
    skipped = []
    if measured and whole:
        checks += realism_checks(sub, summary["methods"][name])
    elif measured:
        skipped.append(f"realism scores, likelihoods and W1: pooled over the split, compared only by a re-run of all "
                       f"{sub.benchmark.n_scenarios} scenes")  # fmt: skip
    n = max(len(claimed), len(rerun))
    return VerifyReport(Path(), n, n - len(differing), differing, checks, elapsed, skipped=skipped, drifted=drifted)


def verify_generator(sub: GeneratorSubmission, bank: Bank, limit: int | None, workers: int) -> VerifyReport:
    """Re-run a generator submission with the generation benchmark and compare (see the module docstring)."""
    started = time.perf_counter()
    table, summary = run_methods(bank, generation_config(sub, limit, workers))
    return compare_generator(sub, bank, limit, table, summary, time.perf_counter() - started)


def _checkout_dirty() -> bool:
    """Whether the code or weights a re-run loads (`catbench/`, `assets/`) have uncommitted changes."""
    from catbench.leaderboard.trust import REPO

    out = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "catbench", "assets"],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    return out.returncode != 0 or bool(out.stdout.strip())


def verification_record(sub: Submission, report: VerifyReport) -> Verification:
    """The record of an agreeing re-run, its digest over the entry's content and the re-run's scope."""
    from catbench.io import git_sha

    sha = git_sha()
    if sha is None:
        raise CatbenchError("--write: not a git checkout, so the re-run's code cannot be named")
    scope = {"date_utc": utc_now(), "machine": environment()["cpu"], "git_sha": sha, "dirty": _checkout_dirty(),
             "weights_sha256": pinned_weights(sub), "scenes": report.scenes, "seeds": report.seeds,
             "n_episodes": report.n_episodes, "n_identical": report.n_identical}  # fmt: skip
    return Verification(digest=digest(sub, scope), **scope)


def verify_file(path: Path, banks: Sequence[Bank], limit: int | None, workers: int = 1, write: bool = False):
    """Verify one submission file (refusing an invalid one); with `write`, mark an agreeing file verified with a
    record of what was re-run (all seeds whose policy files are shipped; the first `limit` scenes)."""
    from catbench.io import write_atomic

    sub, problems = parse(path)
    if sub is not None:
        problems = check_submission(sub, banks, path)
    if problems:
        raise CatbenchError(f"{path} is not valid (run `leaderboard validate`): {problems[0]}")
    bank = next(b for b in banks if b.sha256 == sub.benchmark.bank_sha256)
    if isinstance(sub, GeneratorSubmission):
        report = verify_generator(sub, bank, limit, workers)
    else:
        report = verify_policy(sub, bank, limit, path)
    scenes = min(limit or sub.benchmark.n_scenarios, sub.benchmark.n_scenarios)
    report = dataclasses.replace(report, file=path, scenes=scenes, seeds=report.seeds or list(sub.seeds))
    if write and report.agrees:
        verified = sub.model_copy(update={"status": "verified", "verification": verification_record(sub, report)})
        write_atomic(path, dump(verified).encode())
        report.written = True
    return report
