"""`CATDriveEnv`: drive the SDC of a bank scenario through MuJoCo, against logged or generated traffic."""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from catbench.constants import N_FRAMES
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank
from catbench.scenario.default import resolve_bank
from catbench.scenario.traffic import TrafficOverride
from catbench.scenario.types import Scenario
from catbench.sim.route import ARRIVAL_COMPLETION
from catbench.sim.scene_cache import SceneCache
from catbench.sim.simulation import EGO_CONTROLS, SimConfig, Simulation

TrafficProvider = Callable[[Scenario, np.random.Generator], "TrafficOverride | None"]
"""(scenario, rng) -> the episode's traffic override, or None for logged traffic."""

REWARD_TERMS = ("reward_progress", "reward_crash", "reward_object_crash", "reward_offroad")
"""The reward's terms, reported in `info` each step (as Gymnasium's MuJoCo envs report theirs)."""

ScenarioSampler = Callable[[Sequence[str], np.random.Generator], str]
"""(scenario ids, rng) -> the id of the next episode's scenario."""


@dataclass(frozen=True)
class DriveConfig:
    """Configuration of `CATDriveEnv` (MuJoCo-Playground style: one frozen tree, `default_config()` gives it).

    Attributes:
      sim: the simulator: `dt` (0.1 s), `substeps` (5), `lateral_limit` (10 m), lidar beams / range (72, 50 m),
        `side_range` (10 m), bicycle dynamics, compiler and route settings.
      progress_weight: reward per metre of progress along the route.
      crash_penalty: subtracted on every step with a crash (vehicle or VRU), the paper's 1.
      object_crash_penalty: subtracted on every step the ego touches a static object (`AgentType.OTHER`: a cone,
        a barrier), as MetaDrive's `crash_object_penalty`; 1, as for a crash.
      out_of_road_penalty: subtracted on the step the ego leaves the road, the paper's 10.
      terminate_on_crash: end the episode at the first crash (vehicle or VRU: what the crash rate counts).
      terminate_on_object_crash: end the episode at the first object contact. Off by default: nuScenes scenes
        hold dozens of cones and barriers at the road side, and a brush with one must not end an episode before
        the vehicle interactions the crash rate and the attack success are measured on.
      terminate_on_arrival: end the episode at arrival (route completion >= 0.95). Off, episodes run to frame
        90, e.g. to record a replay's whole trajectory.
      checkpoints: distances ahead along the route (m) of the two navigation checkpoints in the observation.
      checkpoint_scale: checkpoint coordinates are divided by this (m) and clipped to [-1, 1].
      yaw_rate_scale: the yaw rate is divided by this (rad/s) and clipped to [-1, 1].
      scenario_cache: loaded scenarios kept in memory (a bank read costs milliseconds).
    """

    sim: SimConfig = field(default_factory=SimConfig)
    progress_weight: float = 1.0
    crash_penalty: float = 1.0
    object_crash_penalty: float = 1.0
    out_of_road_penalty: float = 10.0
    terminate_on_crash: bool = True
    terminate_on_object_crash: bool = False
    terminate_on_arrival: bool = True
    checkpoints: tuple[float, float] = (10.0, 20.0)
    checkpoint_scale: float = 50.0
    yaw_rate_scale: float = 2.0
    scenario_cache: int = 512

    def replace(self, **changes: Any) -> DriveConfig:
        """A copy with some fields changed; a dict value updates a nested config (`sim={"lateral_limit": 8}`)."""
        return _replace(self, changes)


def _replace(obj: Any, changes: Mapping[str, Any]) -> Any:
    names = {f.name for f in dataclasses.fields(obj)}
    updates = {}
    for key, value in changes.items():
        if key not in names:
            raise ValueError(f"{type(obj).__name__} has no field {key!r}")
        current = getattr(obj, key)
        if isinstance(value, Mapping) and dataclasses.is_dataclass(current):
            value = _replace(current, value)
        updates[key] = value
    return dataclasses.replace(obj, **updates)


def default_config() -> DriveConfig:
    return DriveConfig()


def uniform_sampler(ids: Sequence[str], rng: np.random.Generator) -> str:
    """The default scenario sampler: uniform over the env's scenario ids."""
    return ids[int(rng.integers(len(ids)))]


_MINUS_ONE, _ONE = np.float32(-1.0), np.float32(1.0)
"""The observation's clip bounds, as float32 scalars (the cheapest clip of a float32 slice)."""

