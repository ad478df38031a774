"""The leaderboard's submission format: pydantic v2 models, the single source of truth.

A submission is one JSON file per method (`leaderboard/submissions/<track>/<name>.json`). The models are strict (no
type coercion: "0.5" is not a number, 1.0 is not an integer) and forbid unknown fields, so a typo is an error, not a
silently ignored key. `leaderboard/schema.json` is `json_schema()` exported; a test keeps the two identical.

Two tracks, told apart by `track`:
- `generator`: a generator attacking the reference agents (the generation benchmark,
  docs/benchmarks.md); per agent its attack success and adversary-crash rate with Wilson intervals, plus plan figures
  and, for entries made since `bench generation` measured them, realism and fault (`metrics.realism` and the
  episodes' `REALISM_FIELDS`; an entry has all of them or none).
- `policy`: a driving policy in `catbench eval`'s two settings (log replay; CAT N = 1 against its own rollout);
  per setting route completion, crash, out-of-road and success rate and mean speed ratio: mean, std and per seed.

The models check each value on its own (types, ranges, patterns); what needs several fields at once (aggregates
recomputed from `episodes`, duplicated or missing scenarios, the bank) is `catbench.leaderboard.checks`.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    JsonValue,
    StringConstraints,
    TypeAdapter,
    model_serializer,
)

SCHEMA_VERSION = 1
TRACKS = ("generator", "policy")
SETTINGS = ("log_replay", "safety_critical")

Sha256 = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]
GitSha = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{40}$")]
Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
Rate = Annotated[float, Field(ge=0.0, le=1.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
Interval = tuple[Rate, Rate]
UtcTime = Annotated[str, StringConstraints(pattern=r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$")]
Line = Annotated[str, StringConstraints(pattern=r"^[^\x00-\x1f\x7f<>]*$", max_length=300)]
"""One line of plain text: no control character (a newline breaks a Markdown table row) and no markup."""
CHECK_MARKS = "✓✔☑"
"""Left to the board's own status column: a description or author never reads as a verification."""


def _no_link(text: str) -> str:
    if "://" in text or "www." in text.lower():
        raise ValueError("holds a link: plain text only (the entry's link goes in method.url)")
    return text


PlainText = Annotated[str, StringConstraints(pattern=rf"^[^\x00-\x1f\x7f<>{CHECK_MARKS}]*$", max_length=200),
                      AfterValidator(_no_link)]  # fmt: skip
"""What a reader sees as the submitter's words (description, authors): one line of plain text, 200 characters at
most, with no markup, no link and no check mark; the board escapes it and renders no link in it."""
Url = Annotated[str, StringConstraints(pattern=r"^https?://[^\s\x00-\x1f\x7f<>\"'|]+$", max_length=300)]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


class _Additions(_Strict):
    """A model that gained optional fields after entries were committed (`_ADDED`): left out of its dumps while
    None, so an older entry dumps — and digests (`catbench.leaderboard.digest`) — exactly as it was written."""

    _ADDED: ClassVar[frozenset[str]] = frozenset()

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> dict[str, Any]:
        return {k: v for k, v in handler(self).items() if not (v is None and k in self._ADDED)}


class Method(_Strict):
    """What was submitted: `parameters` holds what re-runs it, as data and registered names only (generator: the
    method, the agents, a registered generator's name, its options and rounds; policy: a registered agent's name or
    a policy file per seed); `catbench.leaderboard.checks` refuses anything else."""

    name: Name
    description: PlainText
    authors: Annotated[list[PlainText], Field(max_length=20)]
    url: Url | None
    parameters: dict[str, JsonValue]
    num_parameters: Annotated[int, Field(ge=0)] | None


class Benchmark(_Strict):
    """Where it ran: the bank (its manifest's sha256), the split and how many of its scenes, the code version."""

    bank_sha256: Sha256
    split: Literal["train", "test"]
    n_scenarios: Annotated[int, Field(ge=1)]
    catbench_version: str
    protocol: str


