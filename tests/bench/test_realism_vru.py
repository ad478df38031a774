"""Realism of VRU plans: judged against the train split's logged tracks of the plan's type (docs/vru.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catbench.bench.generation.summary import judge_plan
from catbench.bench.realism import (
    FEATURES,
    FeatureSample,
    plans_sample,
    realism_figures,
    reference_type,
    typed_figures,
)
from catbench.bench.realism.model import fit_model
from catbench.bench.realism.reference import reference_agents
from catbench.bench.realism.score import FLAGS
from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.scenario.types import AgentType
from catbench.testing import constant_track, handmade_scenario

GATE = {"jump": 1.0, "lateral": 0.1, "reverse": 0.0, "accel": 1.0, "yaw_rate": 0.1, "offroad": -1.0,
        "spawn_overlap": False, "wrong_way": False}  # fmt: skip


def test_reference_types_and_tracks_of_a_hand_built_scene():
    """Ego, opponent car, a walking pedestrian, a cyclist, and a pedestrian that appears after frame 10."""
    tracks = [constant_track(0, 0, 0, 10), constant_track(0, 4, 0, 10), constant_track(10, 10, -1.5, 1.2),
              constant_track(-20, 8, 0, 5), constant_track(5, 12, -1.5, 1.0)]  # fmt: skip
    late = np.arange(N_FRAMES) > CURRENT_INDEX
    valid = [np.ones(N_FRAMES, bool)] * 4 + [late]
    types = [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST, AgentType.PEDESTRIAN]
    scene = handmade_scenario(tracks, valid=valid, types=types, sizes=[(4.5, 2.0)] * 2 + [(0.6, 0.6), (1.8, 0.6),
                                                                                          (0.6, 0.6)])  # fmt: skip
    assert [reference_type(scene, a) for a in range(5)] == ["vehicle", "vehicle", "pedestrian", "cyclist",
                                                            "pedestrian"]  # fmt: skip
    assert reference_agents(scene) == [1]
    assert reference_agents(scene, "pedestrian") == [2]  # the late one is not valid at frame 10
    assert reference_agents(scene, "cyclist") == [3]
    with pytest.raises(ValueError, match="unknown type"):
        reference_agents(scene, "truck")


def test_a_boolean_the_logs_raise_is_not_a_gate_failure():
    """Pedestrians overlap in groups: where the train tracks raise `spawn_overlap` on more than 0.5 % of them, it
    does not fail a plan; a flag they never raise still does."""
    values = np.zeros((len(FEATURES), 20))
    values[0] = 1.2
    tracks = [(values, {**GATE, "spawn_overlap": i < 2}) for i in range(20)]  # 10 % of the tracks
    model = fit_model(tracks)
    assert model.booleans == ("wrong_way",)
    assert model.judge(values, {**GATE, "spawn_overlap": True}).realistic
    assert model.judge(values, {**GATE, "wrong_way": True}).gate_failures == ("wrong_way",)
    assert fit_model([(values, GATE)] * 20).booleans == ("spawn_overlap", "wrong_way")


class _Model:
    """A stand-in realism model whose verdict names it."""

    def __init__(self, realistic: bool):
        self.realistic = realistic

    def judge_stored(self, stored):
        from catbench.bench.realism import Verdict

        return Verdict(self.realistic, 0.5, ())


def test_each_plan_is_judged_by_the_model_of_its_type():
    records = [{"realism": {"gate": GATE, "type": t}, "rows": [{"final": True}]}
               for t in ("vehicle", "pedestrian", "cyclist")]  # fmt: skip
    records.append({"realism": {"gate": GATE}, "rows": [{"final": True}]})  # before plans carried a type: vehicle
    records = [judge_plan(r, {"vehicle": _Model(True), "pedestrian": _Model(False)}) for r in records]
    assert [r["rows"][0]["realistic"] for r in records] == [True, False, None, True]


def _sample(speed: float, n: int) -> FeatureSample:
    values = {name: np.full(n, speed if name == "speed" else 0.0) for name in FEATURES}
    return FeatureSample(values, {f: np.zeros(1, bool) for f in FLAGS}).validate()


def _rows_stored(kind: str, speed: float, n: int):
    values = [[speed] * 10 if name == "speed" else [0.0] * 10 for name in FEATURES]
    row = {"adv_other_crash": False, "adv_other_crash_played": False, "offroad": False, "offroad_played": False,
           "wrong_way": False, "red_light": 0, "realistic": True}  # fmt: skip
    return [row] * n, [{"values": values, "n_played": 10, "gate": GATE, "type": kind}] * n


def test_typed_figures_one_type_and_a_plan_weighted_mix():
    """Plans walking at 1.5 m/s against pedestrians logged at 1 m/s: W1 0.5; cyclists at 5 m/s against 3 m/s: W1 2.
    One type gives that type's figures; three pedestrian plans and one cyclist plan give W1 (3 x 0.5 + 2) / 4."""
    refs = {"vehicle": _sample(10.0, 50), "pedestrian": _sample(1.0, 50), "cyclist": _sample(3.0, 50)}
    ped_rows, ped_stored = _rows_stored("pedestrian", 1.5, 3)
    cyc_rows, cyc_stored = _rows_stored("cyclist", 5.0, 1)
    alone = typed_figures(ped_rows, ped_stored, refs)
    assert alone["w1"]["speed"] == pytest.approx(0.5) and "by_type" not in alone
    mixed = typed_figures(ped_rows + cyc_rows, ped_stored + cyc_stored, refs)
    assert mixed["w1"]["speed"] == pytest.approx((3 * 0.5 + 2.0) / 4)
    assert mixed["by_type"]["cyclist"]["n_plans"] == 1 and mixed["by_type"]["pedestrian"]["w1"]["speed"] == 0.5
    ped_score = realism_figures(plans_sample(ped_rows, ped_stored), refs["pedestrian"])["score"]
    assert mixed["by_type"]["pedestrian"]["score"] == pytest.approx(ped_score)
    assert math.isfinite(mixed["score"])
