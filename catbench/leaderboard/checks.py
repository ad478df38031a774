"""`leaderboard validate`: every problem of a submission file, each with its JSON path.

Beyond the schema (`catbench.leaderboard.schema`), a submission must be consistent with itself and with its bank:
- the file is at most `MAX_BYTES` (else, or when it is missing or nested too deeply, `CatbenchError` naming it);
- nothing in it is code: `method.parameters` holds only its track's keys, and every generator and agent it names
  is a registered name (built in, or an installed plug-in's entry point), never a "module:attribute" path; nothing
  it names is imported;
- each (scenario, agent, seed) — policy: (scenario, seed, setting) — appears once, every agent / seed / setting covers
  the same scenarios, `n_scenarios` counts them, episode seeds are among `seeds`;
- every episode row holds together (attack success iff an ego crash at frame >= 11, a crash partner iff a crash,
  an adversary crash only in a successful attack; a contact type only where the adversary hit the ego, the ego at
  fault unless hit from behind, nothing at fault or avoidable without a contact, a crash with other traffic in the
  played frames only if over the horizon; policy: success only at arrival);
- the realism fields are on every episode and in `metrics.realism`, or nowhere (an entry made before them);
- every aggregate in `metrics` equals the one recomputed from `episodes` (`catbench.leaderboard.aggregate`); the
  realism figures that need the train split's reference (score, likelihoods, W1) cannot be, so their features are
  the benchmark's and each score is the weighted mean of its likelihoods (`verify` re-runs the rest);
- `benchmark.bank_sha256` is the sha256 of one of the banks named (`--bank` / `$CATBENCH_SCENARIOS`, whose
  manifest must hash to it) and the episodes cover exactly that bank's split (a partial run is one problem: how
  many of the split's scenes it covers);
- every file it names is inside the repository with its sha256, and a `verified` record matches the entry as it
  is now (`catbench.leaderboard.trust`);
- inside `leaderboard/submissions/<track>/`, the file is `<method.name>.json` in its track's folder.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

from pydantic import ValidationError

from catbench.errors import CatbenchError
from catbench.leaderboard import aggregate
from catbench.leaderboard.common import Problem
from catbench.leaderboard.schema import (
    REALISM_FIELDS,
    SUBMISSION,
    TRACKS,
    GeneratorEpisode,
    GeneratorSubmission,
    PolicySubmission,
)
from catbench.scenario.bank import Bank, bank_sha256

Submission = GeneratorSubmission | PolicySubmission
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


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


MAX_BYTES = 50_000_000
"""The largest submission file read (`validate --max-mb`): the WOMD Table-2 entries are about 0.15 MB."""
MAX_PROBLEMS = 50
"""Problems listed per file; the rest are counted (a hostile file can have one per episode)."""


def parse(path: Path, max_bytes: int = MAX_BYTES) -> tuple[Submission | None, list[Problem]]:
    """The submission of a file, or None and the schema problems that stop it from being one. A file that cannot
    be read as JSON at all (missing, over `max_bytes`, not UTF-8, nested too deeply) raises `CatbenchError` naming
    it: that is bad input to the command, not a problem of a submission."""
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise CatbenchError(f"{path}: {size / 1e6:.1f} MB, over the {max_bytes / 1e6:.0f} MB limit (--max-mb)")
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise CatbenchError(f"{path}: cannot read ({err})") from None
    try:
        json.loads(text)
    except json.JSONDecodeError as err:
        return None, [Problem("$", f"invalid JSON ({err})")]
    except RecursionError:
        raise CatbenchError(f"{path}: JSON nested too deeply to be a submission") from None
    try:
        return SUBMISSION.validate_json(text), []
    except ValidationError as err:
        return None, schema_problems(err)


def capped(problems: Sequence[Problem], limit: int = MAX_PROBLEMS) -> list[str]:
    """The first `limit` problems as lines, then how many more there are."""
    lines = [str(p) for p in problems[:limit]]
    return lines + ([f"$: ... and {len(problems) - limit} more problems"] if len(problems) > limit else [])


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


GENERATOR_PARAMETERS = ("method", "agents", "generator", "options", "rounds")
"""A generator entry's `method.parameters`: what `verify` re-runs (`bench generation`'s `run.json` method)."""
POLICY_PARAMETERS = ("agent", "policy_files")
"""A policy entry's `method.parameters`: a registered agent, or a policy file per seed (`catbench.leaderboard.trust`
checks either)."""


def _registered(kind: str, value: object, where: str) -> list[Problem]:
    """A problem unless `value` is a registered name of `kind` ("generator", "agent")."""
    from catbench.adversary.registry import GENERATORS
    from catbench.agents.registry import AGENTS

    registry = {"generator": GENERATORS, "agent": AGENTS}[kind]
    if isinstance(value, str) and value in registry:
        return []
    return [Problem(where, f"{json.dumps(value)} is not a registered {kind} ({', '.join(registry)}); a plug-in is "
                    f"installed code, named by its registry name (entry point group {registry.group}, "
                    "docs/extending.md)")]  # fmt: skip


def parameter_problems(sub: Submission) -> list[Problem]:
    """`method.parameters` holds data and registered names only: its track's keys, a registered generator and
    agents (generator track), the method a name and the rounds a count. Checked by name, importing nothing the
    entry names (an installed plug-in is imported by the registry, as by any command)."""
    params, where = sub.method.parameters, "$.method.parameters"
    allowed = GENERATOR_PARAMETERS if isinstance(sub, GeneratorSubmission) else POLICY_PARAMETERS
    problems = [Problem(f"{where}{json_path([k])[1:]}", f"unknown key; {sub.track} entries hold "
                        f"{', '.join(allowed)}") for k in sorted(set(params) - set(allowed))]  # fmt: skip
    if isinstance(sub, PolicySubmission):
        return problems
    problems += _registered("generator", params.get("generator"), f"{where}.generator")
    agents = params.get("agents")
    if not isinstance(agents, list) or not agents:
        problems.append(Problem(f"{where}.agents", "needs the list of agent names the entry ran against"))
    for i, agent in enumerate(agents if isinstance(agents, list) else []):
        problems += _registered("agent", agent, f"{where}.agents[{i}]")
    method, rounds = params.get("method"), params.get("rounds")
    if not isinstance(method, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", method):
        problems.append(Problem(f"{where}.method", f"{json.dumps(method)} is not a method name"))
    if not isinstance(rounds, int) or isinstance(rounds, bool) or rounds < 1:
        problems.append(Problem(f"{where}.rounds", f"{json.dumps(rounds)} is not a count of rounds (>= 1)"))
    if not isinstance(params.get("options"), dict):
        problems.append(Problem(f"{where}.options", "needs the generator's options as an object"))
    return problems


def _realism_row_problems(e: GeneratorEpisode, where: str) -> list[Problem]:
    """A row's realism fields that contradict each other or the attack (`catbench.bench.realism.fault`)."""
    from catbench.bench.realism.fault import ego_at_fault

    problems = []
    if e.contact and not e.adversary_crash:
        problems.append(Problem(f"{where}.contact", f"{e.contact!r} although adversary_crash is false"))
    if e.contact and e.ego_at_fault != ego_at_fault(e.contact):
        problems.append(Problem(f"{where}.ego_at_fault", f"{e.ego_at_fault}, but contact is {e.contact!r} (the ego "
                                "is at fault unless the adversary hit it from behind)"))  # fmt: skip
    for name in ("ego_at_fault", "avoidable"):
        if not e.contact and getattr(e, name):
            problems.append(Problem(f"{where}.{name}", "true although the attack did not hit the opponent (contact "
                                    "'')"))  # fmt: skip
    if e.adv_other_crash_played and not e.adv_other_crash:
        problems.append(Problem(f"{where}.adv_other_crash_played", "true although adv_other_crash (the whole "
                                "horizon) is false"))  # fmt: skip
    return problems


