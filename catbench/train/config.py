"""TD3 hyper-parameters of the paper (Fujimoto's reference TD3, as CAT's release runs it).

`default_config()` holds the published values; `TD3Config.for_steps(steps)` is the only place they are scaled,
and only for runs too short to hold them (tests, smoke runs): the warm-up becomes a tenth of the run when 10k random
steps would not leave 90 % of it for learning, and the buffer never exceeds the run (it could never fill further).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from catbench.errors import CatbenchError


@dataclass(frozen=True)
class TD3Config:
    """TD3 as the release trains it (docs/paper_vs_release.md, "Training loop").

    Attributes:
      net_arch: hidden layers of the actor and of each of the two critics.
      learning_rate: Adam step size of actor and critics.
      batch_size: transitions per gradient step.
      gamma: discount.
      tau: Polyak coefficient of the target networks.
      target_policy_noise, target_noise_clip: smoothing noise std and clip on the target action.
      policy_delay: critic updates per actor (and target) update.
      exploration_noise: std of the Gaussian added to the deterministic action while collecting (actions in [-1, 1]).
      learning_starts: uniformly random warm-up steps before the first update.
      buffer_size: replay buffer capacity (transitions).
      train_freq, gradient_steps: env steps between updates, and updates each time (1, 1: one update per env step).
    """

    net_arch: tuple[int, ...] = (256, 256)
    learning_rate: float = 3e-4
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    policy_delay: int = 2
    exploration_noise: float = 0.1
    learning_starts: int = 10_000
    buffer_size: int = 1_000_000
    train_freq: int = 1
    gradient_steps: int = 1

    def validate(self) -> None:
        if not self.net_arch or any(int(n) <= 0 for n in self.net_arch):
            raise CatbenchError(f"TD3Config.net_arch: positive layer widths expected, got {self.net_arch}")
        for name in ("learning_rate", "tau", "exploration_noise", "target_policy_noise", "target_noise_clip"):
            if not getattr(self, name) > 0:
                raise CatbenchError(f"TD3Config.{name}: must be > 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1:
            raise CatbenchError(f"TD3Config.gamma: must be in (0, 1], got {self.gamma}")
        for name in ("batch_size", "policy_delay", "buffer_size", "train_freq", "gradient_steps"):
            if getattr(self, name) < 1:
                raise CatbenchError(f"TD3Config.{name}: must be >= 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            raise CatbenchError(f"TD3Config.learning_starts: must be >= 0, got {self.learning_starts}")

    def for_steps(self, steps: int, learning_starts: int | None = None) -> TD3Config:
        """This config for a run of `steps` env steps (see the module docstring); `learning_starts` overrides."""
        if steps < 1:
            raise CatbenchError(f"steps: must be >= 1, got {steps}")
        warmup = min(self.learning_starts, steps // 10) if learning_starts is None else learning_starts
        return replace(self, learning_starts=int(warmup), buffer_size=int(min(self.buffer_size, steps)))

    def to_dict(self) -> dict:
        record = asdict(self)
        record["net_arch"] = list(self.net_arch)
        return record


def default_config() -> TD3Config:
    return TD3Config()


@dataclass(frozen=True)
class LoopConfig:
    """Where the authors' release and the paper (and catbench's env) differ in the training loop
    (docs/paper_vs_release.md, "Training loop"); the reward itself stays the paper's.

    Attributes:
      crash_ends_episode: a crash ends the training episode (the paper's env and catbench's evaluation; the
        release trains on, ending only test episodes at a crash).
      arrival_bonus: reward added on the step the ego arrives (the release: +10; the paper's reward has none).
      timeouts_terminal: store the frame-90 time-outs as terminal transitions (the release's `done_bool =
        float(done)`); off, TD3 bootstraps through them, as a time limit that is not part of the task requires.
    """

    crash_ends_episode: bool = True
    arrival_bonus: float = 0.0
    timeouts_terminal: bool = False

    def validate(self) -> LoopConfig:
        if not (self.arrival_bonus >= 0 and self.arrival_bonus < float("inf")):
            raise CatbenchError(f"LoopConfig.arrival_bonus: must be finite and >= 0, got {self.arrival_bonus}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


LOOP_PRESETS: dict[str, LoopConfig] = {
    "paper": LoopConfig(),
    "release": LoopConfig(crash_ends_episode=False, arrival_bonus=10.0, timeouts_terminal=True),
}
"""`paper` (the default): the paper's reward and episode ends, which are also the env's at evaluation time;
`release`: the authors' released training loop."""
