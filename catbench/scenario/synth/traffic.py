"""IDM traffic on the synthetic maps: agents, junction priorities, the simulation, spawning without overlaps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from catbench.constants import DT, N_FRAMES
from catbench.geometry import boxes_overlap, make_boxes
from catbench.scenario.synth.roads import _follow, _lane_path, _Map, _Path
from catbench.scenario.types import (
    AgentType,
    LaneState,
)

# IDM (Treiber, Hennecke & Helbing 2000): jam gap (m), time headway (s), exponent, comfortable deceleration (m/s^2);
# each driver's desired speed is the lane's speed x U(0.7, 1.1).
IDM_GAP = 2.0
IDM_HEADWAY = 1.5
IDM_DELTA = 4
IDM_COMFORT_DECEL = 2.0
MAX_DECEL = 9.0
ANTICIPATION_DECEL = 1.5
"""Deceleration (m/s^2) with which a driver slows ahead of a slower lane (a sharp turn) on its path."""
GAP_ACCEPTANCE = 3.5
"""Seconds: a vehicle yields at a connector while a higher-priority vehicle is due at a conflicting one sooner."""
GAP_HORIZON = 50.0
"""Metres: higher-priority vehicles farther than this from their stop line are not yielded to."""
DIVERGE_TAIL = 15.0
"""Metres a vehicle stays a follower's leader after their paths split (its tail is still near the split)."""


@dataclass
class _Agent:
    kind: AgentType
    length: float
    width: float
    height: float
    path: _Path
    s0: float
    factor: float  # desired speed / lane cruise speed
    a_max: float
    v_frac: float  # initial speed as a fraction of the desired speed (capped by the gap ahead)
    static: bool = False
    protected: bool = False
    pose: tuple = ()  # (x, y, heading) at s0

    def __post_init__(self) -> None:
        self.pose = self.path.at(np.array(self.s0))


@dataclass(frozen=True)
class _Junction:
    """Connector lanes and their right-of-way: conflicts, priorities and signal states per frame."""

    lanes: np.ndarray  # [K] lane indices of the connectors
    conflict: np.ndarray  # [K, K] bool: the two connectors come close and do not share an entry lane
    zone_in: np.ndarray  # [K, K] arc length on connector b where it comes within reach of connector a
    zone_out: np.ndarray  # [K, K] arc length on connector b where it leaves that reach
    priority: np.ndarray  # [K]
    red: np.ndarray  # [K, T] bool
    yellow: np.ndarray  # [K, T] bool

    @staticmethod
    def of(m: _Map) -> _Junction:
        ids = np.array([k for k, lane in enumerate(m.lanes) if lane.connector], np.int64)
        n = len(ids)
        conflict = np.zeros((n, n), bool)
        zone_in, zone_out = np.zeros((n, n)), np.zeros((n, n))
        trees = [cKDTree(m.lanes[k].points) for k in ids]
        for a in range(n):
            for b in range(n):
                la, lb = m.lanes[ids[a]], m.lanes[ids[b]]
                if a == b or set(la.entries) & set(lb.entries):
                    continue
                near = np.isfinite(trees[a].query(lb.points, distance_upper_bound=3.2)[0])  # truck half-widths+
                if near.any():
                    s_b = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(lb.points, axis=0), axis=1))])
                    conflict[a, b] = True
                    zone_in[a, b], zone_out[a, b] = s_b[near].min(), s_b[near].max()
        state = np.array(
            [m.signal_plan.get(m.lanes[k].signal, np.full(N_FRAMES, LaneState.UNKNOWN, np.int8)) for k in ids]
        ).reshape(n, N_FRAMES)
        return _Junction(
            ids,
            conflict,
            zone_in,
            zone_out,
            np.array([m.lanes[k].priority for k in ids], np.int64),
            np.isin(state, [LaneState.STOP, LaneState.ARROW_STOP]),
            np.isin(state, [LaneState.CAUTION, LaneState.ARROW_CAUTION]),
        )


