"""`prior eval`: the learned prior against the three reference predictors on a bank split, plus attack coverage.

Evaluated agents: the split's vehicles valid at frame 10 and at every future frame (11..90). Subsets:
- `moving`: agents whose logged frame-10 speed reaches `SLOW_SPEED` or that travel more than `MOVING_TRAVEL` m
  over the 8 s (so a car waiting at a light that then drives counts as moving);
- `opponents`: each scene's adversary (the CAT opponent), where it has a full future.
Per predictor: minADE/minFDE at K = 6 and 32, miss rate (minFDE@6 > 2 m), and the off-road rate: the fraction of
the top-6 predicted endpoints on the outer side of the nearest road edge (`metrics.beyond_edge`); `logs_offroad_rate`
is the same for the logged endpoints.

Conditional prediction: the ego's (SDC's) minFDE@6 given the opponent's logged future (the M2I use), beside the
marginal prediction of the same egos.

Attack coverage: the fraction of scenes where at least one of the opponent's 32 candidates overlaps the logged ego
*at the same frame* (frames 11..90 where the ego is logged; separating-axis test of boxes with the logged sizes and
the candidate's yaw). That is the event CAT's collision term scores against a replay ego. `attack_coverage_path`
relaxes timing (any candidate frame against any ego frame: the paths cross), and the same two figures are given for
the reference predictors.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from tqdm import tqdm

from catbench.constants import CURRENT_INDEX, N_FRAMES, SLOW_SPEED
from catbench.geometry import boxes_overlap, make_boxes
from catbench.prior.metrics import beyond_edge, is_miss, min_ade, min_fde
from catbench.prior.predictor import Request, TrafficPrior
from catbench.prior.reference import REFERENCES
from catbench.scenario.bank import Bank
from catbench.scenario.types import AgentType, Scenario

MOVING_TRAVEL = 2.0
"""Metres over the future above which an agent counts as moving even if it starts at rest."""

METRIC_KEYS = ("minADE6", "minFDE6", "minADE32", "minFDE32", "miss_rate6", "offroad_rate")

FUTURE = slice(CURRENT_INDEX + 1, N_FRAMES)


def eval_agents(scenario: Scenario) -> np.ndarray:
    """Vehicles valid at frame 10 and at every future frame."""
    ok = (scenario.agent_type == AgentType.VEHICLE) & scenario.valid[:, CURRENT_INDEX]
    ok &= scenario.valid[:, FUTURE].all(axis=1)
    return np.flatnonzero(ok)


def is_moving(scenario: Scenario, agent: int) -> bool:
    speed = np.hypot(scenario.vx[agent, CURRENT_INDEX], scenario.vy[agent, CURRENT_INDEX])
    pos = np.stack([scenario.x[agent, FUTURE], scenario.y[agent, FUTURE]], -1)
    start = np.array([scenario.x[agent, CURRENT_INDEX], scenario.y[agent, CURRENT_INDEX]])
    travel = np.linalg.norm(pos - start, axis=1).max()
    return bool(speed >= SLOW_SPEED or travel > MOVING_TRAVEL)


def logged_future(scenario: Scenario, agent: int) -> np.ndarray:
    """[80, 2] logged positions of frames 11..90, NaN where not valid."""
    xy = np.stack([scenario.x[agent, FUTURE], scenario.y[agent, FUTURE]], -1).astype(np.float64)
    return np.where(scenario.valid[agent, FUTURE][:, None], xy, np.nan)


def agent_metrics(pred: np.ndarray, gt: np.ndarray, segments: np.ndarray) -> dict[str, float]:
    return {
        "minADE6": min_ade(pred, gt, 6),
        "minFDE6": min_fde(pred, gt, 6),
        "minADE32": min_ade(pred, gt, 32),
        "minFDE32": min_fde(pred, gt, 32),
        "miss_rate6": float(is_miss(pred, gt, 6)),
        "offroad_rate": float(beyond_edge(pred[:6, -1, :2], segments).mean()),
    }


def covers(candidates: np.ndarray, scenario: Scenario) -> tuple[bool, bool]:
    """(time-aligned, path) overlap of any opponent candidate [M, 80, 3] with the logged ego boxes."""
    ego, opp = scenario.sdc, scenario.adversary
    ok = scenario.valid[ego, FUTURE]
    ego_box = make_boxes(
        scenario.x[ego, FUTURE],
        scenario.y[ego, FUTURE],
        scenario.yaw[ego, FUTURE],
        scenario.length[ego],
        scenario.width[ego],
    )
    cand = make_boxes(
        candidates[..., 0], candidates[..., 1], candidates[..., 2], scenario.length[opp], scenario.width[opp]
    )
    same_time = bool((boxes_overlap(cand, ego_box[None]) & ok[None]).any())
    # Path overlap: every candidate frame against every logged ego frame (subsampled to 0.2 s).
    ego_sub = ego_box[ok][::2]
    path = bool(same_time or boxes_overlap(cand[:, ::2, None], ego_sub[None, None]).any())
    return same_time, path


def _mean(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([r[k] for r in rows])) if rows else float("nan") for k in METRIC_KEYS}


def evaluate(
    bank: Bank,
    split: str,
    prior: TrafficPrior,
    limit: int | None = None,
    progress: bool = True,
    ids: list[str] | None = None,
) -> dict[str, object]:
    """The `prior eval --json` record (see the module docstring); `ids` overrides the split's scene list."""
    predictors: dict[str, Callable[[Scenario, int], tuple[np.ndarray, np.ndarray]]] = dict(REFERENCES)
    names = ["model", *predictors]
    rows: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    moving: list[bool] = []
    opponent: list[bool] = []
    logs_off: list[float] = []
    cond_fde, marg_fde = [], []
    coverage: dict[str, list[tuple[bool, bool]]] = {n: [] for n in names}
    ids = (bank.ids(split) if ids is None else list(ids))[:limit]
    for sid in tqdm(ids, desc="prior eval", unit="scene", disable=not progress):
        scenario = bank.load(sid)
        segments = scenario.road_map.edge_segments()
        agents = eval_agents(scenario)
        ego, opp = scenario.sdc, scenario.adversary
        requests = [Request(scenario, int(a)) for a in agents] + [Request(scenario, opp)]
        ego_full = bool(scenario.valid[ego, FUTURE].all())
        if ego_full:
            requests += [Request(scenario, ego), Request(scenario, ego, opp, logged_future(scenario, opp))]
        forecasts = prior.forecast_batch(requests, 32)
        for i, a in enumerate(agents):
            gt = np.stack([scenario.x[a, FUTURE], scenario.y[a, FUTURE]], -1).astype(np.float64)
            rows["model"].append(agent_metrics(forecasts[i].trajectories, gt, segments))
            for name, fn in predictors.items():
                rows[name].append(agent_metrics(fn(scenario, int(a))[0], gt, segments))
            moving.append(is_moving(scenario, int(a)))
            opponent.append(int(a) == opp)
            logs_off.append(float(beyond_edge(gt[-1:], segments)[0]))
        coverage["model"].append(covers(forecasts[len(agents)].trajectories, scenario))
        for name, fn in predictors.items():
            coverage[name].append(covers(fn(scenario, opp)[0], scenario))
        if ego_full:
            gt = np.stack([scenario.x[ego, FUTURE], scenario.y[ego, FUTURE]], -1).astype(np.float64)
            marg_fde.append(min_fde(forecasts[-2].trajectories, gt, 6))
            cond_fde.append(min_fde(forecasts[-1].trajectories, gt, 6))
    mv, op = np.array(moving, bool), np.array(opponent, bool)

    def subset(mask: np.ndarray) -> dict[str, dict[str, float]]:
        return {n: _mean([r for r, keep in zip(rows[n], mask, strict=True) if keep]) for n in names}

    record: dict[str, object] = {"n_agents": len(mv), "n_scenes": len(ids), "split": split, "bank_sha256": bank.sha256}
    for n in names:
        record[n] = _mean(rows[n])
    record["moving"] = subset(mv) | {"n_agents": int(mv.sum())}
    record["opponents"] = subset(op) | {"n_agents": int(op.sum())}
    record["conditional_ego"] = {"minFDE6": float(np.mean(cond_fde)) if cond_fde else float("nan"), "n": len(cond_fde)}
    record["marginal_ego"] = {"minFDE6": float(np.mean(marg_fde)) if marg_fde else float("nan"), "n": len(marg_fde)}
    record["attack_coverage"] = float(np.mean([c[0] for c in coverage["model"]])) if ids else float("nan")
    record["attack_coverage_path"] = float(np.mean([c[1] for c in coverage["model"]])) if ids else float("nan")
    record["attack_coverage_references"] = {
        n: {
            "same_time": float(np.mean([c[0] for c in coverage[n]])),
            "path": float(np.mean([c[1] for c in coverage[n]])),
        }
        for n in predictors
    }
    record["logs_offroad_rate"] = float(np.mean(logs_off)) if logs_off else float("nan")
    return record
