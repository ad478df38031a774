"""Generators by name, behind one interface: `generate(scenario, ego_buffer, rng) -> AdversarialPlan`.

    from catbench.adversary import get_generator
    gen = get_generator("cat", n_ego=5, check_every=5)
    plan = gen.generate(scenario, buffer, np.random.default_rng(0))
    obs, info = env.reset(options={"scenario_id": scenario.scenario_id, "traffic": plan.to_traffic(scenario)})

Names: `raw` (the log, unchanged), `cat` (Algorithm 1), `open_loop` (CAT against the logged ego path only),
`rule` (appendix F), `m2i` (M2I-adv), `strive` (STRIVE-like latent optimisation of a CVAE, `model=`).
Later generators join with `register_generator(name, factory)`.
Generators that need the traffic prior take `prior=` (default: the shipped one, loaded once per process).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from catbench.adversary.buffer import EgoRolloutBuffer
from catbench.adversary.cat import CATGenerator
from catbench.adversary.m2i import M2IGenerator
from catbench.adversary.plan import AdversarialPlan, logged_plan
from catbench.adversary.rule import RuleGenerator
from catbench.adversary.strive import StriveGenerator
from catbench.scenario.types import Scenario


class Generator(Protocol):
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
        start = time.perf_counter()
        plan = logged_plan(scenario, method=self.name)
        return plan.replace(wall_time_s=time.perf_counter() - start)


def _open_loop(**options: Any) -> CATGenerator:
    return CATGenerator(name="open_loop", open_loop=True, **options)


GENERATORS: dict[str, Callable[..., Generator]] = {
    "raw": RawGenerator,
    "cat": CATGenerator,
    "open_loop": _open_loop,
    "rule": RuleGenerator,
    "m2i": M2IGenerator,
    "strive": StriveGenerator,
}
"""Factory per generator name; each takes keyword options (see its config class)."""


def register_generator(name: str, factory: Callable[..., Generator]) -> None:
    """Add a generator under a new name (e.g. a learned one living in its own module)."""
    if name in GENERATORS:
        raise ValueError(f"generator {name!r} is already registered")
    GENERATORS[name] = factory


def get_generator(name: str, **options: Any) -> Generator:
    """A generator by registry name, configured with keyword options; unknown names list the known ones."""
    try:
        factory = GENERATORS[name]
    except KeyError:
        raise ValueError(f"unknown generator {name!r}; known: {', '.join(sorted(GENERATORS))}") from None
    return factory(**options)
