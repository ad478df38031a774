"""A leaner TD3 update with SB3's math: the same networks, optimisers, replay buffer and order of operations as
`stable_baselines3.TD3.train`, without what costs time at one update per env step on a CPU.

Per gradient step, as SB3: sample a batch; target actions = clip(actor_target(s') + clip(N(0, 0.2), +-0.5), +-1);
y = r + (1 - done) * gamma * min(Q1', Q2'); critic loss = MSE(Q1, y) + MSE(Q2, y), one Adam step; every
`policy_delay` updates the actor loss -Q1(s, actor(s)).mean(), one Adam step, then Polyak averaging of both target
networks with tau. What changes (measured by `python -m catbench bench train-speed`, see docs/measured.md,
"Training speed"):
- the critic's weights do not require gradients during the actor's backward pass (SB3 computes those gradients
  and throws them away: a third of the actor step's matmuls);
- Polyak averaging is one fused `torch._foreach_lerp_` per network instead of a Python loop over tensors;
- the policy's training mode (which changes nothing in these networks: no dropout, no batch norm) is set only
  when it changes, not walked over every module before every action;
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

from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3 import TD3
from torch import nn


class LeanTD3(TD3):
    """`TD3` whose `train` is the leaner update above (same results in distribution, not bit-for-bit)."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._lean_params = None
        self._buffer_views: tuple[object, list[torch.Tensor]] | None = None
        for net in (self.actor, self.critic):
            net.optimizer = torch.optim.Adam(net.parameters(), lr=self.lr_schedule(1), fused=True)
        policy, set_mode = self.policy, self.policy.set_training_mode

        def set_training_mode(mode: bool) -> None:  # SB3 sets it before every action: a walk over every module
            if policy.training != mode:
                set_mode(mode)

        object.__setattr__(policy, "set_training_mode", set_training_mode)

    def _excluded_save_params(self) -> list[str]:
        """SB3's, plus this class's caches (the buffer views would pickle the replay buffer into the policy file)."""
        return [*super()._excluded_save_params(), "_lean_params", "_buffer_views"]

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
        batch = (v.index_select(0, index).to(self.device) for v in self._buffer_views[1])  # no copy on the CPU
        obs, actions, next_obs, rewards, dones, timeouts = batch
        return obs, actions, next_obs, rewards[:, None], (dones * (1.0 - timeouts))[:, None]

    def _lean_parameters(self) -> _LeanNets:
        if self._lean_params is None:
            self._lean_params = _LeanNets(
                actor=_linear_layers(self.actor.mu, nn.Tanh),
                actor_target=_linear_layers(self.actor_target.mu, nn.Tanh),
                critics=[_linear_layers(q, None) for q in self.critic.q_networks],
                critic_targets=[_linear_layers(q, None) for q in self.critic_target.q_networks],
                polyak=[(list(self.critic_target.parameters()), list(self.critic.parameters())),
                        (list(self.actor_target.parameters()), list(self.actor.parameters()))],
            )  # fmt: skip
        return self._lean_params

    @torch.no_grad()
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        nets = self._lean_parameters()
        for _ in range(gradient_steps):
            self._n_updates += 1
            obs, actions, next_obs, rewards, dones = self._sample(batch_size)
            noise = torch.randn_like(actions).mul_(self.target_policy_noise)
            noise.clamp_(-self.target_noise_clip, self.target_noise_clip)
            next_actions = torch.tanh(_forward(nets.actor_target, next_obs)[0]).add_(noise).clamp_(-1.0, 1.0)
            next_in = torch.cat([next_obs, next_actions], dim=1)
            next_q = torch.minimum(*(_forward(q, next_in)[0] for q in nets.critic_targets))
            target = rewards + (1.0 - dones) * self.gamma * next_q
            current_in = torch.cat([obs, actions], dim=1)
            for q in nets.critics:  # d/dq of MSE(q, y) summed over the two critics: 2 (q - y) / B each
                out, hidden = _forward(q, current_in)
                _backward(q, hidden, (out - target).mul_(2.0 / out.numel()), with_weights=True)
            _adam_step(self.critic.optimizer)
            if self._n_updates % self.policy_delay != 0:
                continue
            pre, actor_hidden = _forward(nets.actor, obs)
            policy_actions = torch.tanh(pre)
            q1, q_hidden = _forward(nets.critics[0], torch.cat([obs, policy_actions], dim=1))
            # -Q1(s, pi(s)).mean(): the critic's weights get no gradients, only the action columns of its input.
            d_actions = _backward(nets.critics[0], q_hidden, torch.full_like(q1, -1.0 / q1.numel()),
                                  with_weights=False, input_columns=obs.shape[1])  # fmt: skip
            d_pre = torch.ops.aten.tanh_backward(d_actions, policy_actions)
            _backward(nets.actor, actor_hidden, d_pre, with_weights=True)
            _adam_step(self.actor.optimizer)
            for targets, sources in nets.polyak:
                torch._foreach_lerp_(targets, sources, self.tau)


