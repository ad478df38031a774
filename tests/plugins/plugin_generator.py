"""A newcomer's generator in one file: the opponent brakes to a stop over its logged path (one registration)."""

from __future__ import annotations

import numpy as np

from catbench.adversary import AdversarialPlan, register_generator
from catbench.adversary.plan import plan_from_positions
from catbench.constants import CURRENT_INDEX, N_FUTURE


class BrakingGenerator:
    """The opponent keeps its frame-10 heading and slows uniformly to a stop within 4 s."""

    def __init__(self, prior: object | None = None, name: str = "plugin_brake"):
        self.name = name

    def generate(self, scenario, ego_buffer, rng: np.random.Generator) -> AdversarialPlan:
        a, now = scenario.adversary, CURRENT_INDEX
        start = np.array([scenario.x[a, now], scenario.y[a, now]], np.float64)
        velocity = np.array([scenario.vx[a, now], scenario.vy[a, now]], np.float64)
        t = np.minimum(np.arange(1, N_FUTURE + 1) * scenario.dt, 4.0)
        travelled = t - t**2 / 8.0  # speed falls linearly from v to 0 at t = 4 s
        return plan_from_positions(scenario, a, start + np.outer(travelled, velocity), method=self.name)


register_generator("plugin_brake", BrakingGenerator, label="Braking opponent (plug-in)")
