"""`leaderboard validate`: every problem of a submission file, each with its JSON path.

Beyond the schema (`catbench.leaderboard.schema`), a submission must be consistent with itself and with its bank:
- each (scenario, agent, seed) — policy: (scenario, seed, setting) — appears once, every agent / seed / setting covers
  the same scenarios, `n_scenarios` counts them, episode seeds are among `seeds`;
- every aggregate in `metrics` equals the one recomputed from `episodes` (`catbench.leaderboard.aggregate`);
- `benchmark.bank_sha256` is the sha256 of one of the banks named (`--bank` / `$CATBENCH_SCENARIOS`, whose
  manifest must hash to it) and the episodes cover exactly that bank's split;
- `status` "verified" comes with its `verification` record, "self-reported" without one;
- inside `leaderboard/submissions/<track>/`, the file is `<method.name>.json` in its track's folder.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from catbench.leaderboard import aggregate
from catbench.leaderboard.schema import SUBMISSION, TRACKS, GeneratorSubmission, PolicySubmission
from catbench.scenario.bank import Bank, bank_sha256

Submission = GeneratorSubmission | PolicySubmission
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: where (a JSON path, "$" the whole document) and what."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def json_path(loc: Iterable[int | str]) -> str:
    """A pydantic error location as a JSON path: ("metrics", "agents", "idm", "n") -> "$.metrics.agents.idm.n"."""
    out = "$"
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if _IDENT.match(part) else f"[{json.dumps(part)}]"
    return out


def schema_problems(err: ValidationError) -> list[Problem]:
    """pydantic's errors as problems; the discriminator's own name (the track) is dropped from the path."""
    problems = []
    for e in err.errors():
        loc = list(e["loc"])
        if loc and loc[0] in TRACKS:
            loc = loc[1:]
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = [*loc, "track"]
        problems.append(Problem(json_path(loc), e["msg"]))
    return problems


def parse(path: Path) -> tuple[Submission | None, list[Problem]]:
    """The submission of a file, or None and the problems that stop it from being one."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        return None, [Problem("$", f"cannot read {path} ({err})")]
    try:
        json.loads(text)
    except json.JSONDecodeError as err:
        return None, [Problem("$", f"invalid JSON ({err})")]
    try:
        return SUBMISSION.validate_json(text), []
    except ValidationError as err:
        return None, schema_problems(err)


def _unit_problems(sub: Submission, keys: Sequence[str], groups: Sequence[str]) -> list[Problem]:
    """Duplicated units, episode seeds outside `seeds`, and groups (agent / seed / setting) of unequal coverage."""
    problems, first = [], {}
    seeds = set(sub.seeds)
    if len(seeds) != len(sub.seeds):
        problems.append(Problem("$.seeds", "a seed is listed twice"))
    coverage: dict[tuple, set[str]] = {}
    for i, e in enumerate(sub.episodes):
        key = tuple(getattr(e, k) for k in keys)
        if key in first:
            what = ", ".join(f"{k} {v!r}" for k, v in zip(keys, key, strict=True))
            problems.append(
                Problem(f"$.episodes[{i}].scenario_id", f"duplicated ({what}; first at episodes[{first[key]}])")
            )
        first.setdefault(key, i)
        if e.seed not in seeds:
            problems.append(Problem(f"$.episodes[{i}].seed", f"seed {e.seed} is not in $.seeds {sub.seeds}"))
        coverage.setdefault(tuple(getattr(e, g) for g in groups), set()).add(e.scenario_id)
    scenes = set().union(*coverage.values())
    for group, ids in sorted(coverage.items(), key=str):
        label = ", ".join(f"{g} {v!r}" for g, v in zip(groups, group, strict=True))
        for sid in sorted(scenes - ids):
            problems.append(Problem("$.episodes", f"scenario {sid!r} is missing for {label}"))
    if sub.benchmark.n_scenarios != len(scenes):
        problems.append(
            Problem(
                "$.benchmark.n_scenarios",
                f"{sub.benchmark.n_scenarios}, but the episodes cover {len(scenes)} scenarios",
            )
        )
    return problems