OBS_NAMES = ("speed", "steer", "yaw_rate", "heading_error", "lateral", "cp1_x", "cp1_y", "cp2_x", "cp2_y")
"""Names of the observation's first entries; lidar beams and the two side distances follow."""


class CATDriveEnv(gym.Env):
    """Drive the ego (the scenario's SDC) along its logged route through real traffic, simulated in MuJoCo.

    ## Observation
    A float32 `Box` of `9 + lidar_beams + 2` entries (83 by default), each normalised to a finite range:

    | index | entry | range |
    |---|---|---|
    | 0 | speed / max_speed | [0, 1] |
    | 1 | steering angle / max_steer | [-1, 1] |
    | 2 | yaw rate / yaw_rate_scale, clipped | [-1, 1] |
    | 3 | heading error to the route tangent / pi | [-1, 1] |
    | 4 | lateral offset from the route / lateral_limit, clipped (positive: left of the route) | [-1, 1] |
    | 5-8 | the route points 10 m and 20 m ahead, (x, y) in the ego frame / checkpoint_scale, clipped | [-1, 1] |
    | 9.. | lidar: distance to agent boxes per beam (beam 0 ahead, counter-clockwise) / lidar range | [0, 1] |
    | last 2 | distance to the nearest road edge on the left, on the right / side_range | [0, 1] |

    ## Action
    `Box([-1, -1], [1, 1], float32)`: a0 steers (a0 * 40 degrees, positive left); a1 >= 0 accelerates at
    a1 * 3.5 m/s^2, a1 < 0 brakes at |a1| * 8 m/s^2 (kinematic bicycle, speed in [0, 35] m/s). Ignored with
    `ego_control="replay"`, where the ego follows its log.

    ## Reward
    `progress_weight * (metres of progress along the route this step) - crash_penalty * [a crash this step]
    - object_crash_penalty * [an object touched this step] - out_of_road_penalty * [left the road this step]`
    (the paper's appendix C: 1, 1, 10; the object term is MetaDrive's, 1).

    ## Episode End
    One episode covers frames 0..90 of the scenario (90 decisions of 0.1 s). It is terminated on a crash
    (vehicle or pedestrian / cyclist box penetrated; `terminate_on_crash`), on an object contact only with
    `terminate_on_object_crash` (off by default), on leaving the road (a curb box penetrated, or the ego centre
    more than `lateral_limit` from the route) and on arrival (route completion >= 0.95;
    `terminate_on_arrival`), and truncated at frame 90. A route shorter than 5 m is judged at frame 90
    only: it is completed when the ego ends within 2 m of its end.

    ## Info
    At every step (flags are for the episode so far):

    | key | meaning |
    |---|---|
    | `route_completion` | completion of the logged route in [0, 1] |
    | `crash_vehicle` | a vehicle's box was penetrated |
    | `crash_vru` | a pedestrian's or cyclist's box was penetrated |
    | `crash_object` | a static object's box (`AgentType.OTHER`: cone, barrier) was penetrated; not a crash |
    | `crashed_with`, `crashed_agents` | track ids / scenario indices of every agent hit, objects included |
    | `first_crash_frame` | frame of the first vehicle or VRU crash (-1: none) |
    | `first_object_crash_frame` | frame of the first object contact (-1: none) |
    | `out_of_road`, `out_of_road_cause`, `out_of_road_frame` | left the road; "curb", "lateral" or ""; its frame (-1) |
    | `is_success` | arrived (completion >= 0.95) without a vehicle / VRU crash or leaving the road |
    | `scenario_id`, `adversarial`, `traffic_label` | the episode's scenario and traffic |
    | `frame`, `spawn_overlaps` | decision steps so far; agents born overlapping the ego (not crashes) |
    | `lateral`, `progress` | offset from the route (m, positive left); progress along it this step (m) |
    | `reward_progress`, `reward_crash`, | this step's reward terms, signed: they sum to the reward (0 after reset) |
    | `reward_object_crash`, `reward_offroad` | |

    At the episode's end also `ego_trajectory` ([F + 1, 3] float32 x, y, yaw at frames 0..F) and `ego_speed`
    ([F + 1] float32).

    ## Arguments
    - `bank`: a `Bank`, a path (bank folder or scenes to import), or None for `resolve_bank(None)`.
    - `split`: "train", "test" or None (all) — the scenarios the sampler draws from.
    - `config`: a `DriveConfig`, or a mapping of changes to `default_config()`.
    - `ego_control`: "policy" (the action drives the ego) or "replay" (the ego follows its log).
    - `traffic_provider`: `(scenario, rng) -> TrafficOverride | None`, called at every reset whose options
      carry no "traffic" key (Stable-Baselines3 resets without options).
    - `scenario_ids`: restrict the sampler to these ids.
    - `scenario_sampler`: `(ids, rng) -> id`, drawn from the env's seeded `np_random` (default uniform).
    - `cache`: the compiled-scene cache (default: the process-wide one).

    `reset(seed=..., options={"scenario_id": id, "traffic": TrafficOverride | None, "scenario": Scenario})`:
    `scenario_id` picks a bank scenario (any split), `scenario` passes one directly, `traffic` fixes the
    episode's traffic (None: the log) instead of asking the provider.

    ## Version History
    - v0: `is_success` is false in an episode with a vehicle / VRU crash or an out-of-road end (it had counted an
      arrival on the crash frame as a success). Rewards, observations and episode ends are unchanged.
    - v0: the reward's terms in `info` (`reward_progress`, `reward_crash`, `reward_object_crash`,
      `reward_offroad`); registered on `import catbench`. Rewards, observations and episodes are unchanged by
      these additions.
    - v0 (first): the observation, action, reward and episode end above.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        bank: Bank | str | Path | None = None,
        split: str | None = "train",
        config: DriveConfig | Mapping[str, Any] | None = None,
        ego_control: str = "policy",
        traffic_provider: TrafficProvider | None = None,
        scenario_ids: Sequence[str] | None = None,
        scenario_sampler: ScenarioSampler | None = None,
        cache: SceneCache | None = None,
        render_mode: str | None = None,
    ):
        if ego_control not in EGO_CONTROLS:
            raise ValueError(f"ego_control must be one of {EGO_CONTROLS}, got {ego_control!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self._renderer = None  # a catbench.render SceneRenderer of the current scene, made on the first render()
        self._ended = False
        if config is None:
            config = default_config()
        elif isinstance(config, Mapping):
            config = default_config().replace(**config)
        if len(config.checkpoints) != 2:
            raise ValueError(f"config.checkpoints must hold two distances, got {config.checkpoints!r}")
        self.config: DriveConfig = config
        self.bank = bank if isinstance(bank, Bank) else resolve_bank(bank, quiet=True).bank
        ids = list(scenario_ids) if scenario_ids is not None else self.bank.ids(split)
        for scenario_id in ids:
            self.bank.entry(scenario_id)  # raises on an unknown id
        if not ids:
            raise CatbenchError(f"{self.bank.path}: no scenarios in split {split!r}")
        self.scenario_ids = ids
        self.ego_control = ego_control
        self.traffic_provider = traffic_provider
        self.scenario_sampler = scenario_sampler or uniform_sampler
        self.sim = Simulation(config.sim, cache)
        self._scenarios: OrderedDict[str, Scenario] = OrderedDict()

        sim_cfg = config.sim
        n_obs = len(OBS_NAMES) + sim_cfg.lidar_beams + 2
        self._n_obs = n_obs
        low = np.full(n_obs, -1.0, np.float32)
        high = np.ones(n_obs, np.float32)
        low[0] = 0.0
        low[len(OBS_NAMES) :] = 0.0
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._n_frames = N_FRAMES - 1  # set per scenario at reset
        self._inv = (
            1.0 / sim_cfg.dynamics.max_speed,
            1.0 / sim_cfg.dynamics.max_steer,
            1.0 / config.yaw_rate_scale,
            1.0 / math.pi,
            1.0 / sim_cfg.lateral_limit,
            1.0 / config.checkpoint_scale,
            1.0 / sim_cfg.lidar_range,
            1.0 / sim_cfg.side_range,
        )
        self.scenario: Scenario | None = None

    # ------------------------------------------------------------------ scenarios
    def load_scenario(self, scenario_id: str) -> Scenario:
        """A bank scenario, from the env's in-memory LRU when it was loaded before."""
        scenario = self._scenarios.get(scenario_id)
        if scenario is None:
            scenario = self.bank.load(scenario_id)
            self._scenarios[scenario_id] = scenario
            while len(self._scenarios) > self.config.scenario_cache:
                self._scenarios.popitem(last=False)
        else:
            self._scenarios.move_to_end(scenario_id)
        return scenario

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if options.get("scenario") is not None:
            scenario = options["scenario"]
        elif options.get("scenario_id") is not None:
            scenario = self.load_scenario(str(options["scenario_id"]))
        else:
            scenario = self.load_scenario(self.scenario_sampler(self.scenario_ids, self.np_random))
        if "traffic" in options:
            traffic = options["traffic"]
        elif self.traffic_provider is not None:
            traffic = self.traffic_provider(scenario, self.np_random)
        else:
            traffic = None
        if traffic is not None and not isinstance(traffic, TrafficOverride):
            raise TypeError(f"traffic must be a TrafficOverride or None, got {type(traffic).__name__}")
        self.scenario = scenario
        self.traffic = traffic
        self._ended = False
        self._close_renderer()
        self._n_frames = scenario.n_frames - 1
        if traffic is None:
            self.sim.reset(scenario, None, self.ego_control)
        else:
            self.sim.reset(scenario, traffic.apply(scenario), self.ego_control, traffic.changed)
        sim = self.sim
        self._crash_vehicle = self._crash_vru = self._crash_object = False
        self._crashed: list[int] = []
        self._crashed_ids: tuple[str, ...] = ()
        self._first_crash_frame = self._first_object_crash_frame = -1
        self._out_of_road_cause = ""
        self._out_of_road_frame = -1
        self._success = False
        self._progress = 0.0
        self._reward_terms = dict.fromkeys(REWARD_TERMS, 0.0)
        proj = sim.projection
        self._completion = sim.route.completion(proj.s, sim.ego.x, sim.ego.y) if not sim.route.is_short else 0.0
        return self._observation(), self._info(False)

    def step(self, action):
        if self.scenario is None:
            raise gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()")
        if self._ended:
            raise gym.error.ResetNeeded("Cannot call env.step() after the episode has ended; call env.reset()")
        sim = self.sim
        cfg = self.config
        s_prev = sim.projection.s
        events = sim.step(float(action[0]), float(action[1]))
        frame = sim.frame
        proj = sim.projection
        ego = sim.ego
        crash, touched = self._record_crashes(events.crashed, frame) if events.crashed else (False, False)
        off_road = False
        if not self._out_of_road_cause:
            if events.curb:
                self._out_of_road_cause = "curb"
            elif abs(proj.lateral) > cfg.sim.lateral_limit:
                self._out_of_road_cause = "lateral"
            if self._out_of_road_cause:
                self._out_of_road_frame = frame
                off_road = True
        route = sim.route
        last = frame >= self._n_frames
        if route.is_short:
            self._completion = route.completion(proj.s, ego.x, ego.y) if last else 0.0
        else:
            self._completion = route.completion(proj.s, ego.x, ego.y)
        arrived = self._completion >= ARRIVAL_COMPLETION and (last or not route.is_short)
        # A success is an arrival without a crash or leaving the road, ever: a crash on the arrival frame (or after
        # it, with `terminate_on_arrival` off) is no success.
        clean = not (self._crash_vehicle or self._crash_vru or self._out_of_road_cause)
        self._success = (self._success or arrived) and clean
        self._progress = proj.s - s_prev
        self._reward_terms = {
            "reward_progress": cfg.progress_weight * self._progress,
            "reward_crash": -cfg.crash_penalty * float(crash),
            "reward_object_crash": -cfg.object_crash_penalty * float(touched),
            "reward_offroad": -cfg.out_of_road_penalty * float(off_road),
        }
        # Summed in this fixed order: x + (-y) is x - y exactly.
        terms = self._reward_terms
        reward = (
            terms["reward_progress"] + terms["reward_crash"] + terms["reward_object_crash"] + terms["reward_offroad"]
        )
        terminated = (
            off_road
            or (crash and cfg.terminate_on_crash)
            or (touched and cfg.terminate_on_object_crash)
            or (arrived and cfg.terminate_on_arrival)
        )
        truncated = last and not terminated
        self._ended = terminated or truncated
        return self._observation(), float(reward), terminated, truncated, self._info(terminated or truncated)

    def render(self) -> np.ndarray | None:
        """With render_mode "rgb_array", the simulator's current state as an [H, W, 3] uint8 top-down frame of the
        logged ego path and the opponent's (`catbench.render`, offscreen: MuJoCo must have been imported with
        MUJOCO_GL=egl or osmesa where there is no display); None, with a warning, without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode; pass render_mode='rgb_array' to CATDriveEnv")
            return None
        if self.scenario is None:
            raise gym.error.ResetNeeded("Cannot call env.render() before calling env.reset()")
        if self._renderer is None:
            from catbench.sim.frames import RenderConfig, SceneRenderer, frame_view

            s, tracks, config = self.scenario, self.sim.tracks, RenderConfig()
            ego = np.stack([s.x[s.sdc][s.valid[s.sdc]], s.y[s.sdc][s.valid[s.sdc]]], axis=1)
            a = s.adversary
            opponent = np.stack([tracks.x[a][tracks.valid[a]], tracks.y[a][tracks.valid[a]]], axis=1)
            view = frame_view(np.concatenate([ego, opponent]).astype(np.float64), config)
            self._renderer = SceneRenderer(self.sim.scene, s, config, view)
        return self._renderer.frame(self.sim, self.scenario.adversary, self._crashed)

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        self._close_renderer()
        super().close()

    def _record_crashes(self, agents: Sequence[int], frame: int) -> tuple[bool, bool]:
        """Sort this step's contacts into vehicle, VRU and object crashes; (a crash, an object touched)."""
        sim = self.sim
        crash = touched = False
        for agent in agents:
            if sim.is_object(agent):
                touched = self._crash_object = True
            elif sim.is_vehicle(agent):
                crash = self._crash_vehicle = True
            else:
                crash = self._crash_vru = True
            if agent not in self._crashed:
                self._crashed.append(agent)
                self._crashed_ids = tuple(str(self.scenario.track_id[a]) for a in self._crashed)
        if crash and self._first_crash_frame < 0:
            self._first_crash_frame = frame
        if touched and self._first_object_crash_frame < 0:
            self._first_object_crash_frame = frame
        return crash, touched

    # ------------------------------------------------------------------ observation and info
    def _observation(self) -> np.ndarray:
        sim = self.sim
        ego = sim.ego
        proj = sim.projection
        inv_speed, inv_steer, inv_yaw_rate, inv_pi, inv_lat, inv_cp, inv_lidar, inv_side = self._inv
        c, s = math.cos(ego.yaw), math.sin(ego.yaw)
        head = [
            ego.speed * inv_speed,
            ego.steer * inv_steer,
            ego.yaw_rate * inv_yaw_rate,
            ((ego.yaw - proj.heading + math.pi) % (2.0 * math.pi) - math.pi) * inv_pi,
            proj.lateral * inv_lat,
        ]
        for ahead in self.config.checkpoints:
            px, py = sim.route.point_at_scalar(proj.s + ahead)
            dx, dy = px - ego.x, py - ego.y
            head.append((c * dx + s * dy) * inv_cp)
            head.append((c * dy - s * dx) * inv_cp)
        obs = np.empty(self._n_obs, np.float32)
        # Clipped after the float32 cast: the same floats as clipping before it (the cast is monotone, +-1 exact).
        first = obs[: len(head)]
        first[:] = head
        np.maximum(first, _MINUS_ONE, out=first)
        np.minimum(first, _ONE, out=first)
        lidar = sim.lidar_scan()
        lidar *= inv_lidar
        obs[len(head) : -2] = lidar
        left, right = sim.side_distances()
        obs[-2] = left * inv_side
        obs[-1] = right * inv_side
        return obs

    def _info(self, done: bool) -> dict[str, Any]:
        sim = self.sim
        scenario = self.scenario
        traffic = self.traffic
        info: dict[str, Any] = {
            "route_completion": self._completion,
            "crash_vehicle": self._crash_vehicle,
            "crash_vru": self._crash_vru,
            "crash_object": self._crash_object,
            "crashed_with": self._crashed_ids,
            "crashed_agents": tuple(self._crashed),
            "first_crash_frame": self._first_crash_frame,
            "first_object_crash_frame": self._first_object_crash_frame,
            "out_of_road": bool(self._out_of_road_cause),
            "out_of_road_cause": self._out_of_road_cause,
            "out_of_road_frame": self._out_of_road_frame,
            "is_success": self._success,
            "scenario_id": scenario.scenario_id,
            "adversarial": bool(traffic is not None and traffic.adversarial),
            "traffic_label": traffic.label if traffic is not None else "",
            "frame": sim.frame,
            "spawn_overlaps": sim.spawn_overlaps,
            "lateral": sim.projection.lateral,
            "progress": self._progress,
            **self._reward_terms,
        }
        if done:
            info["ego_trajectory"] = sim.ego_trajectory()
            info["ego_speed"] = np.asarray(sim.speeds, np.float32)
        return info
