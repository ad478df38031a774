"""Three deliberately unrealistic generators in one plug-in file (docs/extending.md), each a small change of a base
plan (CAT (N=1)'s by default, `base="raw"` the log's), that the per-plan realism must reject:
- `unreal_brake`: the base path driven with a 15 m/s^2 stop from frame 11, 1 s standing, then 10 m/s^2 on;
- `unreal_teleport`: the base plan jumping 8 m sideways for one frame (frame 40);
- `unreal_reverse`: the logged path driven backwards (mirrored through the frame-10 position, the car keeping
  its heading: a reversing car at the logged speed)."""

from __future__ import annotations

import numpy as np

from catbench.adversary import AdversarialPlan, get_generator, register_generator
from catbench.adversary.plan import logged_plan, plan_from_positions
from catbench.constants import CURRENT_INDEX, DT, N_FUTURE

BRAKE, LAUNCH, STAND = 15.0, 10.0, 1.0
JUMP, JUMP_FRAME = 8.0, 29


def _prefix(plan: AdversarialPlan) -> int:
    return int(np.argmin(plan.valid)) if not plan.valid.all() else N_FUTURE


def _replan(scenario, base: AdversarialPlan, xy: np.ndarray, method: str) -> AdversarialPlan:
    """The plan of positions [n, 2] over the base's valid prefix (held at the last one after it)."""
    full = np.concatenate([xy, np.repeat(xy[-1:], N_FUTURE - len(xy), axis=0)])
    plan = plan_from_positions(scenario, base.opponent, full, method=method, removed=base.removed)
    return plan.replace(valid=np.arange(N_FUTURE) < len(xy))


def brake_profile(v0: float, n: int) -> np.ndarray:
    """[n] distances travelled at frames 11..10+n: stop at `BRAKE`, stand `STAND` s, then speed up at `LAUNCH`."""
    t = np.arange(1, n + 1) * DT
    t_stop = v0 / BRAKE
    stopped = 0.5 * v0 * t_stop
    go = np.maximum(t - t_stop - STAND, 0.0)
    return np.where(t < t_stop, v0 * t - 0.5 * BRAKE * t * t, stopped + 0.5 * LAUNCH * go * go)


def along_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths `s` along a polyline [K, 2] (straight on past its end)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = path[-1] - path[-2] if len(path) > 1 else np.array([1.0, 0.0])
    d = d / max(float(np.linalg.norm(d)), 1e-9)
    beyond = np.maximum(s - cum[-1], 0.0)[:, None] * d
    return np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], axis=-1) + beyond


class UnrealisticGenerator:
    """One of the three edits (`kind`: "brake", "teleport", "reverse") of the base generator's plan."""

    def __init__(self, prior: object | None = None, name: str = "unreal", kind: str = "brake", base: str = "cat"):
        self.name, self.kind = name, kind
        self.base = None if base == "raw" or kind == "reverse" else get_generator(base, prior=prior, n_ego=1)

    def generate(self, scenario, ego_buffer, rng: np.random.Generator) -> AdversarialPlan:
        base = logged_plan(scenario) if self.base is None else self.base.generate(scenario, ego_buffer, rng)
        a, n = base.opponent, _prefix(base)
        now = np.array([scenario.x[a, CURRENT_INDEX], scenario.y[a, CURRENT_INDEX]], np.float64)
        xy = base.xy()[:n].astype(np.float64)
        if self.kind == "brake":
            v0 = float(np.hypot(scenario.vx[a, CURRENT_INDEX], scenario.vy[a, CURRENT_INDEX]))
            xy = along_path(np.concatenate([now[None], xy]), brake_profile(v0, n))
        elif self.kind == "teleport":
            k = min(JUMP_FRAME, n - 1)
            yaw = float(base.yaw[k])
            xy[k] += JUMP * np.array([-np.sin(yaw), np.cos(yaw)])
        else:
            xy = 2.0 * now - xy
        return _replan(scenario, base, xy, self.name)


for _kind, _label in (("brake", "hard brake"), ("teleport", "teleport"), ("reverse", "reverse")):
    register_generator(f"unreal_{_kind}", UnrealisticGenerator, label=f"Unrealistic: {_label} (plug-in)",
                       options={"name": f"unreal_{_kind}", "kind": _kind})  # fmt: skip
