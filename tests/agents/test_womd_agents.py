"""The replay and IDM agents on the 98 WOMD test scenes (the issue's "what must show" 1 and 2)."""

from __future__ import annotations

import pytest

from catbench.bench.logcheck import logged_overlaps
from catbench.bench.rollout import rollout

REPLAY_CRASH_ALLOWANCE: dict[str, str] = {}
"""Scenes where a replay crash is accepted without a logged overlap found by `logged_overlaps` (scene id ->
reason). Empty: on the test split the log check finds no overlap with the logged sizes and replay crashes in none.
The issue allows at most one marginal overlap with a 7.4 m truck under other size conventions."""


@pytest.mark.womd
def test_replay_on_the_womd_test_split(womd_bank):
    result = rollout("replay", womd_bank, "test", seed=0)
    assert len(result.rows) == 98
    overlapping = {s.scenario_id for s in womd_bank.scenarios("test") if logged_overlaps(s)}
    crashed = {row.scenario_id for row in result.rows if row.crashed}
    assert crashed - overlapping <= set(REPLAY_CRASH_ALLOWANCE), crashed - overlapping
    assert len(crashed) <= 1
    assert result.summary["route_completion"] >= 0.94
    for row in result.rows:
        if not (row.crashed or row.out_of_road):
            assert row.is_success, row


@pytest.mark.womd
def test_idm_crash_rate_is_in_the_peers_band(womd_bank):
    summary = rollout("idm", womd_bank, "test", seed=0).summary
    # Peers on these scenes: the paper's IDM 34 %, MetaDrive 0.4.3's IDMPolicy 35.7 %.
    assert 0.25 <= summary["crash_rate"] <= 0.45, summary
