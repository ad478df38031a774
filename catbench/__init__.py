"""catbench: a benchmark for safety-critical driving on MuJoCo physics (CAT, CoRL 2023, reproduced).

The package registers the Gymnasium env `catbench/CATDrive-v0` by its entry-point string, so nothing heavy
(MuJoCo, torch) is imported until `gym.make` builds one:

    import gymnasium as gym
    import catbench

    gym.register_envs(catbench)  # a no-op that keeps linters from removing the import
    env = gym.make("catbench/CATDrive-v0", bank="/path/to/bank", split="train")

Importing catbench does not import Gymnasium either (a generator or the leaderboard never needs it): when Gymnasium
is not loaded yet, a one-shot import hook registers the env right after Gymnasium's own import, whichever of the two
is imported first.
"""

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

ENV_ID = "catbench/CATDrive-v0"
"""The env's Gymnasium id."""


def _register(gym) -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="catbench.env.drive:CATDriveEnv", max_episode_steps=None)


class _RegisterWithGymnasium(importlib.abc.MetaPathFinder):
    """Finds Gymnasium's spec once (itself leaving `sys.meta_path`) and registers the env after its module ran."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        run = spec.loader.exec_module

        def exec_module(module) -> None:
            run(module)
            _register(module)

        spec.loader.exec_module = exec_module
        return spec


if "gymnasium" in sys.modules:
    _register(sys.modules["gymnasium"])
elif not any(isinstance(f, _RegisterWithGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWithGymnasium())
