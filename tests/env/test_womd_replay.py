"""The logged SDC replayed through a few WOMD test scenes: no crash, no off-road, arrival (the full 98-scene check
is `python -m catbench rollout --agent replay`)."""

import numpy as np
import pytest

from catbench.env import CATDriveEnv

CROSSED_EDGE_SCENE = "42e1602896800680"
"""A test scene whose logged SDC drives through a ROAD_EDGE_BOUNDARY drawn across its lane."""


@pytest.mark.womd
def test_replay_on_womd_test_scenes(womd_bank):
    ids = womd_bank.ids("test")
    chosen = ids[:4] + ([CROSSED_EDGE_SCENE] if CROSSED_EDGE_SCENE in ids else [])
    env = CATDriveEnv(womd_bank, split="test", ego_control="replay")
    for scenario_id in chosen:
        env.reset(options={"scenario_id": scenario_id})
        stats = env.sim.scene.stats
        assert stats["edge_segments_reachable"] <= stats["edge_segments_near_simplified"]
        assert stats["edge_segments_near_simplified"] < stats["edge_segments_near_raw"] < stats["edge_segments"]
        assert stats["curbs"] <= 2 * stats["edge_segments_reachable"]
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
            done = terminated or truncated
        assert not (info["crash_vehicle"] or info["crash_vru"] or info["out_of_road"]), (scenario_id, info)
        assert info["is_success"] and info["route_completion"] >= 0.95
    if CROSSED_EDGE_SCENE in ids:
        env.reset(options={"scenario_id": CROSSED_EDGE_SCENE})
        assert env.sim.scene.stats["curb_pieces_dropped"] > 0
