"""The generation benchmark's scene plots: panel framing, the crash partner's name, a drawn figure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catbench.bench.generation.plots import MARGIN, MAX_ASPECT, crash_partners, panel_frame, plot_scenes, verdict
from catbench.constants import CURRENT_INDEX


def test_a_long_straight_scene_is_turned_along_the_panel() -> None:
    # 200 m along 60 degrees: after the rotation the path runs along x, travelling left to right; the panel
    # is 200 + 2 * 15 m wide and, clamped to the widest aspect, 230 / 3 m high (not 30 m: no thin strip).
    d = np.array([math.cos(math.radians(60)), math.sin(math.radians(60))])
    pts = np.linspace(0, 200, 21)[:, None] * d
    frame = panel_frame(pts, forward=d)
    q = frame.xy(pts)
    assert np.allclose(q[:, 1], q[0, 1], atol=1e-9)
    assert q[-1, 0] - q[0, 0] == pytest.approx(200.0)
    assert frame.hi[0] - frame.lo[0] == pytest.approx(200 + 2 * MARGIN)
    assert frame.aspect == pytest.approx(MAX_ASPECT)
    backwards = panel_frame(pts, forward=-d).xy(pts)
    assert backwards[-1, 0] - backwards[0, 0] == pytest.approx(-200.0)


def test_a_compact_scene_keeps_its_own_aspect() -> None:
    # 10 x 8 m plus 15 m all round: 40 x 38 m, inside the clamp, so the panel keeps 40 / 38.
    frame = panel_frame(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 8.0], [10.0, 8.0]]))
    assert frame.aspect == pytest.approx(40 / 38)
    assert frame.hi[0] - frame.lo[0] == pytest.approx(10 + 2 * MARGIN)


def _row(synthetic_bank, crashed_with: str, frame: int = 42) -> dict:
    return {"attack_success": bool(crashed_with), "first_crash_frame": frame if crashed_with else -1,
            "crashed_with": crashed_with}  # fmt: skip


def test_the_verdict_names_what_was_hit(synthetic_bank) -> None:
    s = synthetic_bank.load(synthetic_bank.ids(None)[0])
    opp = s.adversary
    other = next(a for a in range(s.n_agents) if a not in (s.sdc, opp))
    names = {0: "vehicle", 1: "pedestrian", 2: "cyclist", 3: "other"}  # AgentType, written out
    kind, opp_kind = names[int(s.agent_type[other])], names[int(s.agent_type[opp])]
    assert verdict(s, None) == "not run"
    assert verdict(s, _row(synthetic_bank, "")) == "no crash"
    assert verdict(s, _row(synthetic_bank, str(s.track_id[opp]))) == (
        f"crash at 4.2 s with the opponent ({opp_kind} {s.track_id[opp]})"
    )
    hit_other = _row(synthetic_bank, f"{s.track_id[other]};{s.track_id[opp]}")
    assert verdict(s, hit_other) == f"crash at 4.2 s with {kind} {s.track_id[other]} (not the opponent)"
    assert crash_partners(s, hit_other) == [other, opp]


def test_plot_scenes_draws_a_png_per_scene(synthetic_bank, tmp_path) -> None:
    s = synthetic_bank.load(synthetic_bank.ids(None)[0])
    sdc = s.sdc
    ego = np.stack([s.x[sdc], s.y[sdc], s.yaw[sdc]], axis=1)
    plan = np.stack([s.x[s.adversary, CURRENT_INDEX + 1 :], s.y[s.adversary, CURRENT_INDEX + 1 :]], axis=1)
    traj = tmp_path / "traj"
    traj.mkdir()
    np.savez(traj / f"{s.scenario_id}.replay.raw.npz", ego=ego, plan_xy=plan, plan_valid=np.ones(len(plan), bool))
    row = {"scenario_id": s.scenario_id, "agent": "replay", "method": "raw", "final": True,
           **_row(synthetic_bank, str(s.track_id[s.adversary]), 30)}  # fmt: skip
    written = plot_scenes(synthetic_bank, [s.scenario_id], ["raw", "cat1"], ["replay"], [row], traj, tmp_path / "p")
    assert [p.name for p in written] == [f"{s.scenario_id}.png"]
    assert written[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
