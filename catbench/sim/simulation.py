"""One scene in MuJoCo: the ego driven by the bicycle model (or replaying its log), logged agents replayed as
mocap boxes, contacts checked at every physics substep.

Time base: 10 Hz decisions (`dt` = 0.1 s), each integrated as `substeps` = 5 physics substeps of 0.02 s. Frame f
of the log is substep 5 f. Agents are interpolated at substeps between consecutive valid frames (linear position,
wrapped heading, see `interpolate_tracks`); a substep between a valid and an invalid frame has the agent parked
(far below the ground, where it touches nothing), so an agent is never interpolated across an invalid frame.
At every substep the ego's pose and the agents' poses are written into MjData, `mj_kinematics` and
`mj_collision` run (never `mj_step`: everything moves kinematically), and a contact counts only where
`contact.dist < 0` (penetration; touching is not a crash).

Events per step:
- a crash: a contact between the ego and an agent's box, except a *spawn overlap*: an agent that becomes valid
  (or is valid at reset) already overlapping the ego is excused until the two separate, since the ego could
  not have avoided it; each such excuse counts once in `spawn_overlaps`;
- a curb contact: the ego's box penetrates a curb box (a road edge);
- the lateral distance of the ego centre from the route, for the caller's off-road test.

With `ego_control="replay"` the ego follows the SDC's log exactly: its pose is interpolated per substep like any
agent (across the SDC's own invalid frames too, where it holds or interpolates, since the ego cannot vanish).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from catbench.constants import DT
from catbench.errors import CatbenchError
from catbench.scenario.traffic import AgentTracks
from catbench.scenario.types import AgentType, Scenario, wrap_angle
from catbench.sim.compiler import GEOM_CURB, GEOM_EGO, PARK_Z, CompiledScene, CompilerConfig, reachable_mask
from catbench.sim.dynamics import BicycleConfig, BicycleState, advance_substeps, command
from catbench.sim.lidar import EdgeSensor, Lidar, LidarFrames
from catbench.sim.route import Projection, Route, RouteConfig, build_route, logged_ego_poses
from catbench.sim.scene_cache import DEFAULT_CACHE, SceneCache, content_hash

EGO_CONTROLS = ("policy", "replay")


@dataclass(frozen=True)
class SimConfig:
    """Simulation parameters.

    Attributes:
      dt: seconds per decision step (the log's 10 Hz).
      substeps: physics substeps per decision; contacts are checked after each.
      lateral_limit: the ego is off the road once its centre is farther than this from the route (m).
      lidar_beams, lidar_range: the agent lidar (beams over 360 degrees, range in m).
      side_range: cap of the left / right road-edge distances (m).
      dynamics: the ego's bicycle model.
      compiler: how scenes become MuJoCo models.
      route: how the logged SDC path becomes the route.
    """

    dt: float = DT
    substeps: int = 5
    lateral_limit: float = 10.0
    lidar_beams: int = 72
    lidar_range: float = 50.0
    side_range: float = 10.0
    dynamics: BicycleConfig = field(default_factory=BicycleConfig)
    compiler: CompilerConfig = field(default_factory=CompilerConfig)
    route: RouteConfig = field(default_factory=RouteConfig)

    @property
    def substep_dt(self) -> float:
        return self.dt / self.substeps

    @property
    def reach(self) -> float:
        """How far (m) from the route the ego's centre can get before the episode ends (see the compiler)."""
        return self.lateral_limit + self.dynamics.max_speed * self.dt + self.compiler.reach_margin


def interpolate_tracks(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, valid: np.ndarray, substeps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poses at substeps: `[N, T]` frames -> `[S, N]` with S = (T - 1) * substeps + 1 (substep k is at frame
    k / substeps). A substep strictly between frames f and f + 1 is valid only when both frames are. Positions
    are linear; headings turn along the smaller rotation modulo pi, so the box (not its heading arrow) moves
    continuously."""
    n, t = x.shape
    k = np.arange((t - 1) * substeps + 1)
    f0 = np.minimum(k // substeps, t - 1)
    f1 = np.minimum(f0 + 1, t - 1)
    r = ((k - f0 * substeps) / substeps)[:, None]
    at_frame = (k % substeps == 0)[:, None]
    v0, v1 = valid[:, f0].T, valid[:, f1].T
    ok = np.where(at_frame, v0, v0 & v1)
    x0, x1 = x[:, f0].T.astype(np.float64), x[:, f1].T.astype(np.float64)
    y0, y1 = y[:, f0].T.astype(np.float64), y[:, f1].T.astype(np.float64)
    a0, a1 = yaw[:, f0].T.astype(np.float64), yaw[:, f1].T.astype(np.float64)
    step = np.where(at_frame, 0.0, r)
    xs = x0 + step * np.where(ok, x1 - x0, 0.0)
    ys = y0 + step * np.where(ok, y1 - y0, 0.0)
    # A box is the same box after a half-turn, so headings are interpolated along the smaller rotation modulo pi:
    # a logged heading flip (label noise, e.g. a 16 m bus at frame 80 of 63dfe57f05f2426f) would otherwise sweep
    # the box through 90 degrees between two frames.
    turn = (a1 - a0 + 0.5 * np.pi) % np.pi - 0.5 * np.pi
    yaws = wrap_angle(a0 + step * np.where(ok, turn, 0.0))
    return xs, ys, yaws, ok


def _ego_size(scenario: Scenario) -> tuple[float, float]:
    return float(scenario.length[scenario.sdc]), float(scenario.width[scenario.sdc])


@dataclass(frozen=True, eq=False)
class _SceneAssets:
    """What a scene needs beyond its model, computed once per scenario: the route and the agents that the
    logged traffic brings within reach."""

    route: Route
    logged_reach: np.ndarray


@dataclass(frozen=True, eq=False)
class _Tables:
    """Per-episode agent tables (S substeps, A agents in the model, T frames, M = N - 1 agents but the SDC).

    Attributes:
      mocap_pos, mocap_quat: [S, A, 3], [S, A, 4] float64 mocap poses (invalid agents parked).
      appear: [S, A] bool, the agent becomes valid at this substep (valid at substep 0 counts as appearing).
      lidar: the lidar's tables of the M agents other than the SDC.
    """

    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    appear: np.ndarray
    lidar: LidarFrames


def _mocap_tables(
    tracks: AgentTracks, rows: np.ndarray, height: np.ndarray, substeps: int, park_slot: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mocap pose tables of the agents `rows` (scenario indices); `park_slot` spreads parked agents apart."""
    xs, ys, yaws, ok = interpolate_tracks(
        tracks.x[rows], tracks.y[rows], tracks.yaw[rows], tracks.valid[rows], substeps
    )
    pos = np.empty(xs.shape + (3,))
    pos[..., 0] = np.where(ok, xs, 0.0)
    pos[..., 1] = np.where(ok, ys, 0.0)
    pos[..., 2] = np.where(ok, 0.5 * height.astype(np.float64), PARK_Z - park_slot)
    half = np.where(ok, 0.5 * yaws, 0.0)  # invalid frames may hold anything, NaN included
    quat = np.zeros(xs.shape + (4,))
    quat[..., 0] = np.cos(half)
    quat[..., 3] = np.sin(half)
    appear = ok.copy()
    appear[1:] &= ~ok[:-1]
    return pos, quat, appear


def _episode_tables(
    scenario: Scenario,
    scene: CompiledScene,
    tracks: AgentTracks,
    substeps: int,
    lidar_sensor: Lidar,
    base: _Tables | None = None,
    changed: np.ndarray | None = None,
) -> _Tables:
    """The agent tables of an episode: from scratch, or from the logged `base` redoing only the `changed` agents."""
    agents = scene.agents
    others = np.flatnonzero(np.arange(scenario.n_agents) != scenario.sdc)
    half = 0.5 * np.stack([scenario.length[others], scenario.width[others]], axis=1).astype(np.float64)
    lidar = lidar_sensor.frames(
        tracks.x[others].T, tracks.y[others].T, tracks.yaw[others].T, tracks.valid[others].T, half
    )
    if base is None:
        pos, quat, appear = _mocap_tables(tracks, agents, scenario.height[agents], substeps, np.arange(len(agents)))
        return _Tables(pos, quat, appear, lidar)
    pos, quat, appear = base.mocap_pos.copy(), base.mocap_quat.copy(), base.appear.copy()
    cols = np.flatnonzero(np.isin(agents, changed))
    if len(cols):
        rows = agents[cols]
        pos[:, cols], quat[:, cols], appear[:, cols] = _mocap_tables(
            tracks, rows, scenario.height[rows], substeps, cols
        )
    return _Tables(pos, quat, appear, lidar)


class StepEvents(NamedTuple):
    """What happened during one decision step (a named tuple: one is made per step, cheaper than a dataclass).

    Attributes:
      crashed: scenario indices of agents the ego penetrated this step (spawn overlaps excluded), first-hit order.
      curb: the ego penetrated a curb box this step.
      new_spawn_overlaps: spawn overlaps that started this step.
    """

    crashed: tuple[int, ...]
    curb: bool
    new_spawn_overlaps: int


class Simulation:
    """A reusable simulator: `reset` loads a scene (compiled models come from a shared cache), `step` advances
    one decision. After each call, `ego`, `frame`, `projection`, `trajectory` and the counters describe the state.

    Per scene it keeps (LRU, `assets_size` scenes) the route, the agents in reach and the logged traffic's agent
    tables, and one MjData per compiled model, so that a reset costs a table copy at most.
    """

    def __init__(self, config: SimConfig | None = None, cache: SceneCache | None = None, assets_size: int = 512):
        self.config = config or SimConfig()
        self.cache = cache if cache is not None else DEFAULT_CACHE
        self.lidar = Lidar(self.config.lidar_beams, self.config.lidar_range)
        self._assets: OrderedDict[tuple, _SceneAssets] = OrderedDict()
        self._tables: OrderedDict[tuple, tuple[_Tables, EdgeSensor, mujoco.MjData]] = OrderedDict()
        self._assets_size = assets_size
        self.scene: CompiledScene | None = None

    @staticmethod
    def _lru(cache: OrderedDict, key: tuple, make, size: int):
        value = cache.get(key)
        if value is None:
            value = make()
            cache[key] = value
            while len(cache) > size:
                cache.popitem(last=False)
        else:
            cache.move_to_end(key)
        return value

    # ------------------------------------------------------------------ reset
    def _scene_assets(self, scenario: Scenario) -> _SceneAssets:
        def make() -> _SceneAssets:
            route = build_route(scenario, self.config.route)
            mask = reachable_mask(
                scenario.x, scenario.y, scenario.valid, scenario.length, scenario.width, _ego_size(scenario), route,
                self.config.reach,
            )  # fmt: skip
            mask[scenario.sdc] = False
            return _SceneAssets(route, np.flatnonzero(mask))

        key = (scenario.scenario_id, content_hash(scenario), self.config.route, self.config.reach)
        return self._lru(self._assets, key, make, self._assets_size)

    def _model_agents(
        self, scenario: Scenario, assets: _SceneAssets, tracks: AgentTracks | None, changed: np.ndarray | None
    ) -> tuple[np.ndarray, AgentTracks | None, np.ndarray | None]:
        """The agents the model must hold (those that come within reach, logged or in `tracks`, and the adversary),
        and `tracks` / `changed` as the tables need them (tracks None when no agent differs from the log)."""
        agents = set(assets.logged_reach.tolist())
        agents.add(int(scenario.adversary))
        if tracks is not None:
            if tracks.x.shape != scenario.x.shape:
                raise CatbenchError(f"{scenario.scenario_id}: tracks must be {scenario.x.shape}, got {tracks.x.shape}")
            if changed is None:
                differs = (tracks.valid != scenario.valid) | (
                    tracks.valid & ((tracks.x != scenario.x) | (tracks.y != scenario.y) | (tracks.yaw != scenario.yaw))
                )
                changed = np.flatnonzero(differs.any(axis=1))
            changed = np.asarray(changed, np.int64)
            if len(changed):
                mask = reachable_mask(
                    tracks.x[changed], tracks.y[changed], tracks.valid[changed], scenario.length[changed],
                    scenario.width[changed], _ego_size(scenario), assets.route, self.config.reach,
                )  # fmt: skip
                agents.update(int(a) for a in changed[mask])
            else:
                tracks = None
        agents.discard(int(scenario.sdc))
        return np.array(sorted(agents), np.int64), tracks, changed

    def _bind_scene(
        self, scenario: Scenario, scene: CompiledScene, tracks: AgentTracks | None, changed: np.ndarray | None
    ) -> None:
        """The episode's tables (the scene's logged ones, re-tabulated for `changed` agents) and the MjData views."""
        cfg = self.config
        logged = AgentTracks.logged(scenario)

        def make():
            tables = _episode_tables(scenario, scene, logged, cfg.substeps, self.lidar)
            return tables, EdgeSensor(scene.curb_segments, cfg.side_range), mujoco.MjData(scene.model)

        base, self.edges, self.data = self._lru(self._tables, scene.key, make, self._assets_size)
        if tracks is None:
            self.tracks, tables = logged, base
        else:
            self.tracks, tables = (
                tracks,
                _episode_tables(scenario, scene, tracks, cfg.substeps, self.lidar, base, changed),
            )
        self.model = scene.model
        self._t = tables
        self._col_of = {int(a): j for j, a in enumerate(scene.agents)}
        slots, n_a = scene.slots, len(scene.agents)
        mocap_pos, mocap_quat = self.data.mocap_pos, self.data.mocap_quat
        if scene.ego_qpos >= 0:
            qpos = self.data.qpos[scene.ego_qpos : scene.ego_qpos + 7 * slots].reshape(slots, 7)
            self._ego_pos, self._ego_quat = qpos[:, :3], qpos[:, 3:]
        else:
            m = scene.ego_mocap
            self._ego_pos, self._ego_quat = mocap_pos[m : m + slots], mocap_quat[m : m + slots]
        # [slots * A, 3 | 4], slot-major: one table slice fills every slot.
        self._agent_pos, self._agent_quat = mocap_pos[: slots * n_a], mocap_quat[: slots * n_a]
        self._no_contacts: list[tuple[list[int], bool]] = [([], False)] * slots

    def _reset_ego(self, scenario: Scenario, ego_control: str) -> None:
        """The ego at its first logged pose (replay: the logged table's first substep) and the episode's records."""
        cfg = self.config
        sdc = scenario.sdc
        self.wheelbase = cfg.dynamics.wheelbase_fraction * float(scenario.length[sdc])
        self._ego_z = 0.5 * float(scenario.height[sdc])
        if ego_control == "replay":
            self._ego_table = logged_ego_poses(scenario, cfg.substeps)
            ex, ey, eyaw, espeed = (float(v[0]) for v in self._ego_table)
        else:
            first = int(np.flatnonzero(scenario.valid[sdc])[0])
            ex, ey = float(scenario.x[sdc, first]), float(scenario.y[sdc, first])
            eyaw = float(scenario.yaw[sdc, first])
            espeed = min(float(math.hypot(scenario.vx[sdc, first], scenario.vy[sdc, first])), cfg.dynamics.max_speed)
        self.ego = BicycleState(ex, ey, eyaw, espeed)
        self.frame = 0
        self._k = 0
        self.trajectory: list[tuple[float, float, float]] = [(ex, ey, eyaw)]
        self.speeds: list[float] = [espeed]
        self.projection: Projection = self.route.project(ex, ey)
        # Overlaps at reset are spawn overlaps: the episode starts with them.
        touching, _ = self.collide(0, ex, ey, eyaw)
        self._excused: set[int] = set(touching)
        self.spawn_overlaps = len(touching)

    def reset(
        self,
        scenario: Scenario,
        tracks: AgentTracks | None = None,
        ego_control: str = "policy",
        changed: np.ndarray | None = None,
    ) -> None:
        """Load `scenario` with the episode's traffic `tracks` (default: the log) at frame 0.

        `changed` lists the agents whose tracks differ from the log (None: compare them); only those are tested
        for reach and tabulated again, so that an episode with a generated opponent reuses the scene's compiled
        model whenever the opponent stays among the agents the model already holds.
        """
        if ego_control not in EGO_CONTROLS:
            raise ValueError(f"ego_control must be one of {EGO_CONTROLS}, got {ego_control!r}")
        cfg = self.config
        assets = self._scene_assets(scenario)
        agents, tracks, changed = self._model_agents(scenario, assets, tracks, changed)
        scene = self.cache.get(scenario, assets.route, cfg.reach, agents, cfg.compiler, cfg.substeps, cfg.substep_dt)
        self._bind_scene(scenario, scene, tracks, changed)
        self.scene, self.scenario, self.route, self.ego_control = scene, scenario, assets.route, ego_control
        self._reset_ego(scenario, ego_control)

    # ------------------------------------------------------------------ stepping
    @property
    def lidar_frames(self) -> LidarFrames:
        """The episode's tabulated lidar boxes (what `Lidar.scan_frame` reads)."""
        return self._t.lidar

    def collide(self, k: int, x: float, y: float, yaw: float) -> tuple[list[int], bool]:
        """Place the agents at substep k and the ego at (x, y, yaw) (in every slot), run the collision pipeline;
        return the agents the ego penetrates and whether it penetrates a curb."""
        half = 0.5 * yaw
        self._ego_pos[:] = (x, y, self._ego_z)
        self._ego_quat[:] = (math.cos(half), 0.0, 0.0, math.sin(half))
        n_a = len(self.scene.agents)
        self._agent_pos.reshape(-1, n_a, 3)[:] = self._t.mocap_pos[k]
        self._agent_quat.reshape(-1, n_a, 4)[:] = self._t.mocap_quat[k]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        return self._contacts()[-1]

    def _contacts(self) -> list[tuple[list[int], bool]]:
        """Per slot, after the last collision pass: the agents its ego penetrates (first-hit order) and whether it
        penetrates a curb."""
        out: list[tuple[list[int], bool]] = [([], False) for _ in range(self.scene.slots)]
        if not self.data.ncon:
            return out
        contact = self.data.contact
        code, slot = self.scene.geom_code, self.scene.geom_slot
        geoms = contact.geom
        for c in np.flatnonzero(contact.dist < 0):
            g1, g2 = geoms[c]
            ego, other = (g1, g2) if code[g1] == GEOM_EGO else (g2, g1)
            touching, curb = out[slot[ego]]
            agent = int(code[other])
            if agent == GEOM_CURB:
                out[slot[ego]] = (touching, True)
            elif agent >= 0 and agent not in touching:
                touching.append(agent)
        return out

    def _collide_substeps(self, xs: list[float], ys: list[float], yaws: list[float]) -> tuple[list[int], bool, int]:
        """Substeps `_k + 1 ...` with the ego at these poses: (crashes in first-hit order, a curb touched, new spawn
        overlaps). One collision pass covers as many substeps as the model has slots; only the ego's x, y and
        heading quaternion are written (the rest of its pose is constant, written by `collide` at reset)."""
        pos, quat = self._ego_pos, self._ego_quat
        agent_pos, agent_quat = self._agent_pos, self._agent_quat
        table_pos, table_quat, appear_table = self._t.mocap_pos, self._t.mocap_quat, self._t.appear
        model, data = self.model, self.data
        slots = len(pos)
        cos, sin = math.cos, math.sin
        excused = self._excused
        crashed: list[int] = []
        curb_hit = False
        new_spawn = 0
        k = self._k
        for start in range(0, len(xs), slots):
            pos[:, 0] = xs[start : start + slots]
            pos[:, 1] = ys[start : start + slots]
            half = [0.5 * yaw for yaw in yaws[start : start + slots]]
            quat[:, 0] = [cos(h) for h in half]
            quat[:, 3] = [sin(h) for h in half]
            agent_pos[:] = table_pos[k + 1 : k + 1 + slots].reshape(agent_pos.shape)
            agent_quat[:] = table_quat[k + 1 : k + 1 + slots].reshape(agent_quat.shape)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            for touching, curb in self._contacts() if data.ncon else self._no_contacts:
                k += 1
                curb_hit |= curb
                if touching or excused:
                    appear = appear_table[k]
                    col = self._col_of
                    for a in touching:
                        if a in excused:
                            continue
                        if appear[col[a]]:
                            excused.add(a)
                            new_spawn += 1
                        elif a not in crashed:
                            crashed.append(a)
                    excused = excused.intersection(touching)
        self._k = k
        self._excused = excused
        return crashed, curb_hit, new_spawn

    def step(self, action0: float = 0.0, action1: float = 0.0) -> StepEvents:
        """One decision: apply the normalised action (ignored under replay) for `substeps` substeps."""
        cfg = self.config
        ego = self.ego
        n = cfg.substeps
        dt = cfg.substep_dt
        if self.ego_control == "replay":
            k = self._k
            xs, ys, yaws, speeds = (v[k + 1 : k + n + 1].tolist() for v in self._ego_table)
            prev = yaws[-2] if n > 1 else ego.yaw
            speed = speeds[-1]
            yaw_rate = ((yaws[-1] - prev + math.pi) % (2.0 * math.pi) - math.pi) / dt
            steer = math.atan(self.wheelbase * yaw_rate / speed) if speed > 0.5 else 0.0
        else:
            steer, accel = command(action0, action1, cfg.dynamics)
            xs, ys, yaws, speed, yaw_rate = advance_substeps(
                ego.x, ego.y, ego.yaw, ego.speed, steer, accel, self.wheelbase, dt, cfg.dynamics, n
            )
        crashed, curb_hit, new_spawn = self._collide_substeps(xs, ys, yaws)
        x, y, yaw = xs[-1], ys[-1], yaws[-1]
        ego.x, ego.y, ego.yaw, ego.speed, ego.steer, ego.yaw_rate = x, y, yaw, speed, steer, yaw_rate
        self.frame += 1
        self.spawn_overlaps += new_spawn
        self.projection = self.route.project(x, y, self.projection.s)
        self.trajectory.append((x, y, yaw))
        self.speeds.append(speed)
        return StepEvents(tuple(crashed), curb_hit, new_spawn)

    # ------------------------------------------------------------------ sensing
    def is_vehicle(self, agent: int) -> bool:
        """Whether a crash with this agent is a vehicle crash (not a VRU crash, not an object crash)."""
        return int(self.scenario.agent_type[agent]) == AgentType.VEHICLE

    def is_object(self, agent: int) -> bool:
        """Whether this agent is a static object (`AgentType.OTHER`: cones, barriers, unset types), whose contact
        is an object crash, kept apart from vehicle and VRU crashes as MetaDrive and the CAT release keep it."""
        return int(self.scenario.agent_type[agent]) == AgentType.OTHER

    def lidar_scan(self) -> np.ndarray:
        """[B] distances (m) from the ego to the agents valid at the current frame."""
        ego = self.ego
        return self.lidar.scan_frame(self._t.lidar, self.frame, ego.x, ego.y, ego.yaw)

    def side_distances(self) -> tuple[float, float]:
        """(left, right) distance (m) from the ego centre to the nearest road edge, capped at `side_range`."""
        ego = self.ego
        return self.edges.distances(ego.x, ego.y, ego.yaw)

    def ego_trajectory(self) -> np.ndarray:
        """[F + 1, 3] float32 (x, y, yaw) of the ego at frames 0..frame."""
        return np.asarray(self.trajectory, np.float32)
