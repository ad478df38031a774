"""Stage 3: the Gymnasium driving env, registered as `catbench/CATDrive-v0` by `import catbench` (see there).

import gymnasium as gym
import catbench
gym.register_envs(catbench)
env = gym.make("catbench/CATDrive-v0", bank="/path/to/bank", split="train")
"""

from catbench import ENV_ID
from catbench.env.drive import CATDriveEnv, DriveConfig, default_config, uniform_sampler
from catbench.scenario.traffic import AgentFuture, TrafficOverride, apply_traffic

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
