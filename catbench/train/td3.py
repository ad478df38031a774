"""TD3 training on the driving env (Stable-Baselines3), seeded, checkpointed and resumable.

Layout of the output folder `out`:
- `policy.zip`: the SB3 model (actor, critics, their targets and Adam states; never the replay buffer);
  `catbench.agents.rl.TD3Agent` loads its actor.
- `metadata.json`: command, pipeline, steps, seed, wall time, steps/s, bank sha256, versions, git sha, config.
- `episodes.csv`: one row per training episode (end step, scenario, route completion, crash, out of road, return).
- `checkpoints/step_<N>.{zip,npz,json}`: the latest checkpoint (model, replay buffer, run state, and one
  `step_<N>.<name>.npz` per pipeline state, e.g. the closed-loop ego buffers); older ones are deleted once a newer
  one is complete (the `.json`, written last, marks it complete).

Update path (`update`): "lean" (default, `catbench.train.lean.LeanTD3`: SB3's math without its per-update
overheads) or "sb3" (SB3's own `TD3.train`). The training loop's release-vs-paper options are a `LoopConfig`.

Seeding: SB3's `seed=` (torch, numpy and the action space), the env's first `reset(seed=...)`, from which its
scenario sampler draws the training scene order, and a fixed torch thread count: a run is bit-for-bit repeatable
on one machine. A resumed run restarts from the checkpoint with seeds derived from (seed, checkpoint step) and a
fresh episode: it is repeatable too, but not identical to the uninterrupted run (the env's mid-episode state and
the RNG states are not saved). Nothing is unpickled on resume: weights and optimiser states come from the
`.pth` tensors (`weights_only`), the replay buffer from a plain `.npz` (allow_pickle=False).
"""

from __future__ import annotations

import csv
import io
import json
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.save_util import load_from_zip_file

import catbench
from catbench import kernels
from catbench.env import ENV_ID, DriveConfig
from catbench.episode import EpisodeRow
from catbench.errors import CatbenchError
from catbench.io import atomic_path, git_sha, write_atomic
from catbench.scenario.bank import Bank
from catbench.train.config import LoopConfig, TD3Config, default_config
from catbench.train.lean import LeanTD3
from catbench.train.pipelines import PipelineContext, get_pipeline

TRAINING_COLUMNS = (
    "step", "scenario_id", "route_completion", "crash", "out_of_road", "is_success", "return", "length",
)  # fmt: skip
"""Columns of the training log `episodes.csv`: the end step, then `catbench.episode.EpisodeRow`'s fields as in
`eval`'s rows (`crash` is `EpisodeRow.crashed`; flags as 0 / 1), SB3's return and length."""
LEARN_CHUNK = 1_000
"""Env steps per `model.learn` call: how often the time limit is checked."""
BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
UPDATES = {"lean": LeanTD3, "sb3": TD3}
"""The TD3 update paths by name (see the module docstring)."""

CheckpointHook = Callable[[int, Path], None]
"""(env step, checkpoint stem) -> None: called after every checkpoint, e.g. to evaluate `stem.zip`; its wall time
is not counted as training time."""


class ArrivalBonus(gym.Wrapper):
    """Adds `bonus` to the reward of the step on which the ego arrives (the release's +10: docs/paper_vs_release.md)."""

    def __init__(self, env: gym.Env, bonus: float):
        super().__init__(env)
        self.bonus = float(bonus)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if info["is_success"] and (terminated or truncated):
            reward += self.bonus
        return obs, reward, terminated, truncated, info


@dataclass(frozen=True)
class TrainResult:
    """What a run produced: the policy file, its metadata, and the steps and wall time of the whole run."""

    policy_path: Path
    metadata: dict
    steps: int
    wall_s: float


@dataclass(frozen=True)
class _RunOptions:
    loop: LoopConfig = field(default_factory=LoopConfig)
    update: str = "lean"
    pipeline_options: dict | None = None
    stop_at: int | None = None
    on_checkpoint: CheckpointHook | None = None
    device: str = "cpu"


