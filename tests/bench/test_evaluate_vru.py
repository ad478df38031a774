"""`evaluate(vru=True)`: a third setting, CAT-VRU against the policy's rollout, leaving the two settings' rows as
they are."""

from __future__ import annotations

import pytest

from catbench.adversary.cat_vru import CATVRUGenerator
from catbench.adversary.rule import RuleGenerator
from catbench.agents import get_agent
from catbench.bench.evaluate import VRU_SETTING, evaluate
from catbench.scenario.bank import Bank, write_bank
from catbench.testing import CrossingPedPrior, constant_track, handmade_scenario, vru_crossing_scenario


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    no_vru = handmade_scenario([constant_track(0.0, 0.0, 0.0, 10.0), constant_track(-30.0, 40.0, 0.0, 0.0)],
                               scenario_id="no_vru")  # fmt: skip
    out = tmp_path_factory.mktemp("vru_eval") / "bank"
    write_bank([(vru_crossing_scenario(), "test", "hand"), (no_vru, "test", "hand")], out, source="handmade")
    return Bank(out)


def test_the_vru_setting_pairs_with_the_two_settings(bank):
    agent = get_agent("replay")
    base = evaluate(agent, bank, "test", generator=RuleGenerator())
    both = evaluate(agent, bank, "test", generator=RuleGenerator(), vru=True, vru_generator=CATVRUGenerator(
        prior=CrossingPedPrior(), n_ego=1))  # fmt: skip
    assert [e for e in both.episodes if e["setting"] != VRU_SETTING] == list(base.episodes)
    assert {k: v for k, v in both.summary.items() if k != VRU_SETTING} == base.summary
    vru = [e for e in both.episodes if e["setting"] == VRU_SETTING]
    assert [e["scenario_id"] for e in vru] == ["ped_crossing"] and vru[0]["crash"] and vru[0]["crash_vru"]
    assert vru[0]["attack_landed"] and vru[0]["opponent"] == "102"
    assert both.summary[VRU_SETTING]["n"] == 1 and both.summary[VRU_SETTING]["crash_rate"]["value"] == 1.0
    assert any(s.startswith(f"no_vru ({VRU_SETTING}): ") for s in both.skipped)