def _realism_presence_problems(sub: GeneratorSubmission) -> list[Problem]:
    """The realism fields are on every episode and in `metrics.realism`, or nowhere."""
    problems, carrying = [], 0
    for i, e in enumerate(sub.episodes):
        missing = [f for f in REALISM_FIELDS if getattr(e, f) is None]
        if missing and len(missing) < len(REALISM_FIELDS):
            problems.append(Problem(f"$.episodes[{i}]", f"holds some realism fields but not {', '.join(missing)}"))
        carrying += not missing
    n = len(sub.episodes)
    if 0 < carrying < n:
        problems.append(Problem("$.episodes", f"{carrying} of {n} episodes hold every realism field: an entry "
                                "has them on every episode or on none"))  # fmt: skip
    if carrying == n and sub.metrics.realism is None:
        problems.append(Problem("$.metrics.realism", "missing, but the episodes hold the realism fields"))
    if carrying == 0 and sub.metrics.realism is not None:
        problems.append(Problem("$.metrics.realism", "set, but the episodes hold no realism fields"))
    return problems


def _reference_figure_problems(sub: GeneratorSubmission) -> list[Problem]:
    """What `validate` can check of the figures that need the train split's reference: the benchmark's features,
    and each score the weighted mean of its likelihoods (`catbench.bench.realism.score.weighted_score`)."""
    import math

    from catbench.bench.realism import FEATURES, WEIGHTS
    from catbench.bench.realism.score import weighted_score

    realism = sub.metrics.realism
    if realism is None:
        return []
    problems = []
    for part, figures in (("horizon", realism.horizon), ("played", realism.played)):
        where = f"$.metrics.realism.{part}"
        for name, got, want in (("likelihood", figures.likelihood, WEIGHTS), ("w1", figures.w1, FEATURES)):
            if set(got) != set(want):
                problems.append(Problem(f"{where}.{name}", f"features {sorted(got)}, the benchmark's are "
                                        f"{sorted(want)}"))  # fmt: skip
        if set(figures.likelihood) == set(WEIGHTS):
            score = weighted_score({k: math.nan if v is None else v for k, v in figures.likelihood.items()})
            for path, mine, theirs in aggregate.differences(figures.score, None if math.isnan(score) else score,
                                                            f"{where}.score"):  # fmt: skip
                problems.append(Problem(path, f"{mine!r} is not the weighted mean of its likelihoods ({theirs!r})"))
    return problems


