"""`leaderboard reverify`: the project's own re-run of every entry; its result, not the file, is the status shown.

An entry's `status` and `verification` fields are the submitter's claim: a digest anyone can recompute ties a record to
the content, not the content to the benchmark. So the project re-runs what it can afford at every run of `.ci/run`
and decides the status from that:

- **generator entries** are re-run in full (every scene of the split, the entry's seed): a Table-1 run costs minutes;
- **policy entries**: every seed with a shipped policy file (or a registered agent) is re-run on an audit sample of
  the split's scenes (`AUDIT_FRACTION`), drawn afresh at every run from the operating system's randomness (the draw's
  seed is printed, and `--audit-seed` reproduces it). A submitter cannot choose which scenes escape: a forgery of f
  of a seed's n scenes survives one run with probability C(n - f, m) / C(n, m) for m audited scenes (printed per
  run), and every later run draws again. `--full` re-runs every scene.

The re-run agrees only when every compared episode is identical in its outcomes (a float drift within
`DRIFT_TOLERANCE` is listed and counted identical; the pinned kernels make the rows the same on any x86-64-v3 CPU)
and every aggregate lies in the entry's interval. Status: `verified` (every seed re-run and agreeing), `partly
verified (k of n seeds)` (a seed without a policy file can only be self-reported), `self-reported` (nothing can be
re-run), `DISAGREES`. `--write` stores the statuses in `leaderboard/status.json` with each file's sha256; the board
shows an entry's status from there only while its file is unchanged (`shown_status`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from catbench.errors import CatbenchError
from catbench.io import file_sha256
from catbench.leaderboard.checks import check_submission, parse
from catbench.leaderboard.common import VerifyReport, utc_now
from catbench.leaderboard.schema import GeneratorSubmission
from catbench.scenario.bank import Bank

AUDIT_FRACTION = 0.25
"""Share of a split's scenes each policy seed is re-run on per run (25 of the 98 WOMD test scenes)."""
STATUS_FILE = "status.json"
"""`leaderboard/status.json`: the statuses of the project's last full re-verification, what the board shows."""


@dataclass
class EntryResult:
    """One entry's re-verification: its status, what was re-run and what differs."""

    path: Path
    name: str
    status: str
    seeds_rerun: list[int] = field(default_factory=list)
    seeds_total: int = 0
    scenes: int = 0
    n_episodes: int = 0
    n_identical: int = 0
    problems: list[str] = field(default_factory=list)
    time_per_call_s: float | None = None
    """A generator's generation time per call in this re-run (what the board shows)."""
    sub: Any = None
    report: VerifyReport | None = None

    def line(self) -> str:
        seeds = f"{len(self.seeds_rerun)} of {self.seeds_total} seeds"
        return (f"{self.name}: {self.status} — {seeds}, {self.scenes} scenes, {self.n_identical} of {self.n_episodes} "
                "episodes identical")  # fmt: skip


def catch_probability(n: int, m: int, forged: int) -> float:
    """P(at least one of `forged` of `n` scenes is among `m` drawn without replacement)."""
    if forged <= 0 or m <= 0:
        return 0.0
    return 1.0 - (math.comb(n - forged, m) / math.comb(n, m) if n - forged >= m else 0.0)


def audit_sample(ids: Sequence[str], fraction: float, rng: np.random.Generator) -> list[str]:
    """The audited scenes, in split order: round(fraction x n) of them (at least 1), drawn without replacement."""
    m = max(1, min(len(ids), round(fraction * len(ids))))
    chosen = set(rng.choice(len(ids), size=m, replace=False).tolist())
    return [s for i, s in enumerate(ids) if i in chosen]


TIMING = "generation time per call"
"""The one aggregate that is a wall time, not an outcome: the board shows the project's re-run's, so it is reported,
not compared (a loaded CI machine is slower by any factor)."""


def _outcome_checks(report: VerifyReport) -> list:
    return [a for a in report.aggregates if not a.name.startswith(TIMING)]


def _identical(report: VerifyReport) -> bool:
    every = report.n_episodes > 0 and report.n_identical == report.n_episodes
    return every and all(a.inside for a in _outcome_checks(report))


