"""Generators by name, each beside its label and its benchmark methods, behind one interface:
`generate(scenario, ego_buffer, rng) -> AdversarialPlan`.

    from catbench.adversary import get_generator
    gen = get_generator("cat", n_ego=5, check_every=5)
    plan = gen.generate(scenario, buffer, np.random.default_rng(0))
    obs, info = env.reset(options={"scenario_id": scenario.scenario_id, "traffic": plan.to_traffic(scenario)})

Names: `raw` (the log, unchanged), `cat` (Algorithm 1), `open_loop` (CAT against the logged ego path only),
`rule` (appendix F), `m2i` (M2I-adv), `strive` (STRIVE-like latent optimisation of a CVAE), `cat_vru` (CAT with a
pedestrian or cyclist opponent from the VRU prior: `cat_vru1`, `cat_vru5`) and `rule_vru` (a straight VRU crossing).
Every generator takes its learned model as `prior=` (the traffic prior; strive's CVAE), defaulting to the shipped
one, loaded once per process; generators without one accept and ignore it.

Entries are `catbench.registry` entries (one type for generators, agents and pipelines): factories are
"module:attribute" strings resolved at first use, so looking up `raw` never imports torch. A new generator joins
with one call in a module that the `catbench.generators` entry-point group names (an installed plug-in), and
becomes a benchmark method (`python -m catbench bench generation --methods NAME`) under its own name, one round,
with its label; `weights=` declares the files it loads by default (digested in `run.json`):

    register_generator("mine", "mypackage.mine:MineGenerator", label="Mine (adv)", weights=PRIOR)

`methods=` gives a generator several benchmark methods instead (CAT's `cat1`, `cat5`, ...): `MethodSpec`s naming it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.plan import AdversarialPlan, logged_plan
from catbench.registry import Entry, Ref, Registry
from catbench.scenario.types import Scenario


@runtime_checkable
class Generator(Protocol):
    """What every generator is: a `name` and `generate` (`isinstance` tells one from a plain traffic provider)."""

    name: str

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan: ...


class RawGenerator:
    """The `raw` generator: the logged opponent future, unchanged (`plan.to_traffic` overrides nothing)."""

    def __init__(self, prior: object | None = None, name: str = "raw"):
        """`prior` is unused: accepted so that every generator is built with the same arguments."""
        self.name = name

    def generate(
        self, scenario: Scenario, ego_buffer: EgoRolloutBuffer | None, rng: np.random.Generator
    ) -> AdversarialPlan:
        return logged_plan(scenario, method=self.name)


@dataclass(frozen=True)
class MethodSpec:
    """A benchmark method: a registered generator with options, run for some generate-drive rounds.

    Attributes:
      name: the method's name in tables and `summary.json` ("cat5").
      generator: the registry name of its generator ("cat").
      options: keyword options of the generator.
      rounds: generate-drive rounds; success is the last round's.
      label: the row label of the paper's Table 1.
    """

    name: str
    generator: str
    options: Mapping[str, Any] = field(default_factory=dict)
    rounds: int = 1
    label: str = ""


@dataclass(frozen=True)
class GeneratorEntry(Entry):
    """A registered generator (`catbench.registry.Entry`: factory, label, the options its name fixes, weight
    files) and its benchmark methods."""

    methods: tuple[MethodSpec, ...] = ()


GENERATORS: Registry[GeneratorEntry] = Registry("generator")
"""Entries by generator name; add with `register_generator`."""

PRIOR = {"prior": "catbench.prior.predictor:default_weights_path"}
"""The traffic prior's weights, loaded by default by the generators built on it."""


def register_generator(
    name: str,
    factory: Ref,
    *,
    label: str = "",
    options: Mapping[str, Any] | None = None,
    methods: tuple[MethodSpec, ...] = (),
    weights: Mapping[str, Ref] | None = None,
) -> None:
    """Add a generator: `factory(**options) -> Generator` or a "module:attribute" path to one; `options` are
    fixed by the name (e.g. `open_loop=True`); `methods` its benchmark methods (default: itself, one round);
    `weights` the files it loads unless given `prior=` (see `catbench.registry.Entry`)."""
    if name in GENERATORS.registered():
        raise ValueError(f"generator {name!r} is already registered")
    wrong = [m.name for m in methods if m.generator != name]
    if wrong:
        raise ValueError(f"generator {name!r}: methods {', '.join(wrong)} name another generator")
    existing = _methods_of(GENERATORS.registered())  # not loading plug-ins: this may be one registering itself
    taken = [m for m in (m.name for m in methods) if m in existing]
    if not methods and name in existing:
        taken = [name]
    if taken:
        raise ValueError(f"generator {name!r}: benchmark method(s) {', '.join(taken)} already exist")
    GENERATORS.register(
        GeneratorEntry(name, factory, label or name, dict(options or {}), dict(weights or {}), methods=tuple(methods))
    )


