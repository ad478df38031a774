"""The generator track's VRU column group (docs/vru.md): `metrics.vru` recomputed from the episodes' opponent types,
"–" for entries without a pedestrian or cyclist opponent."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from catbench.adversary.envelope import VRU_TYPE_NAMES
from catbench.leaderboard.aggregate import VRU_TYPES, vru_metrics
from catbench.leaderboard.board import VRU_COLUMNS, _vru_cells
from catbench.leaderboard.schema import GeneratorVru


def _episodes(types, hits, agents):
    return pd.DataFrame({"opponent_type": types, "adversary_crash": hits, "agent": agents})


def test_vru_types_are_the_envelopes():
    assert VRU_TYPES == tuple(VRU_TYPE_NAMES.values())


def test_vru_hits_by_hand():
    """Replay: a pedestrian hit, a cyclist missed; IDM: a pedestrian missed, a vehicle opponent hit (not a VRU
    hit). 3 of 4 plans have a VRU opponent."""
    ep = _episodes(["pedestrian", "cyclist", "pedestrian", "vehicle"], [True, False, False, True],
                   ["replay", "replay", "idm", "idm"])  # fmt: skip
    got = vru_metrics(ep, ["replay", "idm"])
    assert got["opponents"] == {"pedestrian": 2, "cyclist": 1} and got["n_plans"] == 4
    assert got["agents"]["replay"]["vru_hit_rate"] == 0.5 and got["agents"]["idm"]["vru_hit_rate"] == 0.0
    lo, hi = got["agents"]["replay"]["vru_hit_ci95"]
    assert lo == pytest.approx(0.0945, abs=1e-4) and hi == pytest.approx(0.9055, abs=1e-4)  # Wilson, 1 of 2
    cells = _vru_cells(type("M", (), {"vru": GeneratorVru.model_validate_json(json.dumps(got))})())
    assert cells == {VRU_COLUMNS[0]: "3 of 4 (1 cyclist, 2 pedestrian)", VRU_COLUMNS[1]: "50 / 0 / – %"}


def test_no_vru_opponent_or_no_type_shows_a_dash():
    assert vru_metrics(_episodes(["vehicle"] * 2, [True, False], ["idm"] * 2), ["idm"]) is None
    assert vru_metrics(pd.DataFrame({"adversary_crash": [True], "agent": ["idm"]}), ["idm"]) is None
    assert _vru_cells(type("M", (), {"vru": None})()) == dict.fromkeys(VRU_COLUMNS, "–")