def _status(report: VerifyReport, seeds_total: int) -> str:
    if not _identical(report):
        return "DISAGREES"
    k = len(report.seeds) if report.seeds else seeds_total
    return "verified" if k == seeds_total else f"partly verified ({k} of {seeds_total} seeds)"


def _validated(path: Path, banks: Sequence[Bank]) -> tuple[Any, Bank | None, EntryResult | None]:
    """(the entry, its bank, None), or an INVALID result naming the first problems."""
    sub, problems = parse(path)
    if sub is not None and not problems:
        problems = check_submission(sub, banks, path)
    if sub is None or problems:
        return None, None, EntryResult(path, path.stem, "INVALID", problems=[str(p) for p in problems])
    bank = next((b for b in banks if b.sha256 == sub.benchmark.bank_sha256), None)
    if bank is None:
        return sub, None, EntryResult(path, sub.method.name, "INVALID", seeds_total=len(sub.seeds),
                                      problems=[f"bank {sub.benchmark.bank_sha256[:12]}… not given (--bank)"])
    return sub, bank, None


def _result(path: Path, sub: Any, report: VerifyReport, scenes: int) -> EntryResult:
    outside = [f"{a.name} outside" for a in _outcome_checks(report) if not a.inside]
    timing = next((a.rerun for a in report.aggregates if a.name.startswith(TIMING)), None)
    report = dataclasses.replace(report, file=path, scenes=scenes, seeds=list(report.seeds or sub.seeds))
    return EntryResult(path, sub.method.name, _status(report, len(sub.seeds)), seeds_rerun=list(report.seeds),
                       seeds_total=len(sub.seeds), scenes=scenes, n_episodes=report.n_episodes,
                       n_identical=report.n_identical, problems=report.differing + outside,
                       time_per_call_s=timing, sub=sub, report=report)  # fmt: skip


def _failed(path: Path, sub: Any, err: CatbenchError) -> EntryResult:
    status = "self-reported" if "no seed can be re-run" in str(err) else "DISAGREES"
    return EntryResult(path, sub.method.name, status, seeds_total=len(sub.seeds), problems=[str(err)])


def reverify_policy(path: Path, sub: Any, bank: Bank, fraction: float | None,
                    rng: np.random.Generator) -> EntryResult:  # fmt: skip
    """A policy entry re-run on an audit sample of its split (every scene without `fraction`)."""
    from catbench.leaderboard.policy import verify_policy

    ids = bank.ids(sub.benchmark.split)
    sample = ids if fraction is None else audit_sample(ids, fraction, rng)
    try:
        return _result(path, sub, verify_policy(sub, bank, None, path, scenario_ids=sample), len(sample))
    except CatbenchError as err:
        return _failed(path, sub, err)


def reverify_generators(entries: Sequence[tuple[Path, Any, Bank]], workers: int) -> list[EntryResult]:
    """Generator entries re-run in full, one generation run for all the built-in methods of entries that share a
    bank, split, seed and agents (each Table-1 scene rolls the agents out once), a plug-in's entry on its own."""
    import time

    from catbench.leaderboard.verify import compare_generator, generation_config, run_methods

    configs, results = {}, {}
    for path, sub, _ in entries:
        try:
            configs[path] = generation_config(sub, None, workers)
        except CatbenchError as err:
            results[path] = _failed(path, sub, err)
    groups: dict[tuple, list[tuple[Path, Any, Bank]]] = {}
    for path, sub, bank in entries:
        if path in configs:
            c = configs[path]
            key = (bank.sha256, c.split, c.seed, c.agents) if not c.custom_methods else (path,)
            groups.setdefault(key, []).append((path, sub, bank))
    for members in groups.values():
        first = configs[members[0][0]]
        joint = dataclasses.replace(first, methods=tuple(m for p, _, _ in members for m in configs[p].methods))
        started = time.perf_counter()
        table, summary = run_methods(members[0][2], joint.validate())
        elapsed = time.perf_counter() - started
        for path, sub, bank in members:
            report = compare_generator(sub, bank, None, table, summary, elapsed)
            report = dataclasses.replace(report, seeds=list(sub.seeds))
            results[path] = _result(path, sub, report, sub.benchmark.n_scenarios)
    return [results[path] for path, _, _ in entries]


