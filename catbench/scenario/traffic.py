"""Traffic overrides: how an episode's traffic differs from the log (a generated opponent, removed vehicles).

An override replaces the poses of some agents on some frames and removes some agents for the whole episode;
everything else replays the log. The adversary stage converts its `AdversarialPlan` (the opponent's frames
11..90) into one of these; the env applies it at reset (`options={"traffic": override}`) or gets it from its
`traffic_provider`, and the simulator plays the resulting `AgentTracks`.

Plain data over a `Scenario`, so that a generator, which only builds plans, never imports the simulator or the
env (and with them MuJoCo and Gymnasium).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catbench.scenario.types import Scenario, ScenarioError, wrap_angle


@dataclass(frozen=True, eq=False)
class AgentTracks:
    """The episode's traffic: every agent's poses per frame (N agents, T frames); the SDC's row is ignored.

    Attributes:
      x, y: [N, T] float32 box centres (m).
      yaw: [N, T] float32 headings (rad).
      valid: [N, T] bool.
    """

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    valid: np.ndarray

    @classmethod
    def logged(cls, scenario: Scenario) -> AgentTracks:
        return cls(scenario.x, scenario.y, scenario.yaw, scenario.valid)


@dataclass(frozen=True, eq=False)
class AgentFuture:
    """A replacement track for one agent on F frames; its other frames keep the log.

    Attributes:
      agent: scenario index of the agent (never the SDC).
      frames: [F] int64 frame indices, strictly increasing, in [0, n_frames).
      x, y: [F] float32 box centre (recentred m).
      yaw: [F] float32 heading (rad; wrapped on apply).
      valid: [F] bool; False removes the agent on that frame.
    """

    agent: int
    frames: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    valid: np.ndarray

    @classmethod
    def create(cls, agent: int, frames, x, y, yaw, valid=None) -> AgentFuture:
        """Build one from array-likes, with the dtypes above (`valid` defaults to all True)."""
        frames = np.asarray(frames, np.int64)
        valid = np.ones(len(frames), bool) if valid is None else np.asarray(valid, bool)
        return cls(
            int(agent), frames, np.asarray(x, np.float32), np.asarray(y, np.float32), np.asarray(yaw, np.float32),
            valid,
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class TrafficOverride:
    """The episode's departures from the logged traffic.

    Attributes:
      futures: replacement tracks, at most one per agent.
      remove: scenario indices of agents removed for the whole episode (never the SDC, never an agent that also
        has a future).
      adversarial: whether the episode counts as adversarial (reported as `info["adversarial"]`).
      label: free text naming the source, e.g. the generator ("cat").
    """

    futures: tuple[AgentFuture, ...] = ()
    remove: tuple[int, ...] = ()
    adversarial: bool = True
    label: str = ""

    def validate(self, scenario: Scenario) -> TrafficOverride:
        """Raise `ScenarioError` naming the scenario and the broken field; return self so it chains."""
        where = f"{scenario.scenario_id}: traffic override"
        n, t = scenario.n_agents, scenario.n_frames
        seen: set[int] = set()
        for i, fut in enumerate(self.futures):
            name = f"{where} futures[{i}]"
            if not 0 <= fut.agent < n:
                raise ScenarioError(f"{name}.agent: {fut.agent} out of range [0, {n})")
            if fut.agent == scenario.sdc:
                raise ScenarioError(f"{name}.agent: the SDC's track cannot be overridden")
            if fut.agent in seen:
                raise ScenarioError(f"{name}.agent: agent {fut.agent} has two futures")
            seen.add(fut.agent)
            f = fut.frames
            if f.ndim != 1 or f.dtype.kind not in "iu":
                raise ScenarioError(f"{name}.frames: must be [F] integers")
            if len(f) and (f[0] < 0 or f[-1] >= t or np.any(np.diff(f) <= 0)):
                raise ScenarioError(f"{name}.frames: must be strictly increasing in [0, {t})")
            for field in ("x", "y", "yaw", "valid"):
                if getattr(fut, field).shape != f.shape:
                    raise ScenarioError(f"{name}.{field}: must have the shape of frames {f.shape}")
            for field in ("x", "y", "yaw"):
                if not np.all(np.isfinite(getattr(fut, field)[fut.valid])):
                    raise ScenarioError(f"{name}.{field}: non-finite value on a valid frame")
        for a in self.remove:
            if not 0 <= a < n:
                raise ScenarioError(f"{where} remove: {a} out of range [0, {n})")
            if a == scenario.sdc:
                raise ScenarioError(f"{where} remove: the SDC cannot be removed")
            if a in seen:
                raise ScenarioError(f"{where} remove: agent {a} also has a future")
        return self

    @property
    def changed(self) -> np.ndarray:
        """Sorted scenario indices of every agent the override touches."""
        return np.array(sorted({f.agent for f in self.futures} | set(self.remove)), np.int64)

    def apply(self, scenario: Scenario) -> AgentTracks:
        """The episode's tracks: the log with the futures written in and the removed agents invalid throughout."""
        self.validate(scenario)
        x, y, yaw, valid = scenario.x.copy(), scenario.y.copy(), scenario.yaw.copy(), scenario.valid.copy()
        for fut in self.futures:
            x[fut.agent, fut.frames] = fut.x
            y[fut.agent, fut.frames] = fut.y
            yaw[fut.agent, fut.frames] = wrap_angle(fut.yaw)
            valid[fut.agent, fut.frames] = fut.valid
        if self.remove:
            valid[list(self.remove)] = False
        return AgentTracks(x, y, yaw, valid)


def apply_traffic(scenario: Scenario, override: TrafficOverride | None) -> Scenario:
    """The scenario as the episode plays it (for plots and offline checks): `scenario` itself when there is no
    override, else a copy with the overridden tracks (velocities of overridden frames are not recomputed)."""
    if override is None:
        return scenario
    tracks = override.apply(scenario)
    return scenario.replace(x=tracks.x, y=tracks.y, yaw=tracks.yaw, valid=tracks.valid)
