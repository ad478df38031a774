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
- the learning-rate schedule is read once (catbench's is constant);
- Adam is torch's fused kernel (`fused=True`: one call per network instead of ~10 tensor ops per parameter;
  the same update rule, up to float rounding), kept across checkpoint restores;
- a batch is gathered with `index_select` from zero-copy torch views of the replay buffer, with the indices
  SB3 would draw (`np.random.randint` on numpy's global state, which SB3 seeds), instead of numpy fancy
  indexing plus a copy per field.
The policy file is an ordinary SB3 TD3 archive.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import TD3


class LeanTD3(TD3):
    """`TD3` whose `train` is the leaner update above (same results in distribution, not bit-for-bit)."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._lean_params = None
        self._buffer_views: tuple[object, list[torch.Tensor]] | None = None
        for net in (self.actor, self.critic):
            net.optimizer = torch.optim.Adam(net.parameters(), lr=self.lr_schedule(1), fused=True)

    def set_parameters(self, *args, **kwargs) -> None:
        """SB3's, then the fused Adam again: a loaded optimiser state brings its saved flags along."""
        super().set_parameters(*args, **kwargs)
        for net in (self.actor, self.critic):
            for group in net.optimizer.param_groups:
                group["fused"], group["foreach"] = True, False

    def _sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        """(obs, actions, next obs, rewards [B, 1], dones [B, 1] with time-outs not terminal), as SB3's sample."""
        buffer = self.replay_buffer
        if self._vec_normalize_env is not None or buffer.n_envs != 1 or buffer.optimize_memory_usage:
            data = buffer.sample(batch_size, env=self._vec_normalize_env)
            return data.observations, data.actions, data.next_observations, data.rewards, data.dones
        if self._buffer_views is None or self._buffer_views[0] is not buffer:
            names = ("observations", "actions", "next_observations", "rewards", "dones", "timeouts")
            self._buffer_views = (buffer, [torch.from_numpy(getattr(buffer, n)[:, 0]) for n in names])
        upper = buffer.buffer_size if buffer.full else buffer.pos
        # SB3's own draw (numpy's global state, seeded by SB3's `seed=`), so both paths sample the same batches.
        index = torch.from_numpy(np.random.randint(0, upper, size=batch_size))  # noqa: NPY002
        obs, actions, next_obs, rewards, dones, timeouts = (v.index_select(0, index) for v in self._buffer_views[1])
        return obs, actions, next_obs, rewards[:, None], (dones * (1.0 - timeouts))[:, None]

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
            obs, actions, next_obs, rewards, dones = self._sample(batch_size)
            with torch.no_grad():
                noise = torch.randn_like(actions).mul_(self.target_policy_noise)
                noise.clamp_(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)
                next_in = torch.cat([next_obs, next_actions], dim=1)
                next_q = torch.minimum(target_q_nets[0](next_in), target_q_nets[1](next_in))
                target = rewards + (1.0 - dones) * self.gamma * next_q
            current_in = torch.cat([obs, actions], dim=1)
            critic_loss = sum(F.mse_loss(q(current_in), target) for q in q_nets)
            self.critic.optimizer.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic.optimizer.step()
            if self._n_updates % self.policy_delay != 0:
                continue
            for p in critic_params:
                p.requires_grad_(False)
            actor_in = torch.cat([obs, self.actor(obs)], dim=1)
            actor_loss = -q_nets[0](actor_in).mean()
            self.actor.optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor.optimizer.step()
            for p in critic_params:
                p.requires_grad_(True)
            with torch.no_grad():
                torch._foreach_lerp_(critic_target, critic_params, self.tau)
                torch._foreach_lerp_(actor_target, actor_params, self.tau)