def _pair_map(m: _Map, pi: _Path, pj: _Path) -> tuple[float, float, float, float] | None:
    """How agent j on path pj appears in the path coordinate of pi: (offset, lo, hi, lo_proj) such that j sits at
    s_j + offset on pi while lo <= s_j <= hi and s_j + offset >= lo_proj, or None when the paths share no lane.

    The window starts one lane before the first shared lane on both paths (two paths that merge see each other
    there: a zipper) and ends DIVERGE_TAIL after the last shared lane (a leader that turned off is still near the
    split)."""
    key = (pi.lanes, pj.lanes)
    if key not in m.pair_cache:
        m.pair_cache[key] = _pair_map_uncached(m, pi, pj)
    return m.pair_cache[key]


def _pair_map_uncached(m: _Map, pi: _Path, pj: _Path) -> tuple[float, float, float, float] | None:
    pos = {lane: k for k, lane in enumerate(pi.lanes)}
    b0 = next((k for k, lane in enumerate(pj.lanes) if lane in pos), None)
    if b0 is None:
        return None
    a0, b1 = pos[pj.lanes[b0]], b0
    while (
        b1 + 1 < len(pj.lanes) and a0 + b1 + 1 - b0 < len(pi.lanes) and pi.lanes[a0 + b1 + 1 - b0] == pj.lanes[b1 + 1]
    ):
        b1 += 1
    lo = pj.starts[b0] - m.lanes[pj.lanes[b0 - 1]].length if b0 > 0 else -np.inf
    hi = pj.starts[b1] + m.lanes[pj.lanes[b1]].length + DIVERGE_TAIL if b1 < len(pj.lanes) - 1 else np.inf
    merging = a0 > 0 and b0 > 0
    lo_proj = pi.starts[a0] - m.lanes[pi.lanes[a0 - 1]].length if merging else -np.inf
    return float(pi.starts[a0] - pj.starts[b0]), float(lo), float(hi), float(lo_proj)


def _envelope(m: _Map, path: _Path, factor: float, n_grid: int) -> np.ndarray:
    """Desired speed on a 0.5 m grid of the path: the lane's cruise speed, lowered ahead of slower lanes so that a
    driver brakes at ANTICIPATION_DECEL into a sharp turn instead of at its entry."""
    grid = np.arange(n_grid) * 0.5
    cruise = factor * np.array([m.lanes[k].cruise for k in path.lanes])
    env = cruise[np.clip(np.searchsorted(path.starts, grid, side="right") - 1, 0, len(cruise) - 1)]
    for k in range(1, len(cruise)):
        ahead = path.starts[k] - grid
        env = np.where(
            ahead > 0, np.minimum(env, np.sqrt(cruise[k] ** 2 + 2 * ANTICIPATION_DECEL * np.maximum(ahead, 0.0))), env
        )
    return env


def _pair_relations(m: _Map, agents: list[_Agent]) -> tuple[np.ndarray, ...]:
    """[N, N] `_pair_map` of every ordered pair (offset 0, window (inf, -inf), projection floor -inf without one)."""
    n = len(agents)
    offset, lo, hi = np.zeros((n, n)), np.full((n, n), np.inf), np.full((n, n), -np.inf)
    lo_proj = np.full((n, n), -np.inf)
    for i, ai in enumerate(agents):
        for j, aj in enumerate(agents):
            rel = None if i == j else _pair_map(m, ai.path, aj.path)
            if rel is not None:
                offset[i, j], lo[i, j], hi[i, j], lo_proj[i, j] = rel
    return offset, lo, hi, lo_proj