def _episode_problems(sub: Submission) -> list[Problem]:
    """Rows that contradict themselves (the aggregates are recomputed from them, so they must hold together)."""
    from catbench.bench.metrics import FIRST_ATTACK_FRAME, attack_success
    from catbench.sim.route import ARRIVAL_COMPLETION

    problems = []
    for i, e in enumerate(sub.episodes):
        where = f"$.episodes[{i}]"
        if isinstance(e, GeneratorEpisode):
            if e.adversary_crash and not e.attack_success:
                problems.append(Problem(f"{where}.adversary_crash", "true although attack_success is false"))
            if e.attack_success != attack_success(e):
                problems.append(Problem(f"{where}.attack_success", f"{e.attack_success}, but first_crash_frame is "
                                        f"{e.first_crash_frame} (success: an ego crash at frame >= "
                                        f"{FIRST_ATTACK_FRAME})"))  # fmt: skip
            if (e.first_crash_frame == -1) != (e.crashed_with == ""):
                problems.append(Problem(f"{where}.crashed_with", f"{e.crashed_with!r} disagrees with "
                                        f"first_crash_frame {e.first_crash_frame}"))  # fmt: skip
            if all(getattr(e, f) is not None for f in REALISM_FIELDS):  # partly set: a presence problem
                problems += _realism_row_problems(e, where)
        else:
            if e.is_success and e.route_completion < ARRIVAL_COMPLETION - 1e-6:
                problems.append(Problem(f"{where}.is_success", f"true at route completion {e.route_completion} "
                                        f"(arrival: >= {ARRIVAL_COMPLETION})"))  # fmt: skip
            if e.speed_ratio is not None and (e.mean_speed is None or e.logged_mean_speed is None):
                problems.append(Problem(f"{where}.speed_ratio", "set although a mean speed is null"))
    return problems


