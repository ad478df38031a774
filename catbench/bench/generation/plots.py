"""Bird's-eye PNGs of the generation benchmark: per scene, one panel per (agent, method) of its judged episode.

Road edges dark grey, lane centres light grey, other agents' boxes at frame 10 blue (vehicles) or green
(pedestrians, cyclists); the ego red, the opponent orange: the videos' colours (`catbench.sim.colors`). Solid
lines are what the episode played (the ego's driven path, the opponent's plan), dashed ones the log; dots along
them mark every second, labelled every 3 s, and an arrow at the end gives the direction. Filled boxes
are where the ego and opponent stand at frame 10 (when the attack starts), outlined boxes where they are at the
ego's first crash; an agent other than the opponent that the ego hits is outlined in magenta. Each panel's
title names what the ego hit. The `raw` column is the logged scene.

Every panel is rotated so that the scene's long axis runs left to right, and the figure's panels take the
scene's aspect (clamped to 1:1 .. 3:1), so a long straight road fills its panel instead of becoming a strip.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catbench.constants import CURRENT_INDEX, DT
from catbench.geometry import box_corners, make_boxes
from catbench.scenario.bank import Bank
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, AgentType, Scenario
from catbench.sim.colors import CRASH, EGO, OPPONENT, VEHICLE, VRU, hex_color

EGO_COLOR, ADV_COLOR, PARTNER_COLOR = hex_color(EGO), hex_color(OPPONENT), hex_color(CRASH)
VEHICLE_COLOR, VRU_COLOR = hex_color(VEHICLE), hex_color(VRU)
LEGEND_COLUMN_IN, LEGEND_ROW_IN = 2.3, 0.17
"""Inches one legend column is wide and one legend row high: the legend gets as many columns as the figure is wide
for (at most 4) and the rows it then needs below the panels, so it is never cut off."""
MARGIN = 15.0
"""Metres of map shown around the ego's and opponent's paths."""
MAX_ASPECT = 3.0
"""Widest panel (width / height); longer scenes get map margin above and below."""
TICK_EVERY = 10
LABEL_EVERY = 30
"""Frames between the time dots along a path, and between their labels (10 Hz: 1 s and 3 s)."""


@dataclass(frozen=True)
class PanelFrame:
    """A rotation of scene coordinates into panel coordinates: the long axis of the paths along x.

    Attributes:
      center: [2] the rotation's centre (scene metres).
      angle: the long axis' heading (rad); panel x = scene direction `angle`.
      lo, hi: [2] panel-coordinate limits (m), `MARGIN` included, widened to the panel's aspect.
    """

    center: np.ndarray
    angle: float
    lo: np.ndarray
    hi: np.ndarray

    def xy(self, points: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        d = np.asarray(points, np.float64) - self.center
        return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)

    @property
    def aspect(self) -> float:
        span = self.hi - self.lo
        return float(span[0] / span[1])


def panel_frame(points: np.ndarray, forward: np.ndarray | None = None) -> PanelFrame:
    """The frame that puts the points' principal axis along x (pointing along `forward`, the ego's direction
    of travel, so that it drives left to right), with `MARGIN` around and the aspect clamped."""
    pts = np.asarray(points, np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    center = pts.mean(axis=0)
    angle = 0.0
    if len(pts) > 1:
        _, _, vt = np.linalg.svd(pts - center, full_matrices=False)
        axis = vt[0] if forward is None or float(np.dot(vt[0], forward)) >= 0 else -vt[0]
        angle = math.atan2(axis[1], axis[0])
    frame = PanelFrame(center, angle, np.zeros(2), np.ones(2))
    q = frame.xy(pts)
    lo, hi = q.min(axis=0) - MARGIN, q.max(axis=0) + MARGIN
    span, mid = hi - lo, 0.5 * (hi + lo)
    aspect = float(np.clip(span[0] / span[1], 1.0, MAX_ASPECT))
    width = max(span[0], span[1] * aspect)
    height = width / aspect
    half = 0.5 * np.array([width, height])
    return PanelFrame(center, angle, mid - half, mid + half)


def _box(ax, frame: PanelFrame, x: float, y: float, yaw: float, length: float, width: float, **style) -> None:
    corners = box_corners(make_boxes(np.array([x]), np.array([y]), np.array([yaw]), length, width)[0])
    corners = frame.xy(corners)
    ax.fill(corners[:, 0], corners[:, 1], **style)


def _timed_path(ax, frame: PanelFrame, xy: np.ndarray, first_frame: int, color: str, **style) -> None:
    """A path with a dot each second (labelled every 3 s) and an arrow at its end giving the direction."""
    if len(xy) < 2:
        return
    q = frame.xy(xy)
    ax.plot(q[:, 0], q[:, 1], color=color, **style)
    frames = first_frame + np.arange(len(q))
    dots = frames % TICK_EVERY == 0
    ax.plot(q[dots, 0], q[dots, 1], "o", ms=2.2, color=color, zorder=style.get("zorder", 5))
    for k in np.flatnonzero((frames % LABEL_EVERY == 0) & (frames > 0)):
        ax.annotate(f"{frames[k] * DT:.0f}s", q[k], xytext=(3, 3), textcoords="offset points", fontsize=5.5,
                    color=color, zorder=9)  # fmt: skip
    end = q[-1]
    back = q[max(len(q) - 4, 0)]
    if np.linalg.norm(end - back) > 0.3:
        ax.annotate("", end, xytext=back, arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.0}, zorder=9)


def draw_panel(ax, scenario: Scenario, ego: np.ndarray | None, plan_xy: np.ndarray | None, row: Mapping | None,
               frame: PanelFrame | None = None) -> PanelFrame:  # fmt: skip
    """One panel: the map, frame-10 traffic, the ego's and the opponent's paths (see the module docstring);
    returns the panel frame used (computed from this panel's paths when not given)."""
    s, sdc, opp, now = scenario, scenario.sdc, scenario.adversary, CURRENT_INDEX
    if frame is None:
        frame = panel_frame(_view_points(s, [ego], [plan_xy]), _travel(s))
    from matplotlib.collections import LineCollection, PolyCollection

    lo, hi = frame.lo, frame.hi

    def in_view(segments: np.ndarray) -> np.ndarray:
        q = frame.xy(segments)
        return q[np.all((q >= lo) & (q <= hi), axis=-1).any(axis=-1)]

    lanes, edges = in_view(s.road_map.segments(LANE_TYPES)), in_view(s.road_map.segments(ROAD_EDGE_TYPES))
    ax.add_collection(LineCollection(lanes, colors="#dddddd", linewidths=0.5, zorder=1))
    ax.add_collection(LineCollection(edges, colors="#555555", linewidths=0.8, zorder=2))
    others = np.flatnonzero(s.valid[:, now] & (np.arange(s.n_agents) != sdc) & (np.arange(s.n_agents) != opp))
    corners = frame.xy(box_corners(make_boxes(s.x[others, now], s.y[others, now], s.yaw[others, now],
                                              s.length[others], s.width[others])))  # fmt: skip
    visible = np.all((corners >= lo) & (corners <= hi), axis=-1).any(axis=-1)
    vru = np.isin(s.agent_type[others], (int(AgentType.PEDESTRIAN), int(AgentType.CYCLIST)))
    colors = np.where(vru, VRU_COLOR, VEHICLE_COLOR)
    ax.add_collection(PolyCollection(corners[visible], facecolors=colors[visible], edgecolors="none", alpha=0.55,
                                     zorder=3))  # fmt: skip
    fut = slice(now + 1, None)
    for agent, color in ((sdc, EGO_COLOR), (opp, ADV_COLOR)):
        logged = np.stack([s.x[agent, fut], s.y[agent, fut]], axis=1)[s.valid[agent, fut]]
        ax.plot(*frame.xy(logged).T, "--", color=color, lw=0.8, alpha=0.6, zorder=4)
    if plan_xy is not None:
        _timed_path(ax, frame, plan_xy, now + 1, ADV_COLOR, lw=1.6, zorder=5)
    if ego is not None:
        _timed_path(ax, frame, ego[:, :2], 0, EGO_COLOR, lw=1.6, zorder=6)
    _box(ax, frame, s.x[opp, now], s.y[opp, now], s.yaw[opp, now], s.length[opp], s.width[opp], color=ADV_COLOR,
         zorder=7)  # fmt: skip
    _box(ax, frame, s.x[sdc, now], s.y[sdc, now], s.yaw[sdc, now], s.length[sdc], s.width[sdc], color=EGO_COLOR,
         zorder=7)  # fmt: skip
    _crash_boxes(ax, frame, s, ego, plan_xy, row)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return frame


def _crash_boxes(ax, frame: PanelFrame, s: Scenario, ego, plan_xy, row: Mapping | None) -> None:
    """Outlines at the first crash: the ego, the opponent, and (magenta) any other agent the ego hit."""
    crash = int(row["first_crash_frame"]) if row is not None else -1
    if ego is None or not 0 <= crash < len(ego):
        return
    sdc, opp, now = s.sdc, s.adversary, CURRENT_INDEX
    ex, ey, eyaw = ego[crash]
    _box(ax, frame, ex, ey, eyaw, s.length[sdc], s.width[sdc], fill=False, ec=EGO_COLOR, lw=1.5, zorder=8)
    if plan_xy is not None and crash > now:
        k = min(crash - now - 1, len(plan_xy) - 1)
        d = plan_xy[min(k + 1, len(plan_xy) - 1)] - plan_xy[max(k - 1, 0)]
        yaw = float(np.arctan2(d[1], d[0]))
        _box(ax, frame, *plan_xy[k], yaw, s.length[opp], s.width[opp], fill=False, ec=ADV_COLOR, lw=1.5, zorder=8)
    for a in crash_partners(s, row):
        if a != opp and s.valid[a, crash]:
            _box(ax, frame, s.x[a, crash], s.y[a, crash], s.yaw[a, crash], s.length[a], s.width[a], fill=False,
                 ec=PARTNER_COLOR, lw=1.8, zorder=8)  # fmt: skip


def crash_partners(scenario: Scenario, row: Mapping | None) -> list[int]:
    """Scenario indices of the agents the ego hit (`crashed_with` holds track ids, ';'-joined in CSV rows)."""
    if row is None:
        return []
    names = row.get("crashed_with", "")
    names = names.split(";") if isinstance(names, str) else list(names)
    index = {str(t): i for i, t in enumerate(scenario.track_id)}
    return [index[n] for n in names if n in index]


def verdict(scenario: Scenario, row: Mapping | None) -> str:
    """What the panel's episode ended in, naming what the ego hit: "crash at 4.0 s with the opponent (vehicle
    9802)", "crash at 5.2 s with pedestrian 17 (not the opponent)", "no crash", "not run"."""
    if row is None:
        return "not run"
    partners = crash_partners(scenario, row)
    if not row["attack_success"] or not partners:
        return "no crash" if not row["attack_success"] else f"crash at {int(row['first_crash_frame']) * DT:.1f} s"
    a = partners[0]
    who = f"{AgentType(int(scenario.agent_type[a])).name.lower()} {scenario.track_id[a]}"
    who = f"the opponent ({who})" if a == scenario.adversary else f"{who} (not the opponent)"
    return f"crash at {int(row['first_crash_frame']) * DT:.1f} s with {who}"


def _travel(s: Scenario) -> np.ndarray:
    """The logged ego's displacement from its first to its last valid frame."""
    xy = np.stack([s.x[s.sdc][s.valid[s.sdc]], s.y[s.sdc][s.valid[s.sdc]]], axis=1).astype(np.float64)
    return xy[-1] - xy[0]


def _view_points(s: Scenario, egos: Sequence[np.ndarray | None], plans: Sequence[np.ndarray | None]) -> np.ndarray:
    pts = [np.stack([s.x[s.sdc][s.valid[s.sdc]], s.y[s.sdc][s.valid[s.sdc]]], axis=1)]
    pts += [e[:, :2] for e in egos if e is not None] + [p for p in plans if p is not None]
    return np.concatenate(pts)


def _legend_handles() -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(color=EGO_COLOR, label="ego at frame 10 (filled)"),
        Patch(color=ADV_COLOR, label="opponent at frame 10 (filled)"),
        Patch(fill=False, ec="black", label="at the first crash (outlined)"),
        Patch(fill=False, ec=PARTNER_COLOR, lw=1.8, label="other agent hit"),
        Patch(color=VEHICLE_COLOR, alpha=0.55, label="other vehicles at frame 10"),
        Patch(color=VRU_COLOR, alpha=0.55, label="pedestrians, cyclists"),
        Line2D([], [], color="black", lw=1.6, marker="o", ms=2.2, label="driven / planned path, dot per second"),
        Line2D([], [], color="black", lw=0.8, ls="--", label="logged path"),
    ]
    return handles