def unregister_generator(name: str) -> None:
    """Remove a generator and its methods (a plug-in's or a test's registration)."""
    GENERATORS.unregister(name)


def get_generator(name: str, **options: Any) -> Generator:
    """A generator by registry name, configured with keyword options; unknown names list the known ones."""
    return GENERATORS.entry(name).build(**options)


def _methods_of(entries: Mapping[str, GeneratorEntry]) -> dict[str, MethodSpec]:
    out: dict[str, MethodSpec] = {}
    for name, entry in entries.items():
        for spec in entry.methods or (MethodSpec(name, name, {}, 1, entry.label),):
            out[spec.name] = spec
    return out


def benchmark_methods() -> dict[str, MethodSpec]:
    """Every benchmark method, in registration order: each generator's `methods`, else the generator itself
    (installed plug-ins included)."""
    return _methods_of(GENERATORS)


class MethodTable(Mapping[str, MethodSpec]):
    """A live read-only view of `benchmark_methods()`: registrations made after import show up."""

    def __getitem__(self, name: str) -> MethodSpec:
        return benchmark_methods()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(benchmark_methods())

    def __len__(self) -> int:
        return len(benchmark_methods())


_CAT = "catbench.adversary.cat:CATGenerator"
register_generator("raw", RawGenerator, label="Raw data")
register_generator("rule", "catbench.adversary.rule:RuleGenerator", label="Rule-based")
register_generator("m2i", "catbench.adversary.m2i:M2IGenerator", label="M2I (adv)", weights=PRIOR)
register_generator("strive", "catbench.adversary.strive:StriveGenerator", label="STRIVE-like",
                   weights={"strive_cvae": "catbench.prior.cvae:default_weights_path"})  # fmt: skip
register_generator(
    "cat",
    _CAT,
    label="CAT",
    weights=PRIOR,
    methods=(
        MethodSpec("cat1", "cat", {"n_ego": 1}, 1, "CAT (N=1)"),
        MethodSpec("cat5", "cat", {"n_ego": 5}, 5, "CAT (N=5)"),
        # Not run by default: CAT (N=5) scoring and playing the prior's decoded positions as they are, as the
        # release does (docs/paper_vs_release.md), which shows what kinematic tracking changes.
        MethodSpec("cat5_untracked", "cat", {"n_ego": 5, "kinematic_tracking": False}, 5,
                   "CAT (N=5), untracked candidates (the release)"),
        # Not run by default: only candidates whose box never crosses a road edge, what keeping on the road costs.
        MethodSpec("cat5_onroad", "cat", {"n_ego": 5, "filter_offroad": True}, 5,
                   "CAT (N=5), on-road candidates only"),
        # Realism-aware CAT: only candidates the train logs' per-plan realism model calls realistic (the model is
        # passed by `bench generation` as `realism=`; catbench.bench.realism.model).
        MethodSpec("cat1_real", "cat", {"n_ego": 1, "realistic_only": True}, 1, "CAT (N=1), realistic candidates"),
        MethodSpec("cat5_real", "cat", {"n_ego": 5, "realistic_only": True}, 5, "CAT (N=5), realistic candidates"),
    ),
)  # fmt: skip
register_generator("open_loop", _CAT, label="CAT (open loop)", options={"name": "open_loop", "open_loop": True},
                   weights=PRIOR)  # fmt: skip
VRU_PRIOR = {"vru_prior": "catbench.prior.vru:default_vru_weights_path"}
"""The VRU prior's weights (catbench.prior.vru), loaded by default by `cat_vru`."""
register_generator(
    "cat_vru",
    "catbench.adversary.cat_vru:CATVRUGenerator",
    label="CAT-VRU",
    weights=VRU_PRIOR,
    methods=(
        MethodSpec("cat_vru1", "cat_vru", {"n_ego": 1}, 1, "CAT-VRU (N=1)"),
        MethodSpec("cat_vru5", "cat_vru", {"n_ego": 5}, 5, "CAT-VRU (N=5)"),
    ),
)
register_generator("rule_vru", "catbench.adversary.rule_vru:RuleVRUGenerator", label="Rule-based VRU")
