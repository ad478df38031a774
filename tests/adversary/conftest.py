"""Hand-built scenes (maps from `catbench.testing`) and a deterministic stand-in for the traffic prior, for the
adversary tests."""

from __future__ import annotations

import numpy as np
import pytest

from catbench import testing
from catbench.constants import DT, N_FRAMES, N_FUTURE
from catbench.scenario.types import AgentType, MapFeatureType, Scenario

T = np.arange(N_FRAMES) * DT
"""Time of each frame (s); frame 10 is t = 1.0 s."""


def make_scene(tracks: list[dict], sdc: int = 0, adversary: int = 1, edges: list[np.ndarray] = ()) -> Scenario:
    """A scenario from per-agent dicts: x, y [91] (required), yaw, length (4), width (2), type, valid."""
    n = len(tracks)

    def arr(key: str, default) -> np.ndarray:
        return np.stack([np.broadcast_to(np.asarray(t.get(key, default), np.float32), N_FRAMES) for t in tracks])

    x, y = arr("x", 0.0), arr("y", 0.0)
    vx, vy = np.gradient(x, DT, axis=1).astype(np.float32), np.gradient(y, DT, axis=1).astype(np.float32)
    yaw = np.stack(
        [
            np.broadcast_to(np.asarray(t["yaw"], np.float32), N_FRAMES)
            if "yaw" in t
            else np.arctan2(vy[i], vx[i]).astype(np.float32)
            for i, t in enumerate(tracks)
        ]
    )
    valid = np.stack([np.broadcast_to(np.asarray(t.get("valid", True), bool), N_FRAMES) for t in tracks])
    road_map = testing.road_map([(MapFeatureType.ROAD_EDGE_BOUNDARY, e) for e in edges])
    return Scenario(
        scenario_id="hand",
        source_scene_id="hand",
        source="synthetic:hand",
        dt=DT,
        current_index=10,
        offset=np.zeros(2),
        x=x,
        y=y,
        yaw=((yaw + np.pi) % (2 * np.pi) - np.pi).astype(np.float32),
        vx=vx,
        vy=vy,
        valid=valid,
        length=arr("length", 4.0)[:, 0].copy(),
        width=arr("width", 2.0)[:, 0].copy(),
        height=np.full(n, 1.5, np.float32),
        agent_type=np.array([t.get("type", AgentType.VEHICLE) for t in tracks], np.int8),
        track_id=np.array([str(i) for i in range(n)]),
        sdc=sdc,
        adversary=adversary,
        adversary_rule="objects_of_interest",
        road_map=road_map,
        traffic_lights=testing.no_lights(),
    ).validate()


class FixedPrior:
    """A prior that answers with given candidates (frames 11..90 positions [M, 80, 2]) and probabilities.

    Conditional requests (M2I) get the ego's logged future as their single mode, or `ego_reaction(candidate)`.
    """

    def __init__(self, future_xy: np.ndarray, probs: np.ndarray, ego_reaction=None):
        self.future_xy = np.asarray(future_xy, np.float64)
        self.probs = np.asarray(probs, np.float64)
        self.ego_reaction = ego_reaction
        self.calls = 0

    def predict(self, scenario: Scenario, agent_index: int, num_modes: int = 32):
        self.calls += 1
        traj = np.concatenate([self.future_xy, np.zeros(self.future_xy.shape[:-1] + (1,))], axis=-1)
        return traj[:num_modes], self.probs[:num_modes]

    def predict_batch(self, requests, num_modes: int = 32):
        out = []
        for r in requests:
            s = r.scenario
            if self.ego_reaction is not None:
                xy = self.ego_reaction(np.asarray(r.influencer_future))
            else:
                xy = np.stack([s.x[s.sdc, 11:], s.y[s.sdc, 11:]], axis=-1)
            out.append((np.concatenate([xy, np.zeros((N_FUTURE, 1))], axis=-1)[None], np.ones(1)))
        return out


@pytest.fixture
def scene():
    return make_scene


@pytest.fixture
def fixed_prior():
    return FixedPrior
