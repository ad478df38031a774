"""Evaluating a driving policy in the paper's two settings (Table 2): logged traffic, then safety-critical.

Every scene of the split runs twice: first against the logged traffic (`log_replay`); then (`safety_critical`)
against CAT (N = 1) generated against the trajectory the policy just drove on that scene's logged traffic — the
paper's protocol, and the release's evaluation of every pipeline (docs/paper_vs_release.md).
Per setting: route completion, crash rate
(vehicle or VRU, as the env counts them; static-object contacts are reported apart), out-of-road rate and success
rate, and the policy's mean speed beside the logged SDC's over the same frames (frames 1..F of each episode where
the log holds the SDC; the summary's `speed_ratio` is the ratio of the two means, a row's is empty where the logged
SDC travels under `MIN_LOGGED_TRAVEL_M`): a policy that drives twice the logged speed arrives sooner and is harder to
attack.

Intervals: the three rates are binomial, so they get Wilson 95 % intervals (`catbench.bench.stats`); route
completion is a mean of fractions, not a count, so it gets the normal interval mean +- 1.96 s / sqrt(n), clipped
to [0, 1].

Attack accounting (safety-critical episodes): `attack_landed` says CAT found a candidate that collides with the
trajectory it attacked (no fall-back to the closest miss); `attacked_trajectory` is `policy` (the policy's own
rollout) or `logged` (the logged SDC path, which `evaluate` never attacks: the converter of version-1 tables,
`catbench.bench.episodes.upgrade`, infers it for committed rows); `attacked_frames` is the number of driven frames
of the rollout attacked. A logged-traffic rollout shorter than the ego buffer keeps (1 s: an early crash or
off-road) is attacked as driven, held at its last pose up to 1 s (`catbench.adversary.buffer.held_rollout`). The
summary adds `attack_landed_rate` and the crash rate on landed and on fall-back scenes.

Rounds (`sc_rounds`, default 1 = the paper's N = 1): with N > 1, CAT (N) attacks the policy N times per scene,
each round's rollout joining a buffer of the last N (round 1 holds the logged-traffic rollout), as `bench
generation` runs cat5; the last round's episode is the safety-critical row.

Seeds: scene k's two episode seeds and the generator's rng come from `SeedSequence(seed, spawn_key=(crc32(id),))`,
so a figure does not depend on the scene order or `limit`; rounds 2..N spawn theirs with the round number
(`catbench.adversary.loop.EvalSeeds`, whose `attack_rounds` runs the rounds).
VRU setting (`vru=True`, `eval --vru`; off by default, and the two settings' rows are the same with it): a third
episode per scene, `vru_critical`, against CAT-VRU (N = 1: `cat_vru1`, a pedestrian or cyclist from the VRU prior,
`catbench.adversary.cat_vru`) generated against the same logged-traffic rollout, with the same episode seeds as the
safety-critical one, so the two attacks pair by scene. Scenes where no VRU can reach the rollout are listed in
`skipped` with the setting's name.

`bench training` calls `evaluate` on every checkpoint. The summary takes one pass over the episodes and holds
counts (`SettingTally`); a distributed evaluation (`evaluate_units`) reads its episodes back from its units file one
unit at a time (`UnitEpisodes`), so its driver's memory does not grow with the scenes.
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catbench.adversary.loop import EvalSeeds, eval_attack
from catbench.agents import Agent
from catbench.bench.episodes import EVAL_COLUMNS
from catbench.bench.metrics import RATES, count_ci, flags
from catbench.bench.runner import Episode, attack_rounds, one_torch_thread, run_episode
from catbench.bench.stats import Z95
from catbench.env.drive import CATDriveEnv, DriveConfig
from catbench.episode import EpisodeRow
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank
from catbench.scenario.default import ResolvedBank
from catbench.scenario.types import Scenario

SETTINGS = ("log_replay", "safety_critical")
EVAL_GENERATOR = ("cat", {"n_ego": 1})
"""The safety-critical setting's generator: CAT (N = 1) with its default options."""
VRU_SETTING = "vru_critical"
VRU_GENERATOR = ("cat_vru", {"n_ego": 1})
"""The VRU setting's generator: CAT-VRU (N = 1) with its default options."""


