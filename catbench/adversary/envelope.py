"""The kinematic envelope of pedestrians and cyclists: the feasibility rule of VRU plans.

A VRU's future is measured as a vehicle's is (`catbench.adversary.kinematics.future_kinematics`: the logged context
before frame 10, then the future; peaks over frames 10..90 so the join counts): peak speed, peak |acceleration| along
the heading and peak |yaw rate|. The envelope of a type bounds each peak by one quantile q of it over the train
split's logged tracks of that type, the smallest q >= `ENVELOPE_QUANTILE` at which that share of the tracks passes
all three jointly (`measure_envelopes`, `python -m catbench prior envelope`); a plan is
feasible when its three peaks stay inside its type's envelope. The vehicle `THRESHOLDS` (curvature included) do not
apply: a pedestrian turns on the spot.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from catbench.adversary.kinematics import future_kinematics, logged_context
from catbench.adversary.plausibility import MIN_LOGGED_FRAMES
from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.scenario.types import AgentType, Scenario

ENVELOPE_QUANTILE = 0.99
"""Share of the train split's logged VRU tracks that the envelope passes (all three peaks jointly)."""

VRU_TYPE_NAMES = {int(AgentType.PEDESTRIAN): "pedestrian", int(AgentType.CYCLIST): "cyclist"}


@dataclass(frozen=True)
class Envelope:
    """Largest plausible peaks of one VRU type (a plan at or below all three is feasible).

    Attributes:
      speed: peak speed (m/s).
      accel: peak |acceleration along the heading| (m/s^2).
      yaw_rate: peak |yaw rate| (rad/s).
    """

    speed: float
    accel: float
    yaw_rate: float

    def validate(self) -> Envelope:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"envelope.{name}: must be a positive finite number, got {value}")
        return self


ENVELOPES: dict[str, Envelope] = {
    "pedestrian": Envelope(speed=3.547, accel=4.548, yaw_rate=3.847).validate(),
    "cyclist": Envelope(speed=6.838, accel=1.715, yaw_rate=2.541).validate(),
}
"""Measured on the WOMD train split (bank import-2632fd946fe66843, 399 scenes): `python -m catbench prior envelope
--bank BANK --split train --json` (358 pedestrian tracks: quantile 0.9944, joint pass 99.2 %; 24 cyclist tracks:
quantile 0.99, joint pass 100 %; rounded up; docs/vru.md lists the 50 / 90 / 99 % percentiles)."""


def peaks(scenario: Scenario, agent: int, future_xy: np.ndarray) -> np.ndarray:
    """[..., 3] peak speed, |accel| and |yaw rate| of futures [..., F, 2] of `agent` after its logged context."""
    context_xy, context_yaw = logged_context(scenario, agent)
    kin = future_kinematics(context_xy, context_yaw, future_xy, scenario.dt)
    return np.stack([kin.speed.max(-1), np.abs(kin.accel).max(-1), np.abs(kin.yaw_rate).max(-1)], axis=-1)


def within(values: np.ndarray, envelope: Envelope) -> np.ndarray:
    """[...] bool: peaks [..., 3] inside the envelope."""
    bound = np.array([envelope.speed, envelope.accel, envelope.yaw_rate])
    return np.all(np.asarray(values) <= bound, axis=-1)


def envelope_of(scenario: Scenario, agent: int) -> Envelope:
    """The envelope of the agent's type; a vehicle (or static object) is an error naming it."""
    name = VRU_TYPE_NAMES.get(int(scenario.agent_type[agent]))
    if name is None:
        raise ValueError(f"{scenario.scenario_id}: agent {agent} is not a pedestrian or cyclist")
    return ENVELOPES[name]


def feasible_mask(scenario: Scenario, agent: int, future_xy: np.ndarray) -> np.ndarray:
    """[...] bool: VRU futures [..., F, 2] (frames 11..) inside the agent type's envelope."""
    return within(peaks(scenario, agent, future_xy), envelope_of(scenario, agent))


def logged_peaks(scenario: Scenario, agent: int) -> np.ndarray | None:
    """Peaks [3] of an agent's logged future over its valid prefix (None: not valid at frame 10 or under
    `MIN_LOGGED_FRAMES` valid frames after it)."""
    if not scenario.valid[agent, CURRENT_INDEX]:
        return None
    fut = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    valid = scenario.valid[agent, fut]
    n = int(np.argmin(valid)) if not valid.all() else valid.shape[0]
    if n < MIN_LOGGED_FRAMES:
        return None
    xy = np.stack([scenario.x[agent, fut][:n], scenario.y[agent, fut][:n]], axis=-1)
    return peaks(scenario, agent, xy)


def joint_quantile(values: np.ndarray, target: float) -> tuple[np.ndarray, float]:
    """The bounds [3] and quantile q: the smallest q of a grid from `target` up whose per-peak quantiles `target`
    of the tracks pass jointly (the vehicle thresholds' calibration, `plausibility.calibrate_thresholds`)."""
    for q in np.linspace(target, 1.0, 201):
        bounds = np.quantile(values, q, axis=0, method="higher")
        if np.mean(np.all(values <= bounds[None], axis=1)) >= target:
            return bounds, float(q)
    return values.max(axis=0), 1.0


def measure_envelopes(scenarios: Iterable[Scenario], quantile: float = ENVELOPE_QUANTILE) -> dict[str, object]:
    """Per type: {"n", "envelope" (the quantile of each peak), "percentiles": {"p50", "p90", "p99"} of each}."""
    values: dict[str, list[np.ndarray]] = {n: [] for n in VRU_TYPE_NAMES.values()}
    for scenario in scenarios:
        for a in range(scenario.n_agents):
            name = VRU_TYPE_NAMES.get(int(scenario.agent_type[a]))
            if name is None or a == scenario.sdc:
                continue
            p = logged_peaks(scenario, a)
            if p is not None:
                values[name].append(p)
    out: dict[str, object] = {"quantile": quantile}
    keys = ("speed", "accel", "yaw_rate")
    for name, rows in values.items():
        arr = np.array(rows, np.float64).reshape(-1, 3)
        if len(arr) == 0:
            out[name] = {"n": 0}
            continue
        q, used = joint_quantile(arr, quantile)
        out[name] = {
            "n": len(arr),
            "envelope": dict(zip(keys, (float(v) for v in q), strict=True)),
            "percentiles": {
                f"p{p}": dict(zip(keys, (float(v) for v in np.percentile(arr, p, axis=0)), strict=True))
                for p in (50, 90, 99)
            },  # fmt: skip
            "quantile_used": used,
            "pass_rate": float(within(arr, Envelope(*(float(v) for v in q))).mean()),
        }
    return out
