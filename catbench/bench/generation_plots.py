"""Bird's-eye PNGs of the generation benchmark: per scene, one panel per (agent, method) of its judged episode.

Road edges dark grey, lane centres light grey, other agents' boxes at frame 10 grey; the ego red (its driven path
solid, its logged path dashed, its box at the first crash), the opponent blue (the plan solid, its logged future
dashed, its box at the ego's first crash). The `raw` column is the logged scene.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from catbench.constants import CURRENT_INDEX
from catbench.scenario.bank import Bank
from catbench.scenario.types import LANE_TYPES, ROAD_EDGE_TYPES, Scenario
from catbench.sim.geometry import box_corners, make_boxes

EGO_COLOR = "#d62728"
ADV_COLOR = "#1f77b4"
MARGIN = 15.0
"""Metres of map shown around the ego's and opponent's paths."""


def _box(ax, x: float, y: float, yaw: float, length: float, width: float, **style) -> None:
    corners = box_corners(make_boxes(np.array([x]), np.array([y]), np.array([yaw]), length, width)[0])
    ax.fill(corners[:, 0], corners[:, 1], **style)


def draw_panel(ax, scenario: Scenario, ego: np.ndarray | None, plan_xy: np.ndarray | None, row: Mapping | None):
    """One panel: the map, frame-10 traffic, the ego's and the opponent's paths (see the module docstring)."""
    s, sdc, opp, now = scenario, scenario.sdc, scenario.adversary, CURRENT_INDEX
    pts = [np.stack([s.x[sdc][s.valid[sdc]], s.y[sdc][s.valid[sdc]]], axis=1)]
    if ego is not None:
        pts.append(ego[:, :2])
    if plan_xy is not None:
        pts.append(plan_xy)
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0) - MARGIN, allp.max(axis=0) + MARGIN
    from matplotlib.collections import LineCollection, PolyCollection

    def in_view(segments: np.ndarray) -> np.ndarray:
        inside = np.all((segments >= lo) & (segments <= hi), axis=-1).any(axis=-1)
        return segments[inside]

    lanes, edges = in_view(s.road_map.segments(LANE_TYPES)), in_view(s.road_map.segments(ROAD_EDGE_TYPES))
    ax.add_collection(LineCollection(lanes, colors="#dddddd", linewidths=0.5, zorder=1))
    ax.add_collection(LineCollection(edges, colors="#555555", linewidths=0.8, zorder=2))
    others = np.flatnonzero(s.valid[:, now] & (np.arange(s.n_agents) != sdc) & (np.arange(s.n_agents) != opp))
    corners = box_corners(make_boxes(s.x[others, now], s.y[others, now], s.yaw[others, now], s.length[others],
                                     s.width[others]))  # fmt: skip
    visible = np.all((corners >= lo) & (corners <= hi), axis=-1).any(axis=-1)
    ax.add_collection(PolyCollection(corners[visible], facecolors="#bbbbbb", edgecolors="none", zorder=3))
    fut = slice(now + 1, None)
    ax.plot(s.x[sdc, fut][s.valid[sdc, fut]], s.y[sdc, fut][s.valid[sdc, fut]], "--", color=EGO_COLOR, lw=0.8,
            alpha=0.6, zorder=4)  # fmt: skip
    ax.plot(s.x[opp, fut][s.valid[opp, fut]], s.y[opp, fut][s.valid[opp, fut]], "--", color=ADV_COLOR, lw=0.8,
            alpha=0.6, zorder=4)  # fmt: skip
    if plan_xy is not None:
        ax.plot(plan_xy[:, 0], plan_xy[:, 1], color=ADV_COLOR, lw=1.6, zorder=5)
    if ego is not None:
        ax.plot(ego[:, 0], ego[:, 1], color=EGO_COLOR, lw=1.6, zorder=6)
    _box(ax, s.x[opp, now], s.y[opp, now], s.yaw[opp, now], s.length[opp], s.width[opp], color=ADV_COLOR, zorder=7)
    _box(ax, s.x[sdc, now], s.y[sdc, now], s.yaw[sdc, now], s.length[sdc], s.width[sdc], color=EGO_COLOR, zorder=7)
    crash = int(row["first_crash_frame"]) if row is not None else -1
    if ego is not None and 0 <= crash < len(ego):
        ex, ey, eyaw = ego[crash]
        _box(ax, ex, ey, eyaw, s.length[sdc], s.width[sdc], fill=False, ec=EGO_COLOR, lw=1.5, zorder=8)
        if plan_xy is not None and crash > now:
            k = crash - now - 1
            d = plan_xy[min(k + 1, len(plan_xy) - 1)] - plan_xy[max(k - 1, 0)]
            yaw = float(np.arctan2(d[1], d[0]))
            _box(ax, *plan_xy[k], yaw, s.length[opp], s.width[opp], fill=False, ec=ADV_COLOR, lw=1.5, zorder=8)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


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

    from catbench.bench.generation import _safe

    judged = {(r["scenario_id"], r["agent"], r["method"]): r for r in rows if r["final"]}
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for sid in scenario_ids:
        scenario = bank.load(sid)
        fig, axes = plt.subplots(
            len(agents), len(methods), figsize=(3.2 * len(methods), 3.2 * len(agents)), squeeze=False
        )
        for i, agent in enumerate(agents):
            for j, method in enumerate(methods):
                ax = axes[i, j]
                path = trajectories / f"{_safe(sid)}.{agent}.{method}.npz"
                row = judged.get((sid, agent, method))
                ego = plan = None
                if path.exists():
                    with np.load(path, allow_pickle=False) as data:
                        ego, plan = data["ego"], data["plan_xy"][data["plan_valid"]]
                draw_panel(ax, scenario, ego, plan, row)
                if row is None:
                    verdict = "not run"
                elif row["attack_success"]:
                    verdict = f"crash f{row['first_crash_frame']}" + (" (adv.)" if row["adversary_crash"] else "")
                else:
                    verdict = "no crash"
                ax.set_title(f"{method} · {agent}: {verdict}", fontsize=8)
        fig.suptitle(f"{sid}  (ego red, opponent blue; dashed: logged)", fontsize=9)
        fig.tight_layout()
        path = out / f"{_safe(sid)}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