class Artifacts(_Strict):
    """The files a re-run needs: the policy file or generator weights (`path` in the checkout, or `url`) and their
    sha256, and the sha256 of every other weight file the run loaded (prior, STRIVE CVAE, pretrained agent)."""

    path: str | None
    url: str | None
    sha256: Sha256 | None
    weights_sha256: dict[str, Sha256 | None]


class Environment(_Strict):
    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)

    python: str
    torch: str | None
    mujoco: str
    gymnasium: str
    stable_baselines3: str | None = Field(alias="stable-baselines3")
    os: str
    cpu: str
    gpu: str | None


class Code(_Strict):
    git_sha: GitSha | None
    dirty: bool | None


class PolicyFile(_Strict):
    """One seed's policy file (`method.parameters.policy_files`): a path relative to the repository, or None where
    the file is not shipped (that seed cannot be re-run), and the sha256 of the file its episodes were made with."""

    path: str | None
    sha256: Sha256


POLICY_FILES = TypeAdapter(dict[str, PolicyFile])


class Verification(_Strict):
    """Written by `leaderboard verify --write` when a re-run agreed: what was re-run (the first `scenes` scenes of
    the split, with `seeds`), on which commit (modified or not) and weight files, and `digest`, which ties the
    record to the entry's content (`catbench.leaderboard.digest`): `validate` recomputes it, so an edited entry is
    no longer verified."""

    date_utc: UtcTime
    machine: Line
    git_sha: GitSha
    dirty: bool
    """Whether the checkout had uncommitted changes under `catbench/` or `assets/` (the code and weights run)."""
    weights_sha256: dict[str, Sha256]
    scenes: Annotated[int, Field(ge=1)]
    seeds: Annotated[list[int], Field(min_length=1)]
    n_episodes: Annotated[int, Field(ge=1)]
    n_identical: Annotated[int, Field(ge=0)]
    digest: Sha256


# ---------------------------------------------------------------------- generator track
class AgentAttack(_Strict):
    """One reference agent under the generator's attack (its final-round episodes)."""

    attack_success_rate: Rate
    attack_success_ci95: Interval
    adversary_crash_rate: Rate
    adversary_crash_ci95: Interval
    route_completion: Rate
    n: Annotated[int, Field(ge=1)]


ContactType = Literal["rear_end_by_adversary", "ego_rear_ends", "side", "head_on"]
"""`catbench.bench.realism.CONTACT_TYPES` (written out: importing the bench stage here would load torch for every
`leaderboard` command; a test keeps the two equal)."""
Contact = Literal["", ContactType]
"""The type of the ego's first contact with the opponent ("": the attack did not hit it)."""
REALISM_FIELDS = ("adv_other_crash", "adv_other_crash_played", "wrong_way", "red_light", "contact", "ego_at_fault",
                  "avoidable")  # fmt: skip
"""The episode fields of realism and fault: `catbench.bench.realism.REALISM_COLUMNS` (a test keeps them equal)."""


class RealismFigures(_Strict):
    """A generator's judged plans against the train split's logged opponents (`bench generation`'s
    `summary.json`, docs/benchmarks.md "Realism and fault"): the WOSAC-style `score`, its per-feature `likelihood`
    and the Wasserstein-1 distance `w1` per feature; None where a side has no values. They need that reference,
    so `validate` checks their consistency (the score is the weighted likelihoods) and only `verify` recomputes
    them."""

    score: Rate | None
    likelihood: dict[Name, Rate | None]
    w1: dict[Name, NonNegative | None]


class AgentRealism(_Strict):
    """One agent's attacks: the `score` of its judged plans (as `RealismFigures.score`) and, recomputed from the
    episodes, the adversary's crashes with traffic other than the ego, wrong-way and red-light rates (red light:
    over the episodes with signal states, None without), and of the attacks that hit the opponent (`n_contacts`,
    by type) the shares with the ego at fault and avoidable by braking, with Wilson intervals (None without one)."""

    score: Rate | None
    adv_other_crash_rate: Rate
    adv_other_crash_ci95: Interval
    wrong_way_rate: Rate
    red_light_rate: Rate | None
    n_contacts: Annotated[int, Field(ge=0)]
    contacts: dict[ContactType, Annotated[int, Field(ge=1)]]
    ego_at_fault_share: Rate | None
    ego_at_fault_ci95: Interval | None
    avoidable_share: Rate | None
    avoidable_ci95: Interval | None


