"""`ReplayAgent`: the ego follows its logged trajectory exactly, so that its crashes measure the scenario itself
(logged traffic gives none; a generated opponent that hits the logged ego path does)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from catbench.agents.base import Agent, drive_env


class ReplayAgent(Agent):
    """Log replay: the env runs with `ego_control="replay"`; the action is ignored, so it is zero."""

    name = "replay"
    ego_control = "replay"

    def reset(self, env: gym.Env, seed: int | None = None) -> None:
        base = drive_env(env)
        if base.ego_control != "replay":
            raise ValueError(f"ReplayAgent needs an env built with ego_control='replay', got {base.ego_control!r}")

    def act(self, observation: np.ndarray, env: gym.Env) -> np.ndarray:
        return np.zeros(2, np.float32)
