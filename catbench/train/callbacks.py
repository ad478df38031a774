"""The Stable-Baselines3 callback through which training feeds CAT's loop (`catbench.adversary.loop.AttackLoop`).

At every env step it keeps the executed action and the actor's action at the observation it was taken at (SB3 has
not stepped `_last_obs` yet when callbacks run); at every episode end it sums their log-densities under the
exploration noise once (one vectorised call instead of one per step, see docs/measured.md, "Training speed"),
puts the sum (Algorithm 1's log P^Ego) in the episode's `info["action_log_likelihood"]` and adds the driven
trajectory with it to the loop's ego buffer (Algorithm 1's last line). The noise is the model's own `action_noise`,
the one the actions were drawn with. Warm-up steps (uniform random actions, no Gaussian) make the episode's
likelihood unknown (NaN).
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from catbench.adversary.loop import AttackLoop


class EgoBufferCallback(BaseCallback):
    """Feeds `loop` every finished training episode; with `likelihood`, with its summed action log-likelihood."""

    def __init__(self, loop: AttackLoop, likelihood: bool = False):
        super().__init__()
        self.loop = loop
        self.likelihood = likelihood
        self._warmup_in_episode = False
        self._actions: list[np.ndarray] = []
        self._means: list[np.ndarray] = []

    def _on_step(self) -> bool:
        if self.likelihood:
            self.accumulate(self.locals["actions"][0])
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                if self.likelihood:
                    info["action_log_likelihood"] = self.take_log_likelihood()
                trajectory = info.get("ego_trajectory")
                if trajectory is not None:
                    self.loop.observe(str(info["scenario_id"]), trajectory, info.get("action_log_likelihood"))
        return True

    def accumulate(self, action: np.ndarray) -> None:
        """Keep the step's executed action and the actor's mean at its observation (a warm-up step: unknown)."""
        model = self.model
        if model.num_timesteps - 1 < model.learning_starts:
            self._warmup_in_episode = True
            return
        with torch.no_grad():
            obs = torch.as_tensor(model._last_obs, dtype=torch.float32, device=model.device)
            mean = model.actor(obs).cpu().numpy()
        self._actions.append(np.asarray(action, np.float64).reshape(-1))
        self._means.append(mean.astype(np.float64).reshape(-1))

    def take_log_likelihood(self) -> float:
        """The episode's summed action log-likelihood under the exploration noise (clip-aware), and a fresh start."""
        from catbench.agents.rl import action_log_likelihood

        if self._warmup_in_episode:
            value = float("nan")
        elif not self._actions:
            value = 0.0
        else:
            std = float(self.model.action_noise._sigma[0])
            value = action_log_likelihood(np.stack(self._actions), np.stack(self._means), std=std)
        self._warmup_in_episode, self._actions, self._means = False, [], []
        return value


__all__ = ["EgoBufferCallback"]
