"""Scenario -> MuJoCo model, compiled once per scene and cached.

What the model holds:
- a ground plane and, in geom group `GROUP_VISUAL`, the painted road lines and crosswalks as three thin meshes
  (white lines, yellow lines, crosswalks): one geom each, so that thousands of line segments cost nothing in
  `mj_kinematics`; contype = conaffinity = 0, they never collide;
- road edges as thin static curb boxes (group `GROUP_CURB`), simplified with Douglas-Peucker and culled to the
  region the ego can reach (below);
- every agent the ego can reach as a mocap box body (group `GROUP_AGENT`), logged length x width x height;
- the ego, a box of the SDC's logged size (group `GROUP_EGO`), as one of two variants:
  `"free"` (default): a free-joint body whose pose is written into qpos each substep; contype/conaffinity bits
  make it the only geom that collides (curbs and agents have contype 0, conaffinity 1, so they never collide with
  each other). `"mocap_pairs"`: a mocap body with an explicit <pair> to every curb and agent (two mocap bodies
  never collide through bits, MuJoCo treats them as static). On the test scenes the free joint is ~1.4x faster
  (see `catbench.bench.sim_design`), hence the default.
- one *slot* per physics substep of a decision (`batch_substeps`, the default): the agents and the ego once per slot,
  slot s colliding only with itself (contype / conaffinity bit s; the curbs take every bit), so that one
  `mj_kinematics` + `mj_collision` pass checks all substeps of a decision step. The last slot is the visible one
  (the groups above, `CompiledScene.geom_agent`); the earlier slots' geoms are in group `GROUP_SLOT`, which the
  renderer leaves out. MuJoCo sorts contacts by body pair, so each slot sees its contacts in the order a
  one-slot model gives them; every collision test of a slot (the world body's tree against its ego, its ego
  against each of its agents) is the same computation on the same poses, so the contacts are the same.

Reach. The simulation ends an episode once the ego centre is more than `lateral_limit` from the route (checked at
every decision step, between which the ego moves at most `max_speed * dt`), so the ego's box never gets farther
than `reach = lateral_limit + max_speed * dt + margin` plus its half-diagonal from the route polyline. A curb
segment or an agent that never comes that close cannot be touched and is left out of the model; the test is
conservative (sampled at `CULL_SPACING`, with the sampling slack added). Agents left out of the collision model
still exist for the lidar, which is computed outside MuJoCo (`catbench.sim.lidar`).

Road edges the log drives through. WOMD road-edge polylines are not always barriers: they run unbroken across
driveway and parking-lot entrances, and a few cut across lanes. On the 98 test scenes one logged SDC path crosses
such an edge (scene 42e1602896800680: a ROAD_EDGE_BOUNDARY drawn straight across the SDC's lane at x = -33 m),
which would make the log itself "off road". The log is the ground truth of where a car can drive, so curbs the
logged SDC box penetrates (at any substep of its replay) are cut into `crossing_piece` pieces and the pieces it
penetrates are dropped; the rest of the edge stays. Counted in `stats["curb_pieces_dropped"]`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from catbench.geometry import (
    boxes_overlap,
    make_boxes,
    min_distance_to_points,
    polylines_to_segments,
    resample_segments,
    segments_to_boxes,
)
from catbench.scenario.types import ROAD_EDGE_TYPES, MapFeatureType, Scenario
from catbench.sim.route import Route, logged_ego_poses
from catbench.sim.visuals import WHITE_LINES, YELLOW_LINES, add_road_paint

GROUP_CURB = 0
GROUP_AGENT = 1
GROUP_EGO = 3  # group 2 is the road's paint (`catbench.sim.visuals.GROUP_VISUAL`)
GROUP_SLOT = 4
"""The agents and egos of the slots before the last (substeps that the renderer does not draw)."""

MAX_SLOTS = 30
"""Slots a model can hold (one contype / conaffinity bit each)."""

GEOM_EGO = -2
GEOM_CURB = -1
GEOM_OTHER = -3
"""`CompiledScene.geom_agent` codes for geoms that are not agents (agent geoms hold the scenario agent index)."""

PARK_Z = -100.0
"""Depth (m) at which invalid agents are parked: far below the ego, so they can never touch it."""

CULL_SPACING = 2.0
"""Spacing (m) of the route and curb samples used by the reach test; 2 x spacing is added as slack."""

EGO_VARIANTS = ("free", "mocap_pairs")

@dataclass(frozen=True)
class CompilerConfig:
    """How a scenario becomes a model.

    Attributes:
      edge_tolerance: Douglas-Peucker tolerance for road edges and road lines (m).
      curb_thickness: width of a curb box, centred on the edge line (m).
      curb_height: height of a curb box (m); any positive height overlaps every box standing on the ground.
      reach_margin: slack added to `lateral_limit + max_speed * dt` in the reach test (m).
      drop_logged_crossings: remove the pieces of curb that the logged SDC box itself penetrates (module docstring).
      crossing_piece: length (m) of the pieces a crossed curb segment is cut into before the crossed ones go.
      ego_variant: "free" or "mocap_pairs" (module docstring).
      batch_substeps: one slot per physics substep (module docstring); False gives one slot, one collision pass
        per substep (`bench sim`'s bare-MuJoCo reference is such a model).
      visual: add the ground plane, road lines and crosswalks (visual only; they never change a result).
      visual_radius: road lines and crosswalks farther than this from the route are left out (m).
      line_width: width of a painted line in the visual mesh (m).
    """

    edge_tolerance: float = 0.1
    curb_thickness: float = 0.1
    curb_height: float = 0.3
    reach_margin: float = 1.0
    drop_logged_crossings: bool = True
    crossing_piece: float = 1.0
    ego_variant: str = "free"
    batch_substeps: bool = True
    visual: bool = True
    visual_radius: float = 80.0
    line_width: float = 0.15

    def __post_init__(self) -> None:
        if self.ego_variant not in EGO_VARIANTS:
            raise ValueError(f"ego_variant must be one of {EGO_VARIANTS}, got {self.ego_variant!r}")


@dataclass(frozen=True, eq=False)
class CompiledScene:
    """A compiled scene and the maps from MuJoCo ids back to the scenario (A agents in the model, C curbs, S slots).

    Attributes:
      model: the MuJoCo model (never mutated after compilation; share it, give each user its own MjData).
      key: the cache key it was compiled under.
      agents: [A] int64 scenario indices of the agents in the model; agent j of slot s is mocap body s * A + j.
      geom_agent: [ngeom] int64 scenario agent index of each agent geom of the visible (last) slot; `GEOM_EGO` for
        its ego, `GEOM_CURB`, or `GEOM_OTHER` (visual geoms and the earlier slots).
      geom_code: [ngeom] int64 as `geom_agent`, for the geoms of every slot.
      geom_slot: [ngeom] int64 slot of each agent and ego geom, -1 for the others.
      ego_geom: geom id of the visible ego's box.
      ego_qpos: qpos address of slot 0's ego free joint, the slots' egos following 7 apart (-1 for the mocap variant).
      ego_mocap: mocap index of slot 0's ego, the slots' egos following it (-1 for the free variant).
      curb_segments: [C, 2, 2] float32 simplified, culled road-edge segments, one per curb box.
      reach: the reach distance (m) the model was culled with.
      stats: edge and agent counts before / after simplification and culling, and the compile time (s).
    """

    model: mujoco.MjModel
    key: tuple
    agents: np.ndarray
    geom_agent: np.ndarray
    ego_geom: int
    ego_qpos: int
    ego_mocap: int
    curb_segments: np.ndarray
    reach: float
    geom_code: np.ndarray
    geom_slot: np.ndarray
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def slots(self) -> int:
        return int(self.geom_slot.max(initial=0)) + 1


def _segment_distances(segments: np.ndarray, route_pts: np.ndarray, cutoff: float) -> np.ndarray:
    """[S] distance of each segment's samples (`CULL_SPACING` apart) to the route samples, inf beyond `cutoff`;
    the callers add the sampling slack (2 x CULL_SPACING)."""
    if len(segments) == 0:
        return np.zeros(0)
    pts, owner = resample_segments(segments, CULL_SPACING)
    d = min_distance_to_points(pts, route_pts, cutoff)
    out = np.full(len(segments), np.inf)
    np.minimum.at(out, owner, d)
    return out


def route_samples(route: Route) -> np.ndarray:
    """[K, 2] route points `CULL_SPACING` apart, the reach test's reference."""
    s = np.arange(0.0, route.s[-1] + CULL_SPACING, CULL_SPACING)
    return route.point_at(np.minimum(s, route.s[-1]))


def half_diagonal(length, width) -> np.ndarray:
    return 0.5 * np.hypot(np.asarray(length, np.float64), np.asarray(width, np.float64))


def reachable_mask(
    x: np.ndarray,
    y: np.ndarray,
    valid: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    ego_size: tuple[float, float],
    route: Route,
    reach: float,
) -> np.ndarray:
    """[M] bool: which of M tracks (`x, y, valid [M, T]`, box sizes `[M]`) can touch an ego box of `ego_size`
    (length, width) whose centre stays within `reach` of the route. An interpolated position lies within half a
    frame's displacement of a logged one, which is added to each track's radius."""
    route_pts = route_samples(route)
    step = np.hypot(np.diff(x, axis=1), np.diff(y, axis=1))
    step = np.where(valid[:, 1:] & valid[:, :-1], step, 0.0)
    radius = (
        reach
        + half_diagonal(*ego_size)
        + half_diagonal(length, width)
        + 0.5 * step.max(axis=1, initial=0.0)
        + 2 * CULL_SPACING
    )
    hit = np.zeros(len(x), bool)
    if len(x) == 0:
        return hit
    lo, hi = route_pts.min(axis=0) - radius.max(), route_pts.max(axis=0) + radius.max()
    track, frame = np.nonzero(valid)
    px, py = x[track, frame].astype(np.float64), y[track, frame].astype(np.float64)
    near = (px >= lo[0]) & (px <= hi[0]) & (py >= lo[1]) & (py <= hi[1])
    track, px, py = track[near], px[near], py[near]
    d = min_distance_to_points(np.stack([px, py], axis=1), route_pts)
    hit[track[d <= radius[track]]] = True
    return hit


def _near(segments: np.ndarray, route_pts: np.ndarray, radius: float) -> np.ndarray:
    return segments[_segment_distances(segments, route_pts, radius) <= radius]


def _add_visuals(spec: mujoco.MjSpec, scenario: Scenario, route_pts: np.ndarray, config: CompilerConfig) -> None:
    """The painted lines and crosswalks within `visual_radius` of the route (`catbench.sim.visuals`)."""
    radius, road_map = config.visual_radius, scenario.road_map
    white, yellow = (
        _near(road_map.segments(types, config.edge_tolerance), route_pts, radius)
        for types in (WHITE_LINES, YELLOW_LINES)
    )
    crosswalks = [
        p
        for p in road_map.polylines([MapFeatureType.CROSSWALK])
        if min_distance_to_points(p, route_pts, radius).min() <= radius
    ]
    add_road_paint(spec, white, yellow, crosswalks, config.line_width)


def drop_logged_crossings(
    curbs: np.ndarray, scenario: Scenario, substeps: int, config: CompilerConfig
) -> tuple[np.ndarray, int, int]:
    """Curb segments without the pieces the logged SDC box penetrates (the untouched runs of a crossed segment stay
    one curb each); also (segments crossed, pieces dropped)."""
    if len(curbs) == 0:
        return curbs, 0, 0
    sdc = scenario.sdc
    x, y, yaw, _ = logged_ego_poses(scenario, substeps)
    ego = make_boxes(x, y, yaw, scenario.length[sdc], scenario.width[sdc])
    crossed = boxes_overlap(ego[:, None], segments_to_boxes(curbs, config.curb_thickness)[None]).any(axis=0)
    if not crossed.any():
        return curbs, 0, 0
    kept = [curbs[~crossed]]
    dropped = 0
    for seg in curbs[crossed].astype(np.float64):
        n = max(int(math.ceil(np.linalg.norm(seg[1] - seg[0]) / config.crossing_piece)), 1)
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        pts = seg[0] + t * (seg[1] - seg[0])
        pieces = np.stack([pts[:-1], pts[1:]], axis=1)
        hit = boxes_overlap(ego[:, None], segments_to_boxes(pieces, config.curb_thickness)[None]).any(axis=0)
        dropped += int(hit.sum())
        # Runs of untouched pieces become one curb each again.
        edges = np.diff(np.concatenate([[True], hit, [True]]).astype(np.int8))
        for start, stop in zip(np.flatnonzero(edges == -1), np.flatnonzero(edges == 1), strict=True):
            kept.append(np.array([[pts[start], pts[stop]]], np.float32))
    return np.concatenate(kept), int(crossed.sum()), dropped


def _quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def _reachable_curbs(
    scenario: Scenario, route_pts: np.ndarray, reach: float, config: CompilerConfig, substeps: int
) -> tuple[np.ndarray, dict[str, float]]:
    """[C, 2, 2] curb segments within reach of the route (simplified, logged crossings dropped) and their counts."""
    ego = scenario.sdc
    ego_hd = float(half_diagonal(scenario.length[ego], scenario.width[ego]))
    edges = scenario.road_map.polylines(ROAD_EDGE_TYPES)
    raw = polylines_to_segments(edges)
    curb_radius = reach + ego_hd + 0.5 * config.curb_thickness + 2 * CULL_SPACING
    raw_distance = _segment_distances(raw, route_pts, max(curb_radius, 50.0))
    # Only edges that come within reach are simplified (most of a scene's edges are far from the route).
    owner = np.repeat(np.arange(len(edges)), [len(e) - 1 for e in edges])
    near_edges = np.unique(owner[raw_distance <= curb_radius])
    simplified = polylines_to_segments([edges[i] for i in near_edges], config.edge_tolerance)
    curbs = _near(simplified, route_pts, curb_radius)
    culled = len(curbs)
    crossed = dropped = 0
    if config.drop_logged_crossings:
        curbs, crossed, dropped = drop_logged_crossings(curbs, scenario, substeps, config)
    stats = {
        "edge_points": float(sum(len(e) for e in edges)),
        "edge_segments": float(len(raw)),
        "edge_segments_50m": float(np.count_nonzero(raw_distance <= 50.0)),
        "edge_segments_near_raw": float(np.count_nonzero(raw_distance <= curb_radius)),
        "edge_segments_near_simplified": float(len(simplified)),
        "edge_segments_reachable": float(culled),
        "curb_segments_crossed_by_log": float(crossed),
        "curb_pieces_dropped": float(dropped),
        "curbs": float(len(curbs)),
    }
    return curbs, stats


def _slot_names(slot: int, slots: int) -> str:
    """Name suffix of a slot's bodies and geoms: none for the visible (last) slot, as in a one-slot model."""
    return "" if slot == slots - 1 else f"@{slot}"


def _add_bodies(
    spec: mujoco.MjSpec, scenario: Scenario, curbs: np.ndarray, agents: np.ndarray, config: CompilerConfig,
    slots: int,
) -> None:  # fmt: skip
    """Curb geoms, then each slot's agents, then each slot's ego (and the egos' contact pairs unless they are
    free). With one slot this is the one-slot model, bit for bit."""
    world = spec.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX
    half_h = 0.5 * config.curb_height
    every_slot = (1 << slots) - 1
    for i, (cx, cy, cyaw, clen, cwid) in enumerate(segments_to_boxes(curbs, config.curb_thickness)):
        world.add_geom(
            name=f"curb{i}", type=box, size=[0.5 * clen, 0.5 * cwid, half_h], pos=[cx, cy, half_h],
            quat=_quat(float(cyaw)), contype=0, conaffinity=every_slot, group=GROUP_CURB, rgba=[0.55, 0.5, 0.45, 1],
        )  # fmt: skip
    for slot in range(slots):
        suffix, visible = _slot_names(slot, slots), slot == slots - 1
        for j, a in enumerate(agents):
            a = int(a)
            body = world.add_body(name=f"agent{j}{suffix}", mocap=True, pos=[0, 0, PARK_Z - j])
            body.add_geom(
                name=f"agent{j}{suffix}", type=box,
                size=[0.5 * scenario.length[a], 0.5 * scenario.width[a], 0.5 * scenario.height[a]],
                contype=0, conaffinity=1 << slot, group=GROUP_AGENT if visible else GROUP_SLOT, rgba=[0.2, 0.4, 0.9, 1],
            )  # fmt: skip
    ego = scenario.sdc
    ego_size = [0.5 * scenario.length[ego], 0.5 * scenario.width[ego], 0.5 * scenario.height[ego]]
    free = config.ego_variant == "free"
    for slot in range(slots):
        suffix, bit = _slot_names(slot, slots), 1 << slot
        ego_body = world.add_body(name=f"ego{suffix}", mocap=not free, pos=[0, 0, ego_size[2]])
        if free:
            ego_body.add_freejoint(name=f"ego{suffix}")
        ego_body.add_geom(
            name=f"ego{suffix}", type=box, size=ego_size, contype=bit if free else 0, conaffinity=bit if free else 0,
            group=GROUP_EGO if slot == slots - 1 else GROUP_SLOT, rgba=[0.9, 0.2, 0.2, 1],
        )  # fmt: skip
        if not free:
            for i in range(len(curbs)):
                spec.add_pair(geomname1=f"ego{suffix}", geomname2=f"curb{i}")
            for j in range(len(agents)):
                spec.add_pair(geomname1=f"ego{suffix}", geomname2=f"agent{j}{suffix}")


def _geom_owners(model: mujoco.MjModel, agents: np.ndarray, slots: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Per geom its code (agent index, GEOM_CURB, GEOM_EGO or GEOM_OTHER) and slot (-1: none), and each slot's ego
    body id; checks that the mocap and joint layout is the one the simulator writes into."""
    geom_code = np.full(model.ngeom, GEOM_OTHER, np.int64)
    geom_slot = np.full(model.ngeom, -1, np.int64)
    geom_code[model.geom_group == GROUP_CURB] = GEOM_CURB
    ego_bodies = []
    name2id = mujoco.mj_name2id
    for slot in range(slots):
        suffix = _slot_names(slot, slots)
        g = name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"ego{suffix}")
        geom_code[g], geom_slot[g] = GEOM_EGO, slot
        ego_bodies.append(name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"ego{suffix}"))
        for j, a in enumerate(agents):
            g = name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"agent{j}{suffix}")
            geom_code[g], geom_slot[g] = int(a), slot
            body = name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"agent{j}{suffix}")
            if int(model.body_mocapid[body]) != slot * len(agents) + j:
                raise AssertionError("agent mocap ids must follow the slot and agent order")
    return geom_code, geom_slot, ego_bodies


def _ego_addresses(model: mujoco.MjModel, ego_bodies: list[int], free: bool) -> tuple[int, int]:
    """(qpos address, mocap index) of slot 0's ego; the slots' egos must follow it (7 qpos or 1 mocap apart)."""
    if free:
        adr = [int(model.jnt_qposadr[model.body_jntadr[b]]) for b in ego_bodies]
        step, out = 7, (adr[0], -1)
    else:
        adr = [int(model.body_mocapid[b]) for b in ego_bodies]
        step, out = 1, (-1, adr[0])
    if adr != list(range(adr[0], adr[0] + step * len(adr), step)):
        raise AssertionError("the slots' egos must be consecutive in qpos / mocap")
    return out


def compile_scene(
    scenario: Scenario,
    route: Route,
    reach: float,
    agents: np.ndarray,
    config: CompilerConfig,
    substeps: int,
    timestep: float,
    key: tuple = (),
) -> CompiledScene:
    """Build and compile the model of `scenario` with the given agents (scenario indices) in it; `substeps` per
    frame is the resolution at which the logged SDC is replayed (for `drop_logged_crossings`) and, with
    `batch_substeps`, the number of slots; `timestep` is the model's physics step (s), `SimConfig.substep_dt`, so
    that the model's clock agrees with the simulation's."""
    t0 = time.perf_counter()
    slots = substeps if config.batch_substeps else 1
    if not 1 <= slots <= MAX_SLOTS:
        raise ValueError(f"batch_substeps needs 1 to {MAX_SLOTS} substeps, got {substeps}")
    spec = mujoco.MjSpec()
    spec.modelname = "catbench_scene"
    spec.option.timestep = timestep
    route_pts = route_samples(route)
    curbs, stats = _reachable_curbs(scenario, route_pts, reach, config, substeps)
    stats["agents_total"] = float(scenario.n_agents - 1)
    stats["agents_in_model"] = float(len(agents))
    stats["slots"] = float(slots)
    if config.visual:
        _add_visuals(spec, scenario, route_pts, config)
    _add_bodies(spec, scenario, curbs, agents, config, slots)
    model = spec.compile()
    stats["compile_s"] = time.perf_counter() - t0
    return scene_from_model(model, key, agents, curbs, reach, config, slots, stats)


def scene_from_model(
    model: mujoco.MjModel, key: tuple, agents: np.ndarray, curbs: np.ndarray, reach: float, config: CompilerConfig,
    slots: int, stats: dict[str, float],
) -> CompiledScene:  # fmt: skip
    """The `CompiledScene` of a model compiled (or stored) with these agents, curbs and slots: the maps from
    its geom ids back to the scenario."""
    geom_code, geom_slot, ego_bodies = _geom_owners(model, agents, slots)
    ego_qpos, ego_mocap = _ego_addresses(model, ego_bodies, config.ego_variant == "free")
    geom_agent = np.where(geom_slot == slots - 1, geom_code, np.where(geom_code == GEOM_CURB, GEOM_CURB, GEOM_OTHER))
    return CompiledScene(
        model=model,
        key=key,
        agents=np.asarray(agents, np.int64),
        geom_agent=geom_agent,
        ego_geom=int(np.flatnonzero((geom_code == GEOM_EGO) & (geom_slot == slots - 1))[0]),
        ego_qpos=ego_qpos,
        ego_mocap=ego_mocap,
        curb_segments=curbs,
        reach=reach,
        geom_code=geom_code,
        geom_slot=geom_slot,
        stats=stats,
    )