@dataclass(frozen=True)
class EvalResult:
    """Episode records (log replay then safety-critical per scene, in split order: a tuple, or from
    `evaluate_units` the `UnitEpisodes` read back from its units file), the summary per setting, and the scenes
    whose safety-critical episode could not be generated (with the reason)."""

    episodes: Collection[dict[str, Any]]
    summary: dict[str, Any]
    skipped: tuple[str, ...]


class UnitEpisodes:
    """The episodes of a units file's finished units, in unit order, read one unit at a time: the driver of a
    distributed evaluation never holds them all."""

    def __init__(self, path: Path, offsets: Sequence[int], n: int) -> None:
        self.path, self.offsets, self.n = Path(path), tuple(offsets), n

    def __len__(self) -> int:
        return self.n

    def __contains__(self, episode: object) -> bool:
        return any(e == episode for e in self)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        with open(self.path, "rb") as fh:
            for offset in self.offsets:
                fh.seek(offset)
                yield from json.loads(fh.readline())["episodes"]


MIN_LOGGED_TRAVEL_M = 5.0
"""A row's `speed_ratio` is empty where the logged SDC travels less than this over the episode's frames: the ratio
of a moving policy to a parked SDC reaches the thousands and says nothing."""


def mean_speeds(scenario: Scenario, ego_speed: np.ndarray) -> tuple[float, float, float]:
    """(policy, logged SDC) mean speed over frames 1..F of an episode of F frames where the log holds the SDC, and
    the logged SDC's travel over those frames (m: mean logged speed times their duration)."""
    sdc = scenario.sdc
    n = min(len(ego_speed), scenario.n_frames)
    frames = np.arange(1, n)
    frames = frames[scenario.valid[sdc, frames]]
    if frames.size == 0:
        return math.nan, math.nan, 0.0
    logged = np.hypot(scenario.vx[sdc, frames], scenario.vy[sdc, frames])
    travel = float(np.sum(logged)) * scenario.dt
    return float(np.mean(np.asarray(ego_speed)[frames])), float(np.mean(logged)), travel


def eval_row(setting: str, scenario: Scenario, seed: int, episode_seed: int, row: EpisodeRow, speeds,
             plan=None, attacked_frames: int = -1, sc_round: int = 0) -> dict[str, Any]:  # fmt: skip
    """One `episodes.csv` row (`EVAL_COLUMNS`; `attacked_frames` / `sc_round`: the attacked rollout's driven frames
    and the round, safety-critical rows only; -1 / 0 elsewhere)."""
    mean_speed, logged, travel = mean_speeds(scenario, speeds)
    fallback = bool(plan is not None and plan.extra.get("fallback", False))
    source = "" if plan is None else plan.extra.get("ego_source", "buffer")
    record: dict[str, Any] = {
        "setting": setting,
        "scenario_id": scenario.scenario_id,
        "seed": int(seed),
        "episode_seed": int(episode_seed),
        "crash": flags(row)["crash"],
        "mean_speed": mean_speed,
        "logged_mean_speed": logged,
        "speed_ratio": mean_speed / logged if travel >= MIN_LOGGED_TRAVEL_M else math.nan,
        "opponent": "" if plan is None else str(scenario.track_id[plan.opponent]),
        "fallback": fallback,
        "attack_landed": plan is not None and not fallback,
        "attacked_trajectory": {"": "", "buffer": "policy"}.get(source, "logged"),
        "attacked_frames": int(attacked_frames),
        "sc_round": int(sc_round),
    }
    episode = row.as_record()
    episode.pop("scenario_id")
    return {**record, **episode}


