"""Stage 5: adversarial generators and the ego rollout buffer.

`get_generator(name, **options).generate(scenario, ego_buffer, rng) -> AdversarialPlan`; see `registry`.
"""

from catbench.adversary.buffer import EgoRollout, EgoRolloutBuffer, EgoRollouts
from catbench.adversary.plan import AdversarialPlan
from catbench.adversary.registry import (
    GENERATORS,
    Generator,
    MethodSpec,
    benchmark_methods,
    get_generator,
    register_generator,
    unregister_generator,
)

__all__ = [
    "GENERATORS",
    "AdversarialPlan",
    "EgoRollout",
    "EgoRolloutBuffer",
    "EgoRollouts",
    "Generator",
    "MethodSpec",
    "benchmark_methods",
    "get_generator",
    "register_generator",
    "unregister_generator",
]