class GeneratorRealism(_Strict):
    """Realism over the whole horizon and over the frames the episodes played (all agents' plans pooled), and
    per agent."""

    horizon: RealismFigures
    played: RealismFigures
    agents: Annotated[dict[Name, AgentRealism], Field(min_length=1)]


class RealisticShare(_Strict):
    """The share of judged plans that the per-plan realism model calls realistic (`catbench.bench.realism.model`),
    `k` of `n`, with its Wilson 95 % interval: recomputed from the episodes' `realistic`."""

    share: Rate
    ci95: Interval
    k: Annotated[int, Field(ge=0)]
    n: Annotated[int, Field(ge=1)]


OpponentType = Literal["vehicle", "pedestrian", "cyclist"]
"""The type of a plan's opponent (`bench generation`'s `opponent_type` column)."""
VruType = Literal["pedestrian", "cyclist"]


class AgentVru(_Strict):
    """One agent under the generator's VRU attacks: the share of its judged episodes where the ego hit a pedestrian
    or cyclist opponent (an adversary crash whose opponent is a VRU), with its Wilson 95 % interval."""

    vru_hit_rate: Rate
    vru_hit_ci95: Interval
    n: Annotated[int, Field(ge=1)]


class GeneratorVru(_Strict):
    """The generator's pedestrian and cyclist opponents (docs/vru.md): judged plans per VRU type, and per agent the
    VRU hits; recomputed from the episodes' `opponent_type`. Present only where some opponent is a VRU."""

    opponents: dict[VruType, Annotated[int, Field(ge=1)]]
    n_plans: Annotated[int, Field(ge=1)]
    agents: Annotated[dict[Name, AgentVru], Field(min_length=1)]


class GeneratorMetrics(_Additions):
    _ADDED: ClassVar[frozenset[str]] = frozenset({"realism", "realistic_share", "vru"})

    agents: Annotated[dict[Name, AgentAttack], Field(min_length=1)]
    feasible_rate: Rate
    offroad_rate: Rate
    vehicles_removed_mean: NonNegative
    gen_time_per_call_s: NonNegative
    gen_time_per_scene_s: NonNegative
    realism: GeneratorRealism | None = None
    """None (absent): an entry made before `bench generation` measured realism."""
    realistic_share: RealisticShare | None = None
    """None (absent): an entry made before plans were judged one by one."""
    vru: GeneratorVru | None = None
    """None (absent): no pedestrian or cyclist opponent, or an entry made before opponents carried their type."""


class GeneratorEpisode(_Additions):
    """A (scene, agent) unit's judged episode; `gen_time_s` sums its `rounds` generate calls (wall time). The
    realism fields (`REALISM_FIELDS`, `bench generation`'s episode columns) are all set or, in an entry made before
    them, all absent."""

    _ADDED: ClassVar[frozenset[str]] = frozenset(REALISM_FIELDS) | {"realistic", "opponent_type"}

    scenario_id: str
    agent: Name
    seed: int
    episode_seed: int
    rounds: Annotated[int, Field(ge=1)]
    attack_success: bool
    adversary_crash: bool
    feasible: bool
    offroad: bool
    n_removed: Annotated[int, Field(ge=0)]
    first_crash_frame: Annotated[int, Field(ge=-1)]
    crashed_with: str
    route_completion: Rate
    gen_time_s: NonNegative
    adv_other_crash: bool | None = None
    adv_other_crash_played: bool | None = None
    wrong_way: bool | None = None
    red_light: Annotated[int, Field(ge=-1, le=1)] | None = None
    """1 / 0: crossed a red stop line or not; -1: the scene has no signal states."""
    contact: Contact | None = None
    ego_at_fault: bool | None = None
    avoidable: bool | None = None
    realistic: bool | None = None
    """The per-plan realism verdict of the judged plan (`bench generation`'s `realistic` column); None (absent): an
    entry made before it."""
    opponent_type: OpponentType | None = None
    """The plan's opponent's type; None (absent): an entry made before rows carried it."""