def resolve_device(name: str) -> str:
    """`name` ("cpu", "cuda" or "cuda:N") checked against this machine: a CUDA device that torch cannot use is
    refused before any work, naming the argument. The TD3 update runs there; the env and the buffer stay on the
    CPU (a batch is copied over per update). Runs on a GPU are not bitwise repeatable across machines."""
    if name == "cpu":
        return name
    if not re.fullmatch(r"cuda(:\d+)?", name):
        raise CatbenchError(f"device: expected cpu, cuda or cuda:N, got {name!r}")
    if not torch.cuda.is_available():
        built = "without CUDA" if torch.version.cuda is None else f"with CUDA {torch.version.cuda}, but sees no GPU"
        raise CatbenchError(f"device: {name} requested, but torch {torch.__version__} was built {built}; use cpu")
    index = int(name.partition(":")[2] or 0)
    if index >= torch.cuda.device_count():
        raise CatbenchError(f"device: {name} requested, but torch sees {torch.cuda.device_count()} GPU(s)")
    return name


@dataclass
class _RunState:
    step: int = 0
    n_updates: int = 0
    episode_num: int = 0
    wall_s: float = 0.0
    resumed_from: list[int] = field(default_factory=list)


def make_model(
    env: gym.Env, config: TD3Config, seed: int, update: str = "lean", timeouts_terminal: bool = False,
    device: str = "cpu",
) -> TD3:  # fmt: skip
    """SB3 TD3 with `config`'s hyper-parameters (one update per env step when train_freq = gradient_steps = 1),
    updated by the `update` path; `timeouts_terminal` stores time-outs as terminal transitions.

    The model logs nowhere: without a logger of its own, every SB3 `learn` call creates an empty `/tmp/SB3-<date>`
    folder (we keep our own episode log and metadata instead).
    """
    config.validate()
    if update not in UPDATES:
        raise CatbenchError(f"update: must be one of {', '.join(UPDATES)}, got {update!r}")
    n_actions = env.action_space.shape[0]
    model = UPDATES[update](
        "MlpPolicy",
        env,
        learning_rate=config.learning_rate,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=(config.train_freq, "step"),
        gradient_steps=config.gradient_steps,
        action_noise=NormalActionNoise(np.zeros(n_actions), np.full(n_actions, config.exploration_noise)),
        policy_delay=config.policy_delay,
        target_policy_noise=config.target_policy_noise,
        target_noise_clip=config.target_noise_clip,
        policy_kwargs={"net_arch": list(config.net_arch)},
        replay_buffer_kwargs={"handle_timeout_termination": not timeouts_terminal},
        seed=seed,
        device=device,
        verbose=0,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class _RunCallback(BaseCallback):
    """Per env step: the pipeline's live step counter, the episode log, the progress bar (the pipeline's own
    callbacks, e.g. the ego-buffer update, run after it)."""

    def __init__(self, trainer: _Trainer, bar):
        super().__init__()
        self.trainer = trainer
        self.bar = bar

    def _on_step(self) -> bool:
        trainer = self.trainer
        trainer.context.progress.num_timesteps = self.num_timesteps
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                trainer.record_episode(self.num_timesteps, info)
        if self.bar is not None:
            self.bar.update(1)
        return True


class _Trainer:
    def __init__(
        self,
        pipeline: str,
        bank: Bank,
        steps: int,
        seed: int,
        out: Path,
        config: TD3Config,
        drive_config: DriveConfig | None,
        checkpoint_every: int,
        threads: int,
        progress_bar: bool,
        command: list[str],
        time_limit_s: float | None,
        options: _RunOptions,
    ):
        try:
            self.pipeline = get_pipeline(pipeline)
        except ValueError as err:
            raise CatbenchError(f"pipeline: {err}") from None
        self.bank, self.steps, self.seed, self.out = bank, steps, seed, Path(out)
        self.config, self.drive_config = config, drive_config
        self.checkpoint_every, self.threads, self.progress_bar = checkpoint_every, threads, progress_bar
        self.command = command
        self.time_limit_s = time_limit_s
        self.options = options
        self.stop_at = steps if options.stop_at is None else min(options.stop_at, steps)
        self.git_sha = git_sha(mark_dirty=True) or "unknown"  # read before the checkout can change
        self.stopped_early = False
        pipeline_options = self.pipeline.resolve_options(options.pipeline_options)
        self.context = PipelineContext(bank=bank, seed=seed, total_steps=steps, options=pipeline_options)
        self.episodes: list[dict] = []
        self.state = _RunState()
        self._t0 = time.perf_counter()
        self._wall_before = 0.0
        self.model: TD3 | None = None

    # --- environment and model -------------------------------------------------------------------------------
    def make_env(self) -> gym.Env:
        kwargs = {
            "bank": self.bank,
            "split": "train",
            "traffic_provider": self.pipeline.make_traffic_provider(self.context),
        }
        drive = self.drive_config if self.drive_config is not None else DriveConfig()
        kwargs["config"] = drive.replace(terminate_on_crash=self.options.loop.crash_ends_episode)
        env = gym.make(ENV_ID, **kwargs)
        return ArrivalBonus(env, self.options.loop.arrival_bonus) if self.options.loop.arrival_bonus else env

    def wall_s(self) -> float:
        return self._wall_before + time.perf_counter() - self._t0

    # --- episode log ---------------------------------------------------------------------------------------------
    def record_episode(self, step: int, info: dict) -> None:
        episode, row = info.get("episode", {}), EpisodeRow.from_info(info)
        self.episodes.append(
            {
                "step": step,
                "scenario_id": row.scenario_id,
                "route_completion": round(row.route_completion, 6),
                "crash": int(row.crashed),
                "out_of_road": int(row.out_of_road),
                "is_success": int(row.is_success),
                "return": round(float(episode.get("r", float("nan"))), 6),
                "length": int(episode.get("l", -1)),
            }
        )

    def write_episodes(self) -> None:
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=TRAINING_COLUMNS)
        writer.writeheader()
        writer.writerows(self.episodes)
        write_atomic(self.out / "episodes.csv", text.getvalue())

    # --- checkpoints ---------------------------------------------------------------------------------------------
    @property
    def checkpoint_dir(self) -> Path:
        return self.out / "checkpoints"

    def checkpoint(self) -> None:
        model = self.model
        step = model.num_timesteps
        stem = self.checkpoint_dir / f"step_{step:09d}"
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(f"{stem}.zip") as tmp, open(tmp, "wb") as f:
            model.save(f)
        buffer = model.replay_buffer
        filled = buffer.buffer_size if buffer.full else buffer.pos
        with atomic_path(f"{stem}.npz") as tmp, open(tmp, "wb") as f:
            arrays = {name: getattr(buffer, name)[:filled] for name in BUFFER_FIELDS}
            np.savez(f, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)
        for name, pipeline_state in self.context.state.items():
            pipeline_state.save(Path(f"{stem}.{name}.npz"))
        state = {
            "step": step,
            "n_updates": model._n_updates,
            "episode_num": model._episode_num,
            "wall_s": self.wall_s(),
            "resumed_from": self.state.resumed_from,
            "n_episodes": len(self.episodes),
            "td3": self.config.to_dict(),
        }
        _write_json(Path(f"{stem}.json"), state)
        self.write_episodes()
        for old in self.checkpoint_dir.glob("step_*"):
            if not old.name.startswith(stem.name):
                old.unlink()
        if self.options.on_checkpoint is not None:
            start = time.perf_counter()
            self.options.on_checkpoint(step, stem)
            self._wall_before -= time.perf_counter() - start  # not training time

    def latest_checkpoint(self) -> Path | None:
        stems = sorted(p.with_suffix("") for p in self.checkpoint_dir.glob("step_?????????.json"))
        complete = [s for s in stems if s.with_suffix(".zip").is_file() and s.with_suffix(".npz").is_file()]
        return complete[-1] if complete else None

    def restore(self, stem: Path, state: dict) -> None:
        """Weights, optimiser states, counters and (unless the run is already complete) the replay buffer."""
        model = self.model
        _, params, _ = load_from_zip_file(stem.with_suffix(".zip"), load_data=False, device=model.device)
        model.set_parameters(params, exact_match=True, device=model.device)
        model.num_timesteps = int(state["step"])
        self.context.progress.num_timesteps = model.num_timesteps  # the first episode's p(t) is the checkpoint's
        model._n_updates = int(state["n_updates"])
        model._episode_num = int(state["episode_num"])
        self._wall_before = float(state["wall_s"])
        self._t0 = time.perf_counter()
        self.state.resumed_from = [*state["resumed_from"], int(state["step"])]
        episodes_csv = self.out / "episodes.csv"
        if episodes_csv.is_file():
            with episodes_csv.open(newline="") as f:
                rows = list(csv.DictReader(f))
            self.episodes = [_typed_row(r) for r in rows if int(r["step"]) <= state["step"]]
        derived = int(np.random.SeedSequence([self.seed, int(state["step"])]).generate_state(1)[0] % (2**31 - 1))
        model.set_random_seed(derived)
        for name, pipeline_state in self.context.state.items():
            path = Path(f"{stem}.{name}.npz")
            if not path.is_file():
                raise CatbenchError(f"{path}: the checkpoint lacks the pipeline's {name!r} state")
            pipeline_state.load(path)
        if model.num_timesteps >= self.steps:
            return
        with np.load(stem.with_suffix(".npz"), allow_pickle=False) as data:
            buffer = model.replay_buffer
            filled = len(data["actions"])
            if filled > buffer.buffer_size:
                raise CatbenchError(f"{stem}.npz: {filled} transitions exceed the buffer of {buffer.buffer_size}")
            for name in BUFFER_FIELDS:
                getattr(buffer, name)[:filled] = data[name]
            buffer.pos, buffer.full = int(data["pos"]), bool(data["full"])

    # --- the run ------------------------------------------------------------------------------------------------
    def run(self, resume: bool) -> TrainResult:
        torch.set_num_threads(self.threads)
        self.out.mkdir(parents=True, exist_ok=True)
        env = self.make_env()
        stem = self.latest_checkpoint() if resume else None
        if resume and stem is None:
            print(f"no checkpoint in {self.checkpoint_dir}: starting afresh", file=sys.stderr)
        state = json.loads(stem.with_suffix(".json").read_text()) if stem is not None else None
        if state is not None:  # the run goes on with its own hyper-parameters (buffer size, warm-up)
            self.config = TD3Config(**{**state["td3"], "net_arch": tuple(state["td3"]["net_arch"])})
        self.model = make_model(
            env, self.config, self.seed, self.options.update, self.options.loop.timeouts_terminal, self.options.device
        )
        if stem is not None:
            self.restore(stem, state)
            print(f"resumed from {stem.name} ({self.model.num_timesteps} steps)", file=sys.stderr)
        self.learn(fresh=stem is None)
        if self.latest_checkpoint() != self.checkpoint_dir / f"step_{self.model.num_timesteps:09d}":
            self.checkpoint()
        policy_path = self.out / "policy.zip"
        with atomic_path(policy_path) as tmp, open(tmp, "wb") as f:
            self.model.save(f)
        self.write_episodes()
        metadata = self.metadata()
        _write_json(self.out / "metadata.json", metadata)
        env.close()
        return TrainResult(policy_path, metadata, int(self.model.num_timesteps), metadata["wall_s"])

    def learn(self, fresh: bool) -> None:
        """`model.learn` in chunks that end at every checkpoint step, so that a checkpoint (or a stop at the time
        limit) falls between two env steps, with the step's transition already in the buffer. SB3 keeps its last
        observation between `learn` calls, so chunking changes nothing in the run."""
        model = self.model
        bar = None
        if self.progress_bar and model.num_timesteps < self.stop_at:
            from tqdm import tqdm

            bar = tqdm(total=self.stop_at, initial=model.num_timesteps, unit="step", dynamic_ncols=True)
        callback = CallbackList([_RunCallback(self, bar), *self.context.callbacks])
        while model.num_timesteps < self.stop_at:
            if self.time_limit_s is not None and time.perf_counter() - self._t0 > self.time_limit_s:
                self.stopped_early = True
                break
            step = model.num_timesteps
            end = min(self.stop_at, (step // LEARN_CHUNK + 1) * LEARN_CHUNK)
            if self.checkpoint_every:
                end = min(end, (step // self.checkpoint_every + 1) * self.checkpoint_every)
            model.learn(end - step, callback=callback, reset_num_timesteps=fresh and step == 0)
            if self.checkpoint_every and model.num_timesteps % self.checkpoint_every == 0:
                self.checkpoint()
        if bar is not None:
            bar.close()

    def metadata(self) -> dict:
        wall = self.wall_s()
        steps = int(self.model.num_timesteps)
        last = self.episodes[-100:]
        return {
            "command": self.command,
            "pipeline": self.pipeline.name,
            "steps_requested": self.steps,
            "steps": steps,
            "seed": self.seed,
            "wall_s": round(wall, 3),
            "steps_per_s": round(steps / wall, 3) if wall > 0 else None,
            "resumed_from": self.state.resumed_from,
            "stopped_by_time_limit": self.stopped_early,
            "episodes": len(self.episodes),
            "last_100_episodes": _episode_means(last),
            "bank": {"path": str(self.bank.path), "sha256": self.bank.sha256, "train": len(self.bank.ids("train"))},
            "td3": self.config.to_dict(),
            "torch_threads": self.threads,
            "device": self.options.device,
            "update": self.options.update,
            "loop": self.options.loop.to_dict(),
            "pipeline_options": dict(self.context.options),
            "catbench_version": catbench.__version__,
            "git_sha": self.git_sha,
            "kernels": kernels.active(),
            "cpu": kernels.cpu_name(),
            "versions": {
                "python": sys.version.split()[0],
                "stable_baselines3": stable_baselines3.__version__,
                "torch": torch.__version__,
                "gymnasium": gym.__version__,
                "numpy": np.__version__,
            },
        }


def _episode_means(rows: list[dict]) -> dict:
    if not rows:
        return {}
    keys = ("route_completion", "crash", "out_of_road", "is_success", "return")
    return {k: round(float(np.mean([r[k] for r in rows])), 4) for k in keys}


def _typed_row(row: dict) -> dict:
    ints = ("step", "crash", "out_of_road", "is_success", "length")
    return {k: (int(v) if k in ints else v if k == "scenario_id" else float(v)) for k, v in row.items()}


def _write_json(path: Path, record: dict) -> None:
    write_atomic(path, json.dumps(record, indent=1) + "\n")


def train(
    bank: Bank,
    steps: int,
    seed: int,
    out: str | Path,
    pipeline: str = "replay",
    resume: bool = False,
    config: TD3Config | None = None,
    drive_config: DriveConfig | None = None,
    checkpoint_every: int = 25_000,
    threads: int = 1,
    progress_bar: bool = False,
    command: list[str] | None = None,
    time_limit_s: float | None = None,
    loop: LoopConfig | None = None,
    update: str = "lean",
    pipeline_options: dict | None = None,
    stop_at: int | None = None,
    on_checkpoint: CheckpointHook | None = None,
    device: str = "cpu",
) -> TrainResult:
    """Train TD3 for `steps` env steps on `bank`'s train split with `pipeline`'s traffic; write into `out`.

    `config` defaults to `default_config().for_steps(steps)` (the paper's values; warm-up and buffer scaled only
    for short runs). `checkpoint_every` env steps (0: only at the end) a checkpoint is written; `resume` continues
    from the latest one with the run's own hyper-parameters (`steps` may differ: a larger target extends the
    run, one at or below the checkpoint only exports its policy). `time_limit_s` stops this invocation cleanly
    after that many seconds (checkpoint and policy written; `metadata["steps"]` says how many ran).
    `loop` holds the release-vs-paper loop options (default `LoopConfig()`, the paper's), `update` the TD3 update
    path, `pipeline_options` the pipeline's options (e.g. {"ego_weighting": "policy"}). `stop_at` ends this
    invocation at that step (checkpoint and policy written) while the run keeps its length `steps` (the adversary
    schedule's T); `on_checkpoint(step, stem)` runs after every checkpoint (the sweep evaluates there).
    `device` is where the TD3 update runs (`resolve_device`).
    """
    if steps < 1:
        raise CatbenchError(f"steps: must be >= 1, got {steps}")
    if threads < 1:
        raise CatbenchError(f"threads: must be >= 1, got {threads}")
    config = default_config().for_steps(steps) if config is None else config
    loop = (loop or LoopConfig()).validate()
    options = _RunOptions(loop, update, pipeline_options, stop_at, on_checkpoint, resolve_device(device))
    trainer = _Trainer(
        pipeline, bank, steps, seed, Path(out), config, drive_config, checkpoint_every, threads, progress_bar,
        command if command is not None else sys.argv, time_limit_s, options,
    )  # fmt: skip
    return trainer.run(resume)
