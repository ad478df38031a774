"""catbench: a benchmark for safety-critical driving on MuJoCo physics (CAT, CoRL 2023, reproduced).

Importing the package registers the Gymnasium env `catbench/CATDrive-v0` by its entry-point string, so nothing
heavy (MuJoCo, torch) is imported until `gym.make` builds one:

    import gymnasium as gym
    import catbench

    gym.register_envs(catbench)  # a no-op that keeps linters from removing the import
    env = gym.make("catbench/CATDrive-v0", bank="/path/to/bank", split="train")
"""

__version__ = "0.1.0"

ENV_ID = "catbench/CATDrive-v0"
"""The env's Gymnasium id."""


def _register_envs() -> None:
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="catbench.env.drive:CATDriveEnv", max_episode_steps=None)


_register_envs()
