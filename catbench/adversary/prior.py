"""What the generators need from a traffic prior, as a protocol, and the shipped prior as the default.

`catbench.prior.TrafficPrior` satisfies it; unit tests use small deterministic doubles.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from catbench.scenario.types import Scenario


class TrafficPrior(Protocol):
    def predict(self, scenario: Scenario, agent_index: int, num_modes: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """(trajectories [M, 80, 3] x, y, yaw of frames 11..90 in the scenario frame, probs [M] summing to 1)."""
        ...


class ConditionalPrior(TrafficPrior, Protocol):
    def predict_batch(self, requests: list, num_modes: int = 32) -> list[tuple[np.ndarray, np.ndarray]]:
        """`predict` for many `catbench.prior.predictor.Request`s (conditional ones included) in one call."""
        ...


def default_prior() -> ConditionalPrior:
    """The shipped traffic prior (`assets/prior/prior.pt`, loaded once per process)."""
    from catbench.prior.predictor import load_default_prior

    return load_default_prior()