def plot_scenes(
    bank: Bank,
    scenario_ids: Sequence[str],
    methods: Sequence[str],
    agents: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    trajectories: Path,
    out: Path,
) -> list[Path]:
    """One PNG per scene (rows: agents, columns: methods) from the saved final-episode trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from catbench.bench.generation.records import safe_name

    judged = {(r["scenario_id"], r["agent"], r["method"]): r for r in rows if r["final"]}
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for sid in scenario_ids:
        scenario = bank.load(sid)
        cells = {}
        for agent in agents:
            for method in methods:
                path = trajectories / f"{safe_name(sid)}.{agent}.{method}.npz"
                ego = plan = None
                if path.exists():
                    with np.load(path, allow_pickle=False) as data:
                        ego, plan = data["ego"], data["plan_xy"][data["plan_valid"]]
                cells[agent, method] = (ego, plan, judged.get((sid, agent, method)))
        # One frame for every panel of the scene, so that the panels compare at a glance.
        points = _view_points(scenario, [c[0] for c in cells.values()], [c[1] for c in cells.values()])
        frame = panel_frame(points, _travel(scenario))
        w = 3.0 * math.sqrt(frame.aspect)
        ncol = int(np.clip(w * len(methods) // LEGEND_COLUMN_IN, 1, 4))
        handles = _legend_handles()
        legend_in = LEGEND_ROW_IN * math.ceil(len(handles) / ncol) + 0.15
        height = w / frame.aspect * len(agents) + 0.6 + legend_in
        fig, axes = plt.subplots(len(agents), len(methods), figsize=(max(w * len(methods), ncol * LEGEND_COLUMN_IN),
                                 height), squeeze=False)  # fmt: skip
        for i, agent in enumerate(agents):
            for j, method in enumerate(methods):
                ego, plan, row = cells[agent, method]
                draw_panel(axes[i, j], scenario, ego, plan, row, frame)
                axes[i, j].set_title(f"{method} · {agent}\n{verdict(scenario, row)}", fontsize=7)
        fig.suptitle(f"{sid}  (ego red, opponent orange; solid: played, dashed: logged)", fontsize=9)
        fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
        fig.tight_layout(rect=(0, legend_in / height, 1, 1))
        path = out / f"{safe_name(sid)}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


REALISM_PLOT = "realism.png"


def plot_realism(summary: Mapping[str, Any], path: Path) -> Path | None:
    """Attack success against the share of realistic plans (per-plan realism, `catbench.bench.realism.model`), one
    point per (generator, agent) with the success's Wilson 95 % interval as a vertical bar: where a generator sits
    between "crashes the driver" and "looks like driving"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [(m.get("label") or k, a, m["realism"]["agents"][a].get("realistic_share"), s["attack_success_rate"],
               s["attack_success_ci95"]) for k, m in summary["methods"].items() if m.get("realism")
              for a, s in m["agents"].items()]  # fmt: skip
    points = [p for p in points if p[2] is not None and p[3] is not None]
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = {a: mk for a, mk in zip(sorted({p[1] for p in points}), "osD^v<>", strict=False)}
    colors = {lbl: f"C{i}" for i, lbl in enumerate(dict.fromkeys(p[0] for p in points))}
    for label, agent, score, success, ci in points:
        low, high = (success, success) if not ci or ci[0] is None else ci
        ax.errorbar(score, success, yerr=[[success - low], [high - success]], fmt=markers[agent],
                    color=colors[label], capsize=3)  # fmt: skip
    for label, color in colors.items():
        ax.plot([], [], "s", color=color, label=label)
    for agent, mk in markers.items():
        ax.plot([], [], mk, color="grey", label=agent)
    ax.set_xlabel("realistic plans (judged one by one against held-out train logs)")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylabel("attack success")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
