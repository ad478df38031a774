"""Stage 3: the Gymnasium driving env, registered as `catbench/CATDrive-v0` on import.

import gymnasium as gym
import catbench.env  # registers the env
env = gym.make("catbench/CATDrive-v0", bank="/path/to/bank", split="train")
"""

import gymnasium as gym

from catbench.env.drive import CATDriveEnv, DriveConfig, default_config, uniform_sampler
from catbench.env.traffic import AgentFuture, TrafficOverride, apply_traffic

ENV_ID = "catbench/CATDrive-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="catbench.env.drive:CATDriveEnv", max_episode_steps=None)

__all__ = [
    "ENV_ID",
    "AgentFuture",
    "CATDriveEnv",
    "DriveConfig",
    "TrafficOverride",
    "apply_traffic",
    "default_config",
    "uniform_sampler",
]