@dataclass
class _Control:
    """Each agent's first connector through the junction (one junction per map) and the pairwise conflicts there.

    Attributes:
      kk: [N] the connector's index in `junction.lanes` (0 where `has_ctrl` is False); ctrl_s: [N] where it starts
        on the agent's path (its stop line); conflict, zone_in, zone_out, outranks: [N, N] as `_simulate` reads them.
    """

    junction: _Junction
    has_ctrl: np.ndarray
    kk: np.ndarray
    ctrl_s: np.ndarray
    prio: np.ndarray
    conflict: np.ndarray | None = None
    zone_in: np.ndarray | None = None
    zone_out: np.ndarray | None = None
    outranks: np.ndarray | None = None

    @staticmethod
    def of(junction: _Junction, agents: list[_Agent]) -> _Control:
        n = len(agents)
        index = {int(lane): k for k, lane in enumerate(junction.lanes)}
        ctrl = np.full(n, -1)
        ctrl_s = np.full(n, np.inf)
        for i, a in enumerate(agents):
            for p, lane in enumerate(a.path.lanes):
                if lane in index:
                    ctrl[i], ctrl_s[i] = index[lane], a.path.starts[p]
                    break
        has_ctrl, kk = ctrl >= 0, np.maximum(ctrl, 0)
        prio = junction.priority[kk] if len(junction.lanes) else np.zeros(n, np.int64)
        control = _Control(junction, has_ctrl, kk, ctrl_s, prio)
        if len(junction.lanes):  # [i, j]: j's connector conflicts with i's; the conflict zone in j's path coordinate
            control.conflict = junction.conflict[kk[:, None], kk[None, :]] & has_ctrl[:, None] & has_ctrl[None, :]
            control.zone_in = ctrl_s[None, :] + junction.zone_in[kk[:, None], kk[None, :]]
            control.zone_out = ctrl_s[None, :] + junction.zone_out[kk[:, None], kk[None, :]]
            control.outranks = prio[None, :] > prio[:, None]
        return control

    def must_stop_at_start(self, s: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Agents that start before a red / yellow light or a higher-priority connector, and their stop gaps."""
        junction, kk, prio = self.junction, self.kk, self.prio
        stop_gap = self.ctrl_s - (s + 0.5 * length)
        must_stop = (
            self.has_ctrl
            & (stop_gap > 0)
            & (
                junction.red[kk, 0]
                | junction.yellow[kk, 0]
                | (junction.conflict[kk] & (junction.priority[None] > prio[:, None])).any(axis=1)
            )
        )
        return must_stop, stop_gap

    def stop_gap(self, t: int, s: np.ndarray, v: np.ndarray, length: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """[N] distance to the stop line of the agents that must stop there at frame t, inf for the others."""
        junction, kk, ctrl_s, has_ctrl = self.junction, self.kk, self.ctrl_s, self.has_ctrl
        front, rear = s + 0.5 * length, s - 0.5 * length
        before = has_ctrl & (front < ctrl_s)
        stop_gap = ctrl_s - front
        soft, hard = stop_gap >= v * v / 6.0, stop_gap >= v * v / 12.0
        will_stop = before & ((junction.red[kk, t] & hard) | (junction.yellow[kk, t] & soft))
        # i waits at its stop line for every j on a conflicting connector that has not yet cleared the
        # conflict zone and is either committed (past its own stop line) or outranks i and is due there soon
        committed = has_ctrl & (front >= ctrl_s) & alive
        approaching = before & ~will_stop & alive & (stop_gap < GAP_HORIZON)
        due = (self.zone_in - front[None, :]) < GAP_ACCEPTANCE * np.maximum(v, 3.0)[None, :]
        uncleared = rear[None, :] <= self.zone_out
        threat = self.conflict & uncleared & (committed[None, :] | (approaching[None, :] & self.outranks & due))
        stop = will_stop | (before & hard & threat.any(axis=1))
        return np.where(stop, np.maximum(stop_gap, 0.0), np.inf)


def _simulate(m: _Map, junction: _Junction, agents: list[_Agent]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IDM along each agent's path at 10 Hz; returns path coordinate s, speed v ([N, T]) and `alive` (the front of the
    vehicle has not yet left the end of its path)."""
    ar = np.arange(len(agents))
    length = np.array([a.length for a in agents])
    plen = np.array([a.path.length for a in agents])
    a_max = np.array([a.a_max for a in agents])
    static = np.array([a.static for a in agents])
    n_grid = int(plen.max() / 0.5) + 2
    env = np.stack([_envelope(m, a.path, a.factor, n_grid) for a in agents])
    offset, lo, hi, lo_proj = _pair_relations(m, agents)
    half_sum = 0.5 * (length[:, None] + length[None, :])
    control = _Control.of(junction, agents)
    n_conn = len(junction.lanes)
    s = np.array([a.s0 for a in agents])

    def leaders(s: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sj = s[None, :]
        proj = sj + offset
        ahead = (sj >= lo) & (sj <= hi) & (proj >= lo_proj) & alive[None, :] & (proj > s[:, None])
        gap = np.where(ahead, proj - s[:, None] - half_sum, np.inf)
        lead = gap.argmin(axis=1)
        return lead, gap[ar, lead]

    # initial speed: a fraction of the desired speed, low enough to stop behind the leader / at a red light
    alive = s + 0.5 * length <= plen
    lead, gap = leaders(s, alive)
    v = np.array([a.v_frac for a in agents]) * env[ar, np.clip((s / 0.5).astype(int), 0, n_grid - 1)]
    v = np.minimum(v, np.sqrt(6.0 * np.maximum(np.nan_to_num(gap, posinf=1e6) - IDM_GAP, 0.0)))
    if n_conn:
        must_stop, stop_gap = control.must_stop_at_start(s, length)
        v = np.where(must_stop, np.minimum(v, np.sqrt(6.0 * np.maximum(stop_gap - IDM_GAP, 0.0))), v)
    v[static] = 0.0

    out_s, out_v = np.zeros((len(agents), N_FRAMES)), np.zeros((len(agents), N_FRAMES))
    for t in range(N_FRAMES):
        out_s[:, t], out_v[:, t] = s, v
        if t == N_FRAMES - 1:
            break
        alive = s + 0.5 * length <= plen
        lead, gap = leaders(s, alive)
        has_lead = np.isfinite(gap)
        v_lead = np.where(has_lead, v[lead], 0.0)
        if n_conn:
            stop_gap = control.stop_gap(t, s, v, length, alive)
            closer = stop_gap < gap
            gap, v_lead = np.where(closer, stop_gap, gap), np.where(closer, 0.0, v_lead)
        v0 = env[ar, np.clip((s / 0.5).astype(int), 0, n_grid - 1)]
        s_star = IDM_GAP + np.maximum(
            0.0, v * IDM_HEADWAY + v * (v - v_lead) / (2 * np.sqrt(a_max * IDM_COMFORT_DECEL))
        )
        interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
        acc = np.clip(a_max * (1 - (v / np.maximum(v0, 0.1)) ** IDM_DELTA - interaction), -MAX_DECEL, a_max)
        v_new = np.maximum(v + acc * DT, 0.0)
        s_new = s + 0.5 * (v + v_new) * DT
        s, v = np.where(static, s, s_new), np.where(static, 0.0, v_new)
    return out_s, out_v, out_s + 0.5 * length[:, None] <= plen[:, None]


def _overlapping_pairs(x, y, yaw, half_l, half_w, alive) -> list[tuple[int, int]]:
    """Agent pairs whose boxes overlap on some frame where both are alive."""
    i, j = np.triu_indices(len(x), 1)
    radius = np.hypot(half_l, half_w)
    near = alive[i] & alive[j] & (np.hypot(x[j] - x[i], y[j] - y[i]) < (radius[i] + radius[j])[:, None])
    p, t = np.nonzero(near)
    hit = boxes_overlap(
        make_boxes(x[i[p], t], y[i[p], t], yaw[i[p], t], 2 * half_l[i[p]], 2 * half_w[i[p]]),
        make_boxes(x[j[p], t], y[j[p], t], yaw[j[p], t], 2 * half_l[j[p]], 2 * half_w[j[p]]),
    )
    return sorted({(int(i[q]), int(j[q])) for q in p[hit]})


def _car_size(rng: np.random.Generator, truck: bool = False) -> tuple[float, float, float]:
    if truck:
        return rng.uniform(7.0, 9.0), rng.uniform(2.4, 2.6), rng.uniform(3.0, 3.6)
    return (
        float(np.clip(rng.normal(4.5, 0.3), 3.9, 5.3)),
        float(np.clip(rng.normal(1.9, 0.08), 1.7, 2.1)),
        float(np.clip(rng.normal(1.6, 0.12), 1.4, 1.95)),
    )


def _vehicle(
    m: _Map, rng: np.random.Generator, lanes: list[int], s0: float, truck=False, protected=False, static=False
) -> _Agent:
    size = _car_size(rng, truck)
    path = _lane_path(m, lanes)
    return _Agent(
        AgentType.VEHICLE, *size, path, max(s0, 0.5 * size[0]), rng.uniform(0.7, 1.1), rng.uniform(1.2, 2.0),
        rng.uniform(0.7, 1.0) if protected else rng.uniform(0.4, 1.0), static=static, protected=protected,
    )  # fmt: skip


def _fits(m: _Map, new: _Agent, agents: list[_Agent]) -> bool:
    """A new agent keeps clear of the others at its spawn pose: boxes apart by a margin, and along shared lanes a
    gap of 3 m (20 m in front of the SDC and the adversary, so that they are not born stuck); and not on the
    quiet end of a lane (the oncoming flow an SDC waits to turn across gets a gap)."""
    first = new.path.lanes[0]
    if not new.protected and first in m.quiet and m.lanes[first].length - new.s0 < m.quiet[first]:
        return False
    x, y, th = new.pose
    for a in agents:
        xa, ya, tha = a.pose
        margin = (1.4, 0.6)  # length, width (m) added to both boxes
        if boxes_overlap(make_boxes(x, y, th, new.length + margin[0], new.width + margin[1]),
                         make_boxes(xa, ya, tha, a.length + margin[0], a.width + margin[1])):  # fmt: skip
            return False
        for p, q in ((new, a), (a, new)):
            rel = _pair_map(m, p.path, q.path)
            if rel is not None and rel[1] <= q.s0 <= rel[2] and q.s0 + rel[0] >= rel[3]:
                ahead = q.s0 + rel[0] - p.s0  # q ahead of p along p's path when positive
                need = 0.5 * (p.length + q.length) + (20.0 if p.protected and not q.protected and ahead > 0 else 3.0)
                if abs(ahead) < need:
                    return False
    return True


def _spawn_traffic(m: _Map, rng: np.random.Generator, agents: list[_Agent], n_vehicles: int, layout: str) -> None:
    """Add parked cars, a cyclist and moving vehicles on random lanes, following random exits."""
    protected_lanes = {lane for a in agents for lane in a.path.lanes}
    starts = [k for k, lane in enumerate(m.lanes) if not lane.connector]
    weights = np.array([m.lanes[k].length for k in starts])
    weights /= weights.sum()
    if layout != "merge" and rng.random() < 0.3:  # a parked car near the far end of a road leaving the scene
        ends = [k for k in starts if not m.lanes[k].exits and k not in protected_lanes and m.lanes[k].length > 40]
        if ends:
            lane = int(rng.choice(ends))
            car = _vehicle(m, rng, [lane], m.lanes[lane].length - rng.uniform(5.0, 25.0), static=True)
            if _fits(m, car, agents):
                agents.append(car)
    if layout != "merge" and rng.random() < 0.3:  # a cyclist on an outer lane, going straight or right
        outer = [k for k in starts if not m.lanes[k].rights]
        for _ in range(5):
            lane = int(rng.choice(outer))
            path = _lane_path(m, _follow(m, [lane], rng, ("through", "right")))
            bike = _Agent(
                AgentType.CYCLIST, rng.uniform(1.7, 1.9), rng.uniform(0.6, 0.8), rng.uniform(1.6, 1.8), path,
                rng.uniform(1.0, m.lanes[lane].length), rng.uniform(4.0, 7.0) / m.lanes[lane].speed,
                rng.uniform(0.8, 1.2), rng.uniform(0.6, 1.0),
            )  # fmt: skip
            if _fits(m, bike, agents):
                agents.append(bike)
                break
    placed = 0
    for _ in range(10 * n_vehicles):
        if placed >= n_vehicles:
            break
        lane = int(starts[rng.choice(len(starts), p=weights)])
        truck = rng.random() < 0.1
        lanes = _follow(m, [lane], rng, ("through",) if truck else ())
        car = _vehicle(m, rng, lanes, rng.uniform(0.0, m.lanes[lane].length), truck=truck)
        if _fits(m, car, agents):
            agents.append(car)
            placed += 1