Layers = list[tuple[nn.Parameter, nn.Parameter]]


@dataclass(frozen=True)
class _LeanNets:
    """(weight, bias) per linear layer of each network, and the (target, source) parameter lists of the Polyak step."""

    actor: Layers
    actor_target: Layers
    critics: list[Layers]
    critic_targets: list[Layers]
    polyak: list[tuple[list[nn.Parameter], list[nn.Parameter]]]


def _linear_layers(mlp: nn.Sequential, output: type[nn.Module] | None) -> Layers:
    """The layers of SB3's MLP, checked to be Linear, ReLU, ..., Linear (then `output`) as the update assumes."""
    modules = list(mlp)
    if output is not None:
        if not isinstance(modules[-1], output):
            raise TypeError(f"lean TD3 update: the network must end in {output.__name__}, got {modules[-1]}")
        modules = modules[:-1]
    kinds = [nn.Linear if i % 2 == 0 else nn.ReLU for i in range(len(modules))]
    if len(modules) % 2 != 1 or not all(isinstance(m, k) for m, k in zip(modules, kinds, strict=True)):
        raise TypeError(f"lean TD3 update: expected Linear/ReLU layers, got {mlp}")
    return [(m.weight, m.bias) for m in modules[::2]]


def _forward(layers: Layers, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The MLP's output before its output activation [B, out], and the input of every layer (kept for `_backward`)."""
    inputs = [x]
    for weight, bias in layers[:-1]:
        inputs.append(torch.addmm(bias, inputs[-1], weight.t()).clamp_(min=0.0))
    weight, bias = layers[-1]
    return torch.addmm(bias, inputs[-1], weight.t()), inputs


def _backward(layers: Layers, inputs: list[torch.Tensor], grad: torch.Tensor, with_weights: bool,
              input_columns: int | None = None) -> torch.Tensor | None:  # fmt: skip
    """Back-propagate `grad` (dL/d output before activation, [B, out]) as autograd would: store the weights'
    gradients in `.grad` when `with_weights`; return dL/d input[:, input_columns:] when `input_columns` is given."""
    for i in range(len(layers) - 1, -1, -1):
        weight, bias = layers[i]
        if with_weights:
            weight.grad, bias.grad = torch.mm(grad.t(), inputs[i]), grad.sum(0)
        if i > 0:  # ReLU's derivative: 1 where its output (the next layer's input) is positive, as autograd's
            grad = torch.ops.aten.threshold_backward(torch.mm(grad, weight), inputs[i], 0.0)
        elif input_columns is not None:
            return torch.mm(grad, weight[:, input_columns:])
    return None


def _adam_step(optimizer: torch.optim.Adam) -> None:
    """`optimizer.step()` for torch's fused Adam, called on the optimiser's own state without `Adam.step`'s per-call
    bookkeeping (~0.4 ms here, a twentieth of an update). The first step, which creates the state, and any option
    the direct call does not cover go through `Adam.step` itself."""
    for group in optimizer.param_groups:
        params = group["params"]
        states = [optimizer.state[p] for p in params]
        plain = not (group["amsgrad"] or group["weight_decay"] or group["maximize"] or group["differentiable"])
        if not (plain and group["fused"] and all(states) and all(p.grad is not None for p in params)):
            optimizer.step()
            return
    for group in optimizer.param_groups:
        params = group["params"]
        states = [optimizer.state[p] for p in params]
        steps = [s["step"] for s in states]
        torch._foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(
            params, [p.grad for p in params], [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [],
            steps, amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0, eps=group["eps"],
            maximize=False, grad_scale=None, found_inf=None,
        )  # fmt: skip