def _aggregate_problems(sub: Submission) -> list[Problem]:
    episodes = aggregate.frame(sub.episodes)
    if isinstance(sub, GeneratorSubmission):
        agents = list(sub.metrics.agents)
        extra = sorted(set(episodes["agent"]) - set(agents))
        problems = [Problem("$.metrics.agents", f"episodes of agent {a!r} have no metrics") for a in extra]
        recomputed = aggregate.generator_metrics(episodes, agents)
        for i, e in enumerate(sub.episodes):
            if e.adversary_crash and not e.attack_success:
                problems.append(Problem(f"$.episodes[{i}].adversary_crash", "true although attack_success is false"))
    else:
        problems = [Problem("$.metrics", f"no {s} episodes") for s in ("log_replay", "safety_critical")
                    if not (episodes["setting"] == s).any()]  # fmt: skip
        if problems:
            return problems
        recomputed = aggregate.policy_metrics(episodes)
    claimed = sub.metrics.model_dump(mode="json")
    for path, mine, theirs in aggregate.differences(claimed, recomputed, "$.metrics"):
        problems.append(Problem(path, f"{mine!r} disagrees with its episodes (recomputed: {theirs!r})"))
    return problems


def _bank_problems(sub: Submission, banks: Sequence[Bank]) -> list[Problem]:
    named = {b.sha256: b for b in banks}
    bank = named.get(sub.benchmark.bank_sha256)
    if bank is None:
        which = ", ".join(f"{b.sha256[:12]}… ({b.path})" for b in banks) or "none"
        return [
            Problem(
                "$.benchmark.bank_sha256",
                f"{sub.benchmark.bank_sha256[:12]}… is not the named bank's "
                f"(named: {which}; pass its bank with --bank)",
            )
        ]
    expected = set(bank.ids(sub.benchmark.split))
    got = {e.scenario_id for e in sub.episodes}
    problems = [Problem("$.episodes", f"scenario {s!r} of the bank's {sub.benchmark.split} split is missing")
                for s in sorted(expected - got)]  # fmt: skip
    problems += [Problem("$.episodes", f"scenario {s!r} is not in the bank's {sub.benchmark.split} split")
                 for s in sorted(got - expected)]  # fmt: skip
    return problems


def _place_problems(sub: Submission, path: Path) -> list[Problem]:
    problems = []
    if path.parent.name in TRACKS and path.parent.name != sub.track:
        problems.append(Problem("$.track", f"{sub.track!r}, but the file is in the {path.parent.name!r} folder"))
    if path.parent.name in TRACKS and path.stem != sub.method.name:
        problems.append(Problem("$.method.name", f"{sub.method.name!r}, but the file is named {path.name}"))
    return problems


def check_submission(sub: Submission, banks: Sequence[Bank], path: Path | None = None) -> list[Problem]:
    """Every consistency problem of a schema-valid submission (see the module docstring)."""
    if isinstance(sub, GeneratorSubmission):
        problems = _unit_problems(sub, ("scenario_id", "agent", "seed"), ("agent", "seed"))
    else:
        problems = _unit_problems(sub, ("scenario_id", "seed", "setting"), ("seed", "setting"))
    problems += _aggregate_problems(sub)
    problems += _bank_problems(sub, banks)
    if (sub.status == "verified") != (sub.verification is not None):
        problems.append(
            Problem(
                "$.verification",
                f"status {sub.status!r} needs verification to be {'a record' if sub.status == 'verified' else 'null'}",
            )
        )
    return problems + (_place_problems(sub, path) if path is not None else [])


def check_file(path: Path, banks: Sequence[Bank]) -> tuple[Submission | None, list[Problem]]:
    """The submission of a file and all its problems (schema first: a file that fails it is not checked further)."""
    sub, problems = parse(path)
    if sub is None:
        return None, problems
    return sub, check_submission(sub, banks, path)


def bank_problems(bank: Bank) -> list[str]:
    """A named bank whose manifest does not hash to its own sha256 cannot vouch for any submission."""
    digest = bank_sha256(bank.entries)
    if digest != bank.sha256:
        return [f"{bank.path}/manifest.json: sha256 {bank.sha256[:12]}… does not match its scenarios ({digest[:12]}…)"]
    return []
