"""A leaner TD3 update with SB3's math: the same networks, optimisers, replay buffer and order of operations as
`stable_baselines3.TD3.train`, without what costs time at one update per env step on a CPU.

Per gradient step, as SB3: sample a batch; target actions = clip(actor_target(s') + clip(N(0, 0.2), +-0.5), +-1);
y = r + (1 - done) * gamma * min(Q1', Q2'); critic loss = MSE(Q1, y) + MSE(Q2, y), one Adam step; every
`policy_delay` updates the actor loss -Q1(s, actor(s)).mean(), one Adam step, then Polyak averaging of both target
networks with tau. What changes (measured by `python -m catbench bench train-speed`, see the README):
- the critic's weights do not require gradients during the actor's backward pass (SB3 computes those gradients
  and throws them away: a third of the actor step's matmuls);
- Polyak averaging is one fused `torch._foreach_lerp_` per network instead of a Python loop over tensors;
- no losses are copied to Python (`.item()`) and nothing is logged;
- the learning-rate schedule is read once (catbench's is constant).
The policy file is an ordinary SB3 TD3 archive.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from stable_baselines3 import TD3


class LeanTD3(TD3):
    """`TD3` whose `train` is the leaner update above (same results in distribution, not bit-for-bit)."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._lean_params = None

    def _lean_parameters(self) -> tuple[list, list, list, list]:
        if self._lean_params is None:
            self._lean_params = (
                list(self.critic.parameters()), list(self.critic_target.parameters()),
                list(self.actor.parameters()), list(self.actor_target.parameters()),
            )  # fmt: skip
        return self._lean_params

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        critic_params, critic_target, actor_params, actor_target = self._lean_parameters()
        q_nets = self.critic.q_networks
        target_q_nets = self.critic_target.q_networks
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with torch.no_grad():
                noise = torch.randn_like(data.actions).mul_(self.target_policy_noise)
                noise.clamp_(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(data.next_observations) + noise).clamp_(-1.0, 1.0)
                next_in = torch.cat([data.next_observations, next_actions], dim=1)
                next_q = torch.minimum(target_q_nets[0](next_in), target_q_nets[1](next_in))
                target = data.rewards + (1.0 - data.dones) * self.gamma * next_q
            current_in = torch.cat([data.observations, data.actions], dim=1)
            critic_loss = sum(F.mse_loss(q(current_in), target) for q in q_nets)
            self.critic.optimizer.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic.optimizer.step()
            if self._n_updates % self.policy_delay != 0:
                continue
            for p in critic_params:
                p.requires_grad_(False)
            actor_in = torch.cat([data.observations, self.actor(data.observations)], dim=1)
            actor_loss = -q_nets[0](actor_in).mean()
            self.actor.optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor.optimizer.step()
            for p in critic_params:
                p.requires_grad_(True)
            with torch.no_grad():
                torch._foreach_lerp_(critic_target, critic_params, self.tau)
                torch._foreach_lerp_(actor_target, actor_params, self.tau)
