"""`EgoRolloutBuffer` semantics: last N per scenario, short rollouts dropped, early ends kept short, npz round trip."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary.buffer import MIN_ROLLOUT_FRAMES, EgoRolloutBuffer
from catbench.errors import CatbenchError

T = np.arange(91) * 0.1  # time of frames 0..90 (s)


def rollout(value: float, n: int = 80) -> np.ndarray:
    return np.column_stack([np.full(n, value), np.arange(n, dtype=float), np.zeros(n)])


def test_deque_keeps_the_last_n_per_scenario():
    buf = EgoRolloutBuffer(maxlen=3)
    for i in range(5):
        assert buf.add("a", rollout(i), log_likelihood=-float(i))
    buf.add("b", rollout(9))
    r = buf.rollouts("a")
    assert len(r) == 3 and buf.count("b") == 1
    np.testing.assert_array_equal(r.xyyaw[:, 0, 0], [2, 3, 4])  # oldest first
    np.testing.assert_array_equal(r.log_likelihood, [-2, -3, -4])
    np.testing.assert_array_equal(buf.rollouts("a", n=2).xyyaw[:, 0, 0], [3, 4])
    assert buf.latest("a").xyyaw[0, 0] == 4
    assert len(buf.rollouts("unknown")) == 0 and "unknown" not in buf


def test_short_rollouts_dropped_and_early_ends_masked():
    buf = EgoRolloutBuffer()
    assert not buf.add("a", rollout(0, MIN_ROLLOUT_FRAMES - 1))
    assert "a" not in buf
    assert buf.add("a", rollout(0, 25))
    r = buf.rollouts("a")
    assert r.valid[0].sum() == 25 and r.valid[0, :25].all()
    assert np.isnan(r.xyyaw[0, 25:]).all()
    assert np.isnan(r.log_likelihood[0])  # no likelihood given
    with pytest.raises(CatbenchError):
        buf.add("a", rollout(0, 81))


def test_episode_trajectory_keeps_frames_11_on():
    buf = EgoRolloutBuffer()
    traj = np.column_stack([np.arange(40.0), np.zeros(40), np.zeros(40)])  # frames 0..39, ended early
    assert buf.add_episode("a", traj, log_likelihood=-3.0)
    r = buf.rollouts("a")
    assert r.xyyaw[0, 0, 0] == 11.0 and r.valid[0].sum() == 29


def test_seed_with_log_and_save_load(scene, tmp_path):
    s = scene([{"x": 10.0 * T, "y": 0.0}, {"x": 50.0, "y": 5.0}])
    buf = EgoRolloutBuffer(maxlen=5)
    assert buf.seed_with_log(s, copies=2)
    buf.add(s.scenario_id, rollout(1.0, 30), log_likelihood=-7.5)
    r = buf.rollouts(s.scenario_id)
    np.testing.assert_allclose(r.xyyaw[0, :, 0], 10.0 * T[11:], rtol=1e-6)
    path = buf.save(tmp_path / "buf.npz")
    with np.load(path, allow_pickle=False) as data:  # loadable without pickles
        assert set(data.files) >= {"scenario_id", "xyyaw", "length", "log_likelihood"}
    back = EgoRolloutBuffer.load(path)
    r2 = back.rollouts(s.scenario_id)
    assert back.maxlen == 5 and len(r2) == 3
    np.testing.assert_array_equal(r2.valid, r.valid)
    np.testing.assert_array_equal(np.nan_to_num(r2.xyyaw, nan=-1), np.nan_to_num(r.xyyaw, nan=-1))
    np.testing.assert_array_equal(np.nan_to_num(r2.log_likelihood, nan=1), np.nan_to_num(r.log_likelihood, nan=1))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(CatbenchError, match="bad.npz"):
        EgoRolloutBuffer.load(tmp_path / "bad.npz")


def test_a_short_rollout_is_held_at_its_last_pose_not_dropped():
    from catbench.adversary.buffer import MIN_ROLLOUT_FRAMES, held_rollout

    traj = np.arange(15 * 3, dtype=np.float32).reshape(15, 3)  # frames 0..14: 4 driven frames after frame 10
    rollout, driven = held_rollout(traj)
    assert driven == 4 and rollout.length == MIN_ROLLOUT_FRAMES
    assert rollout.xyyaw[:4, 0].tolist() == [33.0, 36.0, 39.0, 42.0]  # frames 11..14
    assert rollout.xyyaw[4:10, 0].tolist() == [42.0] * 6  # held at frame 14's pose
    assert np.isnan(rollout.xyyaw[10:]).all()
    # An episode that ended at frame 2: nothing driven after frame 10; held at its last pose, frame 2.
    early, driven = held_rollout(np.arange(3 * 3, dtype=np.float32).reshape(3, 3))
    assert driven == 0 and early.xyyaw[:10, 0].tolist() == [6.0] * 10
    # A long rollout is kept as driven, exactly as the buffer keeps it.
    long, driven = held_rollout(np.arange(40 * 3, dtype=np.float32).reshape(40, 3))
    assert driven == 29 and long.length == 29 and long.xyyaw[0, 0] == 33.0