def _attack(env: CATDriveEnv, agent: Agent, scenario: Scenario, seed: int, generator: Any, rounds: int,
            log: Episode, setting: str = "safety_critical") -> dict[str, Any]:  # fmt: skip
    """The attacked episode of one scene: `rounds` rounds of `generator` against the policy, the last one
    recorded under `setting`."""
    record: dict[str, Any] = {}
    for r in attack_rounds(env, agent, scenario, generator, eval_attack(seed, scenario.scenario_id, rounds), log):
        record = eval_row(setting, scenario, seed, r.seed, r.episode.row, r.episode.speeds, r.plan,
                          r.attacked_frames, r.index)  # fmt: skip
    return record


def evaluate(
    agent: Agent,
    bank: Bank,
    split: str | None = "test",
    seed: int = 0,
    limit: int | None = None,
    scenario_ids: Sequence[str] | None = None,
    generator: Any | None = None,
    drive: DriveConfig | Mapping[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    sc_rounds: int = 1,
    vru: bool = False,
    vru_generator: Any | None = None,
) -> EvalResult:
    """Run `agent` on every scene of `split` (or `scenario_ids`, at most `limit`) in both settings, and with `vru`
    in the VRU setting too (module docstring).

    `generator` defaults to CAT (N = `sc_rounds`) with the shipped prior, `vru_generator` to CAT-VRU (N = 1) with
    the shipped VRU prior; `progress` is called with 1 after each scene."""
    from catbench.adversary import get_generator

    if sc_rounds < 1:
        raise CatbenchError(f"--sc-rounds: must be >= 1, got {sc_rounds}")
    ids = list(scenario_ids) if scenario_ids is not None else bank.ids(split)
    ids = ids[: max(limit, 0)] if limit is not None else ids
    if not ids:
        raise CatbenchError(f"{bank.path}: no scenarios to evaluate in split {split!r}")
    if generator is None:
        generator = get_generator(EVAL_GENERATOR[0], **eval_generator_options(sc_rounds))
    if not vru:
        vru_generator = None
    elif vru_generator is None:
        vru_generator = get_generator(VRU_GENERATOR[0], **VRU_GENERATOR[1])
    env = CATDriveEnv(bank, split=None, config=drive, ego_control=agent.ego_control, scenario_ids=ids)
    episodes: list[dict[str, Any]] = []
    skipped: list[str] = []
    with one_torch_thread():
        for scenario_id in ids:
            scenario = env.load_scenario(scenario_id)
            log_seed = EvalSeeds(seed, scenario_id).log()
            log = run_episode(env, agent, scenario_id, log_seed, None)
            episodes.append(eval_row("log_replay", scenario, seed, log_seed, log.row, log.speeds))
            try:
                episodes.append(_attack(env, agent, scenario, seed, generator, sc_rounds, log))
            except CatbenchError as err:
                skipped.append(f"{scenario_id}: {err}")
            if vru_generator is not None:
                try:
                    episodes.append(_attack(env, agent, scenario, seed, vru_generator, 1, log, VRU_SETTING))
                except CatbenchError as err:
                    skipped.append(f"{scenario_id} ({VRU_SETTING}): {err}")
            if progress is not None:
                progress(1)
    env.close()
    return EvalResult(tuple(episodes), eval_summary(episodes), tuple(skipped))


EVAL_CHUNK = 8
"""Scenes per unit of a distributed evaluation (`evaluate_units`): one env and generator built per unit."""
UNITS_FILE = "eval_units.jsonl"
"""Where `evaluate_units` appends each finished unit's episodes (what a rerun into the same folder resumes)."""


def make_agent(policy: str | None, agent: str | None) -> Agent:
    """The agent to evaluate: the TD3 policy file `policy`, else the registered agent `agent`; a missing or
    unreadable policy file or an unknown agent raises `CatbenchError` naming the argument."""
    from catbench.agents import get_agent
    from catbench.agents.rl import TD3Agent

    if policy is not None:
        try:
            return TD3Agent(policy)
        except (OSError, CatbenchError, ValueError, RuntimeError) as err:
            raise CatbenchError(f"--policy {policy}: {err}") from None
    try:
        return get_agent(agent)
    except (OSError, ValueError) as err:
        raise CatbenchError(f"--agent {agent}: {err}") from None


def _unit_setup(bank_path: str, policy: str | None, agent: str | None) -> tuple[Agent, Bank]:
    return make_agent(policy, agent), Bank(bank_path)


def _unit(state: tuple[Agent, Bank], unit: tuple[int, list[str], int, int, bool]) -> dict[str, Any]:
    agent, bank = state
    index, ids, seed, sc_rounds, vru = unit
    result = evaluate(agent, bank, seed=seed, scenario_ids=ids, sc_rounds=sc_rounds, vru=vru)
    return {"unit": index, "episodes": list(result.episodes), "skipped": list(result.skipped)}


def _json_default(value: Any) -> Any:
    return value.item()  # numpy scalars


@dataclass(frozen=True)
class _Unit:
    offset: int
    n_episodes: int
    skipped: tuple[str, ...]


def _read_units(path: Path, header: Mapping[str, Any]) -> dict[int, _Unit]:
    """The finished units in `path` (none when it does not exist), by byte offset, read one line at a time; one
    of another evaluation is refused."""
    if not path.is_file():
        return {}
    units: dict[int, _Unit] = {}
    with open(path, "rb") as fh:
        first = fh.readline()
        old = json.loads(first).get("header", {}) if first.strip() else {}
        diff = sorted(k for k in header if old.get(k) != header[k])
        if diff:
            raise CatbenchError(f"{path}: from an evaluation with other settings ({', '.join(diff)}); use a fresh "
                                "--out")  # fmt: skip
        offset = len(first)
        for line in fh:
            try:
                record = json.loads(line)
                units[int(record["unit"])] = _Unit(offset, len(record["episodes"]), tuple(record["skipped"]))
            except (json.JSONDecodeError, KeyError, TypeError):
                pass  # a line cut short by an interruption: that unit runs again
            offset += len(line)
    return units


def evaluate_units(policy: str | None, agent: str | None, bank: Bank, split: str | None, executor, folder,
                   seed: int = 0, limit: int | None = None, sc_rounds: int = 1, vru: bool = False,
                   progress: Callable[[int], None] | None = None) -> EvalResult:  # fmt: skip
    """`evaluate` of the policy file `policy` (or agent `agent`) on `executor` (`catbench.scenario.executor`),
    `EVAL_CHUNK` scenes per unit: the same episodes, as every scene's seeds depend on the scene alone. Each
    finished unit is appended to `folder/UNITS_FILE` as it comes, and a rerun into `folder` runs only the rest."""
    from catbench.io import file_sha256
    from catbench.scenario.executor import raise_failures, run_units

    ids = bank.ids(split)[: max(limit, 0) if limit is not None else None]
    if not ids:
        raise CatbenchError(f"{bank.path}: no scenarios to evaluate in split {split!r}")
    header = {"bank_sha256": bank.sha256, "split": split, "n_scenes": len(ids), "seed": seed, "agent": agent,
              "policy_sha256": file_sha256(policy) if policy else None, "sc_rounds": sc_rounds, "vru": vru,
              "chunk": EVAL_CHUNK}  # fmt: skip
    path = Path(folder) / UNITS_FILE
    done = _read_units(path, header)
    units = [(k, ids[i : i + EVAL_CHUNK], seed, sc_rounds, vru) for k, i in enumerate(range(0, len(ids), EVAL_CHUNK))
             if k not in done]  # fmt: skip
    failed = []
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as f:
        if not done:
            f.write(json.dumps({"header": header}) + "\n")
        setup_args = (str(Path(bank.path).resolve()), policy, agent)
        for outcome in run_units(executor, _unit, units, setup=_unit_setup, setup_args=setup_args):
            if outcome.error is not None:
                failed.append((f"scenes {outcome.unit[1][0]}..{outcome.unit[1][-1]}", outcome.error))
                continue
            f.write(json.dumps(outcome.value, default=_json_default) + "\n")
            f.flush()
            if progress is not None:
                progress(len(outcome.unit[1]))
    raise_failures(failed, len(units), "unit", str(path))
    finished = [unit for _, unit in sorted(_read_units(path, header).items())]
    episodes = UnitEpisodes(path, [u.offset for u in finished], sum(u.n_episodes for u in finished))
    return EvalResult(episodes, eval_summary(episodes), tuple(s for u in finished for s in u.skipped))


def eval_generator_options(sc_rounds: int = 1) -> dict[str, Any]:
    """The safety-critical generator's options: CAT's defaults with N = `sc_rounds` (1: the paper's protocol)."""
    return {**EVAL_GENERATOR[1], "n_ego": int(sc_rounds)}


def completion_interval(values: Sequence[float], z: float = Z95) -> tuple[float, float]:
    """Normal interval of a mean of fractions, clipped to [0, 1]; (nan, nan) when empty."""
    n = len(values)
    if n == 0:
        return (math.nan, math.nan)
    mean = float(np.mean(values))
    half = z * float(np.std(values, ddof=1)) / math.sqrt(n) if n > 1 else math.inf
    return (max(0.0, mean - half), min(1.0, mean + half))


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _counted(k: int, n: int) -> dict[str, Any]:
    return {**count_ci(k, n), "n": n}


class AttackTally:
    """Safety-critical attack accounting, one episode at a time: the share of scenes where CAT's attack landed, and
    the crash rate on landed and on fall-back scenes, each with its Wilson 95 % interval and count;
    `n_attacked_logged` counts the episodes that attacked the logged path instead of the policy's rollout."""

    def __init__(self) -> None:
        self.landed = {True: [0, 0], False: [0, 0]}  # landed or not: [crashes, episodes]
        self.attacked_logged = 0

    def add(self, episode: Mapping[str, Any]) -> None:
        counts = self.landed[bool(episode["attack_landed"])]
        counts[0] += bool(episode["crash"])
        counts[1] += 1
        self.attacked_logged += episode["attacked_trajectory"] == "logged"

    def figures(self) -> dict[str, Any]:
        (hit_crash, hit), (miss_crash, miss) = self.landed[True], self.landed[False]
        return {"attack_landed_rate": _counted(hit, hit + miss), "crash_rate_landed": _counted(hit_crash, hit),
                "crash_rate_fallback": _counted(miss_crash, miss),
                "n_attacked_logged": self.attacked_logged}  # fmt: skip


class SettingTally:
    """One setting's episodes, added one at a time: the counts of its rates (`catbench.bench.metrics`), its route
    completions and the finite mean speeds (24 bytes per episode), and its `AttackTally`."""

    COUNTED = ("crash_vehicle", "crash_vru", "crash_object")

    def __init__(self) -> None:
        self.n = 0
        self.completion, self.speed, self.logged_speed = array("d"), array("d"), array("d")
        self.rates = dict.fromkeys((*RATES.values(), *self.COUNTED), 0)
        self.attack = AttackTally()

    def add(self, episode: Mapping[str, Any]) -> None:
        row = EpisodeRow.from_record(episode)
        self.n += 1
        self.completion.append(row.route_completion)
        for column, flag in {**flags(row), **{c: getattr(row, c) for c in self.COUNTED}}.items():
            self.rates[column] += bool(flag)
        for values, key in ((self.speed, "mean_speed"), (self.logged_speed, "logged_mean_speed")):
            if math.isfinite(episode[key]):
                values.append(episode[key])
        self.attack.add(episode)

    def figures(self) -> dict[str, Any]:
        """{"n", "route_completion", each of `RATES`: {"value", "ci95"}, the vehicle / VRU / object split, and the
        mean speeds (the summary's `speed_ratio` is the ratio of the means: per-episode ratios explode where the
        logged SDC barely moves)}."""
        out: dict[str, Any] = {"n": self.n, "route_completion": {"value": _mean(self.completion),
                                                                  "ci95": list(completion_interval(self.completion))}}
        for name, column in RATES.items():
            out[name] = count_ci(self.rates[column], self.n)
        out.update({f"{c}_rate": self.rates[c] / self.n if self.n else math.nan for c in self.COUNTED})
        out["mean_speed"], out["logged_mean_speed"] = _mean(self.speed), _mean(self.logged_speed)
        out["speed_ratio"] = out["mean_speed"] / out["logged_mean_speed"] if out["logged_mean_speed"] > 0 else math.nan
        return out


def attack_summary(episodes: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """`AttackTally.figures` of one attacked setting's episodes."""
    tally = AttackTally()
    for episode in episodes:
        tally.add(episode)
    return tally.figures()


def eval_summary(episodes: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """{setting: `SettingTally.figures`} for both settings (and the VRU setting where it ran); the attacked ones add
    `AttackTally.figures`. One pass over the episodes, which it does not hold."""
    tallies = {s: SettingTally() for s in (*SETTINGS, VRU_SETTING)}
    for episode in episodes:
        tallies[episode["setting"]].add(episode)
    out = {s: tallies[s].figures() for s in SETTINGS}
    out["safety_critical"].update(tallies["safety_critical"].attack.figures())
    if tallies[VRU_SETTING].n:
        out[VRU_SETTING] = tallies[VRU_SETTING].figures() | tallies[VRU_SETTING].attack.figures()
    return out


def headline(summary: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """{setting: {metric: value}}: the four figures of Table 2 per setting (what the sweep's curves plot)."""
    names = ("route_completion", *RATES)
    return {s: {m: summary[s][m]["value"] for m in names} for s in SETTINGS}


def eval_record(result: EvalResult, resolved: ResolvedBank, seed: int, split: str, n_scenes: int,
                policy: str | None = None, agent: str | None = None, sc_rounds: int = 1) -> dict[str, Any]:  # fmt: skip
    """What `eval --out` writes to `summary.json` (also the sweep, beside each run's final policy): the settings'
    summaries, the policy file's sha256 (a submission names it), the generator and the provenance."""
    import hashlib

    from catbench.bench.provenance import provenance

    return {
        "policy": policy,
        "agent": agent,
        "policy_sha256": hashlib.sha256(Path(policy).read_bytes()).hexdigest() if policy else None,
        "split": split,
        "n_scenes": n_scenes,
        "settings": result.summary,
        "skipped": list(result.skipped),
        "generator": {"name": EVAL_GENERATOR[0], "options": eval_generator_options(sc_rounds), "rounds": sc_rounds,
                      "short_rollouts": "held"},
        **({"vru_generator": {"name": VRU_GENERATOR[0], "options": dict(VRU_GENERATOR[1]), "rounds": 1}}
           if VRU_SETTING in result.summary else {}),
        **provenance(resolved, seed),
    }


def write_outputs(result: EvalResult, out, record: Mapping[str, Any]) -> None:
    """`out/episodes.csv` (`EVAL_COLUMNS`) and `out/summary.json` (`record`), each written atomically."""
    from catbench.bench.generation import nan_to_none
    from catbench.io import write_atomic, write_csv

    out = Path(out)
    write_csv(out / "episodes.csv", EVAL_COLUMNS, result.episodes)
    write_atomic(out / "summary.json", (json.dumps(nan_to_none(dict(record)), indent=1) + "\n").encode())


def table2_markdown(summaries: Mapping[str, Mapping[str, Any]], n_scenes: int, split: str = "test") -> str:
    """A Table-2-shaped markdown table of evaluated policies: per policy (name -> `eval_summary` output) and setting,
    route completion, crash, out-of-road and success rates in per cent."""
    lines = [
        f"Shipped policies in the two settings of `eval` ({n_scenes} {split} scenes; safety-critical = CAT (N=1) "
        "against the policy's own logged-traffic rollout):",
        "",
        "| Policy | Setting | Route completion | Crash rate | Out of road | Success |",
        "|---|---|---|---|---|---|",
    ]
    for name, summary in summaries.items():
        for setting, figures in headline(summary).items():
            cells = [f"{100 * figures[k]:.1f} %" for k in ("route_completion", *RATES)]
            lines.append(f"| {name} | {setting.replace('_', ' ')} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