def _aggregate_problems(sub: Submission) -> list[Problem]:
    episodes = aggregate.frame(sub.episodes)
    if isinstance(sub, GeneratorSubmission):
        agents = list(sub.metrics.agents)
        extra = sorted(set(episodes["agent"]) - set(agents))
        problems = [Problem("$.metrics.agents", f"episodes of agent {a!r} have no metrics") for a in extra]
        claimed = sub.metrics.model_dump(mode="json")
        recomputed = aggregate.generator_metrics(episodes, agents, claimed.get("realism"))
        if "realism" not in recomputed:  # the episodes lack it: `_realism_presence_problems` says so
            claimed.pop("realism", None)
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
    split = sub.benchmark.split
    problems = [Problem("$.episodes", f"scenario {s!r} is not in the bank's {split} split")
                for s in sorted(got - expected)]  # fmt: skip
    if expected - got:  # one line for a partial run (`--limit`), not one per scene it left out
        problems.append(Problem("$.episodes", f"covers {len(got & expected)} of {len(expected)} {split} scenes; the "
                                "board takes whole splits"))  # fmt: skip
    return problems


def _place_problems(sub: Submission, path: Path) -> list[Problem]:
    problems = []
    if path.parent.name in TRACKS and path.parent.name != sub.track:
        problems.append(Problem("$.track", f"{sub.track!r}, but the file is in the {path.parent.name!r} folder"))
    if path.parent.name in TRACKS and path.stem != sub.method.name:
        problems.append(Problem("$.method.name", f"{sub.method.name!r}, but the file is named {path.name}"))
    return problems


def check_submission(sub: Submission, banks: Sequence[Bank] | None, path: Path | None = None) -> list[Problem]:
    """Every consistency problem of a schema-valid submission (see the module docstring); `banks` None skips the
    bank checks (`render` of an entry whose bank is not here)."""
    from catbench.leaderboard.trust import path_problems, verification_problems

    names = parameter_problems(sub)
    if isinstance(sub, GeneratorSubmission):
        problems = names + _unit_problems(sub, ("scenario_id", "agent", "seed"), ("agent", "seed"))
        problems += _realism_presence_problems(sub) + _reference_figure_problems(sub)
    else:
        problems = names + _unit_problems(sub, ("scenario_id", "seed", "setting"), ("seed", "setting"))
    problems += _episode_problems(sub) + _aggregate_problems(sub)
    problems += _bank_problems(sub, banks) if banks is not None else []
    problems += path_problems(sub) + verification_problems(sub)
    return problems + (_place_problems(sub, path) if path is not None else [])


def check_file(
    path: Path, banks: Sequence[Bank] | None, max_bytes: int = MAX_BYTES
) -> tuple[Submission | None, list[Problem]]:
    """The submission of a file and all its problems (schema first: a file that fails it is not checked further)."""
    sub, problems = parse(path, max_bytes)
    if sub is None:
        return None, problems
    return sub, check_submission(sub, banks, path)


def bank_problems(bank: Bank) -> list[str]:
    """A named bank whose manifest does not hash to its own sha256 cannot vouch for any submission."""
    digest = bank_sha256(bank.entries)
    if digest != bank.sha256:
        return [f"{bank.path}/manifest.json: sha256 {bank.sha256[:12]}… does not match its scenarios ({digest[:12]}…)"]
    return []
