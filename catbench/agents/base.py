"""The agent interface: an agent maps the env's observation (and, for rule-based agents, the env's state) to an
action in the env's normalised action space.

Why agents may read the env: the baselines of the paper are not learned. The IDM follows the route and reads the
other agents' boxes, as MetaDrive's IDM policy reads its simulator; a learned policy reads only the observation.
Agents read the *unwrapped* `CATDriveEnv` (`env.unwrapped`), so they work under any Gymnasium wrapper.

An agent declares how the env must drive the ego (`ego_control`): "policy" (the action drives the bicycle model)
or "replay" (the ego follows its log and the action is ignored). The rollout runner builds the env accordingly.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import gymnasium as gym
import numpy as np

from catbench.env.drive import CATDriveEnv


def drive_env(env: gym.Env) -> CATDriveEnv:
    """The `CATDriveEnv` under any wrappers; a clear error for any other env."""
    base = env.unwrapped
    if not isinstance(base, CATDriveEnv):
        raise TypeError(f"agents drive a CATDriveEnv, got {type(base).__name__}")
    return base


class Agent(ABC):
    """A driving agent.

    Attributes:
      name: the registry name ("replay", "idm", ...).
      ego_control: how the env must drive the ego for this agent ("policy" or "replay").
    """

    name: ClassVar[str] = ""
    ego_control: ClassVar[str] = "policy"

    def reset(self, env: gym.Env, seed: int | None = None) -> None:  # noqa: B027 (optional hook)
        """Called after every `env.reset`, before the first `act` of the episode; `seed` is the episode's seed
        (stochastic agents draw from it, deterministic ones ignore it)."""

    @abstractmethod
    def act(self, observation: np.ndarray, env: gym.Env) -> np.ndarray:
        """The action (float32 [2] in [-1, 1]) for the current step."""
