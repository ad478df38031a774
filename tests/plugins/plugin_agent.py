"""A newcomer's agent in one file: full throttle straight ahead (one registration)."""

from __future__ import annotations

import numpy as np

from catbench.agents import Agent
from catbench.agents.registry import register_agent


class ThrottleAgent(Agent):
    name = "plugin_throttle"

    def act(self, observation, env) -> np.ndarray:
        return np.array([0.0, 1.0], np.float32)


register_agent("plugin_throttle", ThrottleAgent, label="Throttle (plug-in)")