def reverify_entry(path: Path, banks: Sequence[Bank], fraction: float | None, rng: np.random.Generator,
                   workers: int) -> EntryResult:  # fmt: skip
    """One entry, validated and re-run (`submit` runs it on a new entry before writing it)."""
    sub, bank, invalid = _validated(path, banks)
    if invalid is not None:
        return invalid
    if isinstance(sub, GeneratorSubmission):
        return reverify_generators([(path, sub, bank)], workers)[0]
    return reverify_policy(path, sub, bank, fraction, rng)


def draw_seed(given: int | None) -> int:
    """The audit's seed: `given`, else 63 bits of the operating system's randomness (printed by the caller)."""
    return int(given) if given is not None else int.from_bytes(os.urandom(8), "little") >> 1


def reverify(root: Path, banks: Sequence[Bank], fraction: float | None, seed: int, workers: int = 1,
             progress=print) -> list[EntryResult]:  # fmt: skip
    """Every entry under `root/submissions`: generators first (joint runs), then policies with one audit generator
    seeded by `seed`; results in file order."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    results: dict[Path, EntryResult] = {}
    generators, policies = [], []
    for path in sorted((root / "submissions").glob("*/*.json")):
        sub, bank, invalid = _validated(path, banks)
        if invalid is not None:
            results[path] = invalid
        else:
            (generators if isinstance(sub, GeneratorSubmission) else policies).append((path, sub, bank))
    for result in reverify_generators(generators, workers):
        results[result.path] = result
    for path, sub, bank in policies:
        results[path] = reverify_policy(path, sub, bank, fraction, rng)
    ordered = [results[p] for p in sorted(results)]
    for result in ordered:
        progress(result.line())
        for problem in result.problems[:5]:
            progress(f"  {problem}")
    return ordered


def status_record(results: Sequence[EntryResult], seed: int, fraction: float | None) -> dict[str, Any]:
    """`status.json`: each entry's status and scope, with the run's commit, date and audit."""
    from catbench.io import git_sha

    return {
        "format": "catbench-leaderboard-status/1",
        "git_sha": git_sha(),
        "date_utc": utc_now(),
        "audit": {"seed": seed, "fraction": fraction},
        "entries": {r.name: {"file": r.path.name, "file_sha256": file_sha256(r.path), "status": r.status,
                             "seeds_rerun": r.seeds_rerun,
                             "seeds_total": r.seeds_total, "scenes": r.scenes, "n_episodes": r.n_episodes,
                             "n_identical": r.n_identical, "time_per_call_s": r.time_per_call_s}
                    for r in results},  # fmt: skip
    }


def shown_status(root: Path, name: str, path: Path) -> str:
    """The status the board shows for an entry: `status.json`'s, while the file is the one re-verified (its sha256
    recorded there); else `self-reported` — an entry edited or added after the project's re-run is not verified."""
    try:
        record = json.loads((root / STATUS_FILE).read_text(encoding="utf-8"))["entries"][name]
    except (OSError, ValueError, KeyError, TypeError):
        return "self-reported"
    if not isinstance(record, dict) or record.get("file_sha256") != file_sha256(path):
        return "self-reported"
    return str(record.get("status", "self-reported"))


def write_records(results: Sequence[EntryResult]) -> int:
    """Mark each entry the re-run agreed with `verified` in its own file, with the record of what was re-run
    (`verify.verification_record`): the file then says what the project checked. Returns how many were written;
    `status.json` is written after them, so its sha256s are of these files."""
    from catbench.io import write_atomic
    from catbench.leaderboard.schema import dump
    from catbench.leaderboard.verify import verification_record

    written = 0
    for r in results:
        if r.report is None or not r.status.startswith(("verified", "partly verified")):
            continue
        record = verification_record(r.sub, r.report)
        write_atomic(r.path, dump(r.sub.model_copy(update={"status": "verified", "verification": record})).encode())
        written += 1
    return written


def write_status(root: Path, record: dict[str, Any]) -> Path:
    from catbench.io import write_atomic

    return write_atomic(root / STATUS_FILE, (json.dumps(record, indent=1) + "\n").encode())
