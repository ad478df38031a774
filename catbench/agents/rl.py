"""Learned agents: a TD3 policy saved by Stable-Baselines3, driven deterministically, and the Gaussian
exploration density that gives the paper's P^Ego of an executed trajectory.

Loading never unpickles: only the `.pth` tensors of the SB3 `.zip` are read (`torch.load(weights_only=True)`), and
the actor is rebuilt from the weight shapes, so a policy file from elsewhere cannot run code. SB3's actor is
`Linear-ReLU-...-Linear-Tanh` over the flat observation; the env's action space is already [-1, 1], so SB3's
action rescaling is the identity and the tanh output is the action.

The shipped agents are `assets/agents/<name>/policy.zip` at the repository root (found from this file's location,
so they work from a clean checkout with `pip install -e .`): "pretrained" (trained on the logged scenes, the paper's
"Pretrained" column; `$CATBENCH_PRETRAINED` points elsewhere) and "closed_loop" (trained against CAT scenarios generated
from its own rollouts, the Table-2 sweep's closed-loop seed-0 run; `$CATBENCH_CLOSED_LOOP`). Their weights were trained
on WOMD scenes (non-commercial Waymo terms): see each folder's `MODEL_CARD.md`.
"""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from scipy.special import log_ndtr
from stable_baselines3.common.save_util import load_from_zip_file

from catbench.agents.base import Agent, drive_env
from catbench.errors import CatbenchError

SHIPPED_ENV_VARS = {"pretrained": "CATBENCH_PRETRAINED", "closed_loop": "CATBENCH_CLOSED_LOOP"}
"""Each shipped agent's name and the variable that points it at another policy file."""
ASSETS_AGENTS = Path(__file__).resolve().parents[2] / "assets" / "agents"
PRETRAINED_ENV_VAR = SHIPPED_ENV_VARS["pretrained"]
PRETRAINED_PATH = ASSETS_AGENTS / "pretrained" / "policy.zip"
EXPLORATION_STD = 0.1
"""The paper's exploration noise N(0, 0.1) (`catbench.train.config.TD3Config.exploration_noise`)."""

_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


def action_log_densities(
    actions: np.ndarray,
    means: np.ndarray,
    std: float = EXPLORATION_STD,
    low: float = -1.0,
    high: float = 1.0,
    atol: float = 1e-6,
) -> np.ndarray:
    """Per-step log-likelihood of executed `actions` [T, A] under TD3's exploration around `means` [T, A].

    The executed action is clip(mean + N(0, std^2), low, high) per dimension. An entry inside (low, high) has the
    Gaussian density; an entry on a bound (within `atol`) carries the clipped tail's probability mass,
    Phi((low - mean) / std) or 1 - Phi((high - mean) / std): a mixed density, so clipped steps stay finite.
    Returns [T] float64: the sum over action dimensions.
    """
    a = np.asarray(actions, np.float64)
    mu = np.asarray(means, np.float64)
    if a.shape != mu.shape:
        raise ValueError(f"actions {a.shape} and means {mu.shape} differ in shape")
    if a.ndim == 1:
        a, mu = a[None], mu[None]
    if np.any(a < low - atol) or np.any(a > high + atol):
        raise ValueError(f"actions outside [{low}, {high}]")
    z = (a - mu) / std
    inside = -0.5 * z * z - _LOG_SQRT_2PI - np.log(std)
    at_low = log_ndtr((low - mu) / std)
    at_high = log_ndtr((mu - high) / std)
    logp = np.where(a <= low + atol, at_low, np.where(a >= high - atol, at_high, inside))
    return logp.sum(axis=-1)


def action_log_likelihood(actions: np.ndarray, means: np.ndarray, std: float = EXPLORATION_STD, **kwargs) -> float:
    """log P^Ego of a rollout: `action_log_densities` summed over its steps."""
    return float(action_log_densities(actions, means, std, **kwargs).sum())


def _actor_from_state_dict(state: dict[str, torch.Tensor], path: Path) -> torch.nn.Sequential:
    weights = sorted(
        (int(key.split(".")[2]), key[: -len(".weight")])
        for key in state
        if key.startswith("actor.mu.") and key.endswith(".weight")
    )
    if not weights:
        raise CatbenchError(f"{path}: no TD3 actor weights (policy.pth has no 'actor.mu.*' tensors)")
    layers: list[torch.nn.Module] = []
    for i, (_, prefix) in enumerate(weights):
        weight, bias = state[f"{prefix}.weight"], state[f"{prefix}.bias"]
        linear = torch.nn.Linear(weight.shape[1], weight.shape[0])
        with torch.no_grad():
            linear.weight.copy_(weight)
            linear.bias.copy_(bias)
        layers += [linear, torch.nn.ReLU() if i < len(weights) - 1 else torch.nn.Tanh()]
    return torch.nn.Sequential(*layers).eval()


