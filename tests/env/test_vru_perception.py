"""The ego perceives pedestrians: the lidar hits a pedestrian's box, whose MuJoCo body has the logged footprint."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from catbench.env import CATDriveEnv
from catbench.scenario.bank import Bank, write_bank
from catbench.scenario.types import AgentType
from catbench.testing import constant_track, handmade_scenario

EDGES = [np.array([[-50.0, 8.0], [250.0, 8.0]]), np.array([[-50.0, -8.0], [250.0, -8.0]])]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """Ego at rest at the origin facing +x; a 0.5 x 0.7 m pedestrian 20 m ahead; a car parked 40 m to the left."""
    tracks = [constant_track(0.0, 0.0, 0.0, 0.0), constant_track(0.0, 40.0, 0.0, 0.0),
              constant_track(20.0, 0.0, math.pi / 2, 0.0)]  # fmt: skip
    scenario = handmade_scenario(tracks, sizes=[(4.5, 2.0), (4.5, 2.0), (0.5, 0.7)], edges=EDGES,
                                 types=[AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN],
                                 scenario_id="ped_ahead")  # fmt: skip
    out = tmp_path_factory.mktemp("ped") / "bank"
    write_bank([(scenario, "test", "handmade")], out, source="handmade")
    return CATDriveEnv(Bank(out), split="test", ego_control="replay")


def test_the_lidar_sees_a_pedestrian(env):
    obs, _ = env.reset(options={"scenario_id": "ped_ahead"})
    cfg = env.unwrapped.sim.config
    lidar = obs[9 : 9 + cfg.lidar_beams] * cfg.lidar_range
    # Beam 0 (straight ahead) meets the pedestrian's near face: it faces +y, so its 0.7 m width lies along x.
    assert lidar[0] == pytest.approx(20.0 - 0.35, abs=1e-3)
    # The beams either side at 5 deg pass beside it (20 m x tan 5 deg = 1.75 m > 0.25 m half-length).
    assert lidar[1] == pytest.approx(cfg.lidar_range) and lidar[-1] == pytest.approx(cfg.lidar_range)


def test_the_pedestrian_body_has_the_logged_footprint(env):
    env.reset(options={"scenario_id": "ped_ahead"})
    sim = env.unwrapped.sim
    col = sim._col_of[2]
    geom = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, f"agent{col}")
    assert np.allclose(sim.model.geom_size[geom], [0.25, 0.35, 0.75])
