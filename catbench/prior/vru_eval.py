"""`prior eval --prior vru`: the VRU prior per type against constant velocity and the vehicle prior on VRUs.

Evaluated agents: each split scene's pedestrians and cyclists that `is_vru_target` accepts (valid at frames 10 and
90, >= 40 valid future frames); displacement errors are taken over the valid future frames (ADE) and at frame 90
(FDE). Per type and predictor: minADE / minFDE over the top 6 and the top M (32) modes, miss rate (minFDE@6 > 2 m),
and `coverage_m`, the fraction of agents whose logged endpoint lies within 2 m of one of the M modes' endpoints.
`attack_coverage` counts, among the evaluated VRUs that come within `REACH` m of the logged ego, those for which one
of the M candidates overlaps the logged ego box at the same frame (the event CAT-VRU's collision term scores).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from tqdm import tqdm

from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.geometry import boxes_overlap, make_boxes
from catbench.prior.metrics import MISS_THRESHOLD, displacement
from catbench.prior.predictor import Request
from catbench.prior.reference import constant_velocity
from catbench.prior.vru import TYPE_NAMES, is_vru_target, type_name
from catbench.scenario.bank import Bank
from catbench.scenario.types import Scenario

FUTURE = slice(CURRENT_INDEX + 1, N_FRAMES)
REACH = 20.0
"""Metres from the logged ego within which a VRU counts for attack coverage (the issue's 'within 20 m')."""

Predict = Callable[[list[tuple[Scenario, int]]], list[np.ndarray]]


def agent_errors(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, modes: int) -> dict[str, float]:
    """min_ade_6, min_fde_6, min_ade_m, min_fde_m, miss_rate_6, coverage_m of modes [K, 80, >=2] (most probable
    first) against the logged future gt [80, 2] with `valid` [80] frames (frame 90 valid)."""
    err = displacement(pred, gt)
    ade = err[:, valid].mean(axis=1)
    fde = err[:, -1]
    return {
        "min_ade_6": float(ade[:6].min()), "min_fde_6": float(fde[:6].min()),
        f"min_ade_{modes}": float(ade[:modes].min()), f"min_fde_{modes}": float(fde[:modes].min()),
        "miss_rate_6": float(fde[:6].min() > MISS_THRESHOLD),
        f"coverage_{modes}": float(fde[:modes].min() <= MISS_THRESHOLD),
    }  # fmt: skip


def near_ego(scenario: Scenario, agent: int, reach: float = REACH) -> bool:
    """The VRU's logged future comes within `reach` m of the logged ego at the same frame."""
    ok = scenario.valid[agent, FUTURE] & scenario.valid[scenario.sdc, FUTURE]
    d = np.hypot(scenario.x[agent, FUTURE] - scenario.x[scenario.sdc, FUTURE],
                 scenario.y[agent, FUTURE] - scenario.y[scenario.sdc, FUTURE])  # fmt: skip
    return bool((d[ok] <= reach).any())


def hits_logged_ego(candidates: np.ndarray, scenario: Scenario, agent: int) -> bool:
    """One of the candidates [M, 80, 3] overlaps the logged ego box at the same frame."""
    ego = scenario.sdc
    ok = scenario.valid[ego, FUTURE]
    ego_box = make_boxes(scenario.x[ego, FUTURE], scenario.y[ego, FUTURE], scenario.yaw[ego, FUTURE],
                         scenario.length[ego], scenario.width[ego])  # fmt: skip
    cand = make_boxes(candidates[..., 0], candidates[..., 1], candidates[..., 2],
                      scenario.length[agent], scenario.width[agent])  # fmt: skip
    return bool((boxes_overlap(cand, ego_box[None]) & ok[None]).any())


def _mean(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]} if rows else {}


def evaluate_vru(bank: Bank, split: str, predictors: dict[str, Predict], modes: int = 32, limit: int | None = None,
                 progress: bool = True, ids: list[str] | None = None) -> dict[str, object]:  # fmt: skip
    """Per type ('pedestrian', 'cyclist'): {"n", each predictor's figures, "attack_coverage", "n_near_ego"}; the
    first predictor is the one under test, whose figures also sit at the type's top level, and constant velocity's
    minFDE@6 is `cv_min_fde_6`."""
    ids = (bank.ids(split) if ids is None else list(ids))[:limit]
    rows: dict[str, dict[str, list[dict[str, float]]]] = {t: {n: [] for n in predictors} for t in TYPE_NAMES.values()}
    attack: dict[str, list[bool]] = {t: [] for t in TYPE_NAMES.values()}
    main = next(iter(predictors))
    for sid in tqdm(ids, desc="vru prior eval", unit="scene", disable=not progress):
        scenario = bank.load(sid)
        agents = [a for a in range(scenario.n_agents) if a != scenario.sdc and is_vru_target(scenario, a)]
        if not agents:
            continue
        preds = {n: fn([(scenario, a) for a in agents]) for n, fn in predictors.items()}
        for i, a in enumerate(agents):
            t = type_name(scenario.agent_type[a])
            valid = scenario.valid[a, FUTURE]
            gt = np.stack([scenario.x[a, FUTURE], scenario.y[a, FUTURE]], -1).astype(np.float64)
            for n in predictors:
                rows[t][n].append(agent_errors(preds[n][i], gt, valid, modes))
            if near_ego(scenario, a):
                attack[t].append(hits_logged_ego(preds[main][i], scenario, a))
    record: dict[str, object] = {"split": split, "n_scenes": len(ids), "bank_sha256": bank.sha256, "modes": modes}
    for t in TYPE_NAMES.values():
        per = {n: _mean(rows[t][n]) for n in predictors}
        entry: dict[str, object] = {"n": len(rows[t][main]), **per.get(main, {})}
        entry.update({n: per[n] for n in predictors})
        cv = per.get("constant_velocity", {})
        entry["cv_min_fde_6"] = cv.get("min_fde_6", float("nan"))
        entry["cv_min_ade_6"] = cv.get("min_ade_6", float("nan"))
        entry["n_near_ego"] = len(attack[t])
        entry["attack_coverage"] = float(np.mean(attack[t])) if attack[t] else float("nan")
        record[t] = entry
    return record


def prior_predictor(prior, modes: int = 32) -> Predict:
    """A predictor from any prior with `forecast_batch` (the VRU prior, or the vehicle prior applied to VRUs)."""
    return lambda pairs: [f.trajectories for f in prior.forecast_batch([Request(s, a) for s, a in pairs], modes)]


def cv_predictor(pairs: list[tuple[Scenario, int]]) -> list[np.ndarray]:
    """Constant velocity (one mode) for each (scene, agent)."""
    return [constant_velocity(s, a)[0] for s, a in pairs]