class TD3Agent(Agent):
    """A TD3 actor from an SB3 `.zip`, acting deterministically (no exploration noise) for evaluation.

    Attributes:
      path: the policy file.
      obs_dim, action_dim: the actor's input and output sizes (checked against the env at reset).
    """

    name = "td3"
    ego_control = "policy"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no policy file (train one: python -m catbench train ...)")
        try:
            _, params, _ = load_from_zip_file(self.path, load_data=False, device="cpu")
        except ValueError as err:
            raise CatbenchError(f"{self.path}: not an SB3 policy archive ({err})") from None
        if "policy" not in params:
            raise CatbenchError(f"{self.path}: the archive has no policy.pth")
        self.actor = _actor_from_state_dict(params["policy"], self.path)
        self.obs_dim = self.actor[0].in_features
        self.action_dim = self.actor[-2].out_features

    def deterministic_actions(self, observations: np.ndarray) -> np.ndarray:
        """The actor's actions [N, A] float32 for observations [N, obs_dim]."""
        with torch.no_grad():
            return self.actor(torch.as_tensor(np.asarray(observations, np.float32))).numpy()

    def reset(self, env: gym.Env, seed: int | None = None) -> None:
        base = drive_env(env)
        if base.ego_control != "policy":
            raise ValueError(f"{self.name} needs an env built with ego_control='policy', got {base.ego_control!r}")
        shape = base.observation_space.shape
        if shape != (self.obs_dim,) or base.action_space.shape != (self.action_dim,):
            raise CatbenchError(
                f"{self.path}: the policy maps {self.obs_dim} -> {self.action_dim}, the env has observations "
                f"{shape} and actions {base.action_space.shape} (different lidar beams or observation layout?)"
            )

    def act(self, observation: np.ndarray, env: gym.Env) -> np.ndarray:
        return self.deterministic_actions(observation[None])[0]


def export_actor(policy: str | Path, out: str | Path) -> Path:
    """Write the actor of an SB3 TD3 `.zip` alone (its `actor.mu.*` tensors as `policy.pth`): all that `TD3Agent`
    loads, about 0.35 MB at 256-256 against the full file's 4.3 MB of critics, targets and optimiser state, so a
    run's policy can ship beside its record. The archive is byte-identical for the same weights (fixed entry
    time), so its sha256 names the weights."""
    import io
    import zipfile

    actor = {f"actor.mu.{k}": v.clone() for k, v in TD3Agent(policy).actor.state_dict().items()}
    buffer = io.BytesIO()
    torch.save(actor, buffer)
    info = zipfile.ZipInfo("policy.pth", date_time=(1980, 1, 1, 0, 0, 0))
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(info, buffer.getvalue(), compress_type=zipfile.ZIP_DEFLATED)
    return path


def shipped_path(name: str) -> Path:
    """The shipped agent `name`'s policy file: its variable in `SHIPPED_ENV_VARS` if set, else the committed
    `assets/agents/<name>/policy.zip`."""
    return Path(os.environ.get(SHIPPED_ENV_VARS[name]) or ASSETS_AGENTS / name / "policy.zip")


def pretrained_path() -> Path:
    """`$CATBENCH_PRETRAINED`, else the committed `assets/agents/pretrained/policy.zip`."""
    return shipped_path("pretrained")


class ShippedAgent(TD3Agent):
    """A committed TD3 agent: its class `name` picks the file (`shipped_path`) unless a path is given."""

    def __init__(self, path: str | Path | None = None):
        super().__init__(shipped_path(self.name) if path is None else path)


class PretrainedAgent(ShippedAgent):
    """The committed TD3 agent trained on the logged WOMD train scenes (the paper's "Pretrained" column)."""

    name = "pretrained"


class ClosedLoopAgent(ShippedAgent):
    """The committed TD3 agent trained with CAT in the loop (the Table-2 sweep's closed-loop seed-0 run)."""

    name = "closed_loop"