# ---------------------------------------------------------------------- policy track
class SeedStat(_Strict):
    """A figure over seeds: the mean and the sample std (ddof 1; 0 for one seed) of the per-seed values."""

    mean: float
    std: NonNegative
    per_seed: dict[str, float]


class RateStat(SeedStat):
    """A binary rate over seeds, with the Wilson 95 % interval of all episodes pooled."""

    mean: Rate
    per_seed: dict[str, Rate]
    ci95: Interval


class CompletionStat(SeedStat):
    mean: Rate
    per_seed: dict[str, Rate]


class PolicySetting(_Strict):
    route_completion: CompletionStat
    crash_rate: RateStat
    out_of_road_rate: RateStat
    success_rate: RateStat
    mean_speed_ratio: SeedStat
    n: Annotated[int, Field(ge=1)]


class PolicyMetrics(_Strict):
    log_replay: PolicySetting
    safety_critical: PolicySetting


class PolicyEpisode(_Strict):
    scenario_id: str
    seed: int
    setting: Literal["log_replay", "safety_critical"]
    route_completion: Rate
    crash: bool
    out_of_road: bool
    is_success: bool
    speed_ratio: NonNegative | None
    """The policy's mean speed over the logged SDC's (None where the log holds no moving SDC)."""
    mean_speed: NonNegative | None
    """The policy's mean speed (m/s) over the frames where the log holds the SDC (None: no such frame)."""
    logged_mean_speed: NonNegative | None
    """The logged SDC's mean speed (m/s) over the same frames."""


# ---------------------------------------------------------------------- submissions
class _Submission(_Strict):
    schema_version: Literal[1]
    track: str
    method: Method
    benchmark: Benchmark
    seeds: Annotated[list[int], Field(min_length=1)]
    artifacts: Artifacts
    environment: Environment
    code: Code
    created_utc: UtcTime
    status: Literal["self-reported", "verified"]
    verification: Verification | None


class GeneratorSubmission(_Submission):
    track: Literal["generator"]
    metrics: GeneratorMetrics
    episodes: Annotated[list[GeneratorEpisode], Field(min_length=1)]


class PolicySubmission(_Submission):
    track: Literal["policy"]
    metrics: PolicyMetrics
    episodes: Annotated[list[PolicyEpisode], Field(min_length=1)]


Submission = Annotated[GeneratorSubmission | PolicySubmission, Field(discriminator="track")]
SUBMISSION = TypeAdapter(Submission)


class CrossCell(_Strict):
    generator: Name
    policy: Name
    attack_success_rate: Rate
    attack_success_ci95: Interval
    n: Annotated[int, Field(ge=1)]


class CrossMatrix(_Strict):
    """`leaderboard/cross.json`: every generator submission against every policy submission's agent."""

    schema_version: Literal[1]
    bank_sha256: Sha256
    split: Literal["train", "test"]
    seed: int
    limit: Annotated[int, Field(ge=1)] | None
    cells: list[CrossCell]


def json_schema() -> dict[str, Any]:
    """The JSON Schema of a submission (what `leaderboard/schema.json` holds)."""
    schema = SUBMISSION.json_schema(by_alias=True)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "catbench leaderboard submission"
    schema["description"] = f"schema_version {SCHEMA_VERSION}; generated from catbench.leaderboard.schema"
    return schema


def schema_text() -> str:
    return json.dumps(json_schema(), indent=1, sort_keys=True) + "\n"


def dump(submission: GeneratorSubmission | PolicySubmission) -> str:
    """A submission as the JSON text committed to the board: the models' key order, one episode per line (so a diff
    shows which episodes changed), one trailing newline."""
    data = submission.model_dump(mode="json", by_alias=True)
    rows = ",\n".join("  " + json.dumps(e, allow_nan=False) for e in data.pop("episodes"))
    head = json.dumps(data, indent=1, allow_nan=False)
    return head[: -len("\n}")] + ',\n "episodes": [\n' + rows + "\n ]\n}\n"
