"""The train-speed benchmark's work count and machine bound, against hand-counted multiply-adds (no timings)."""

from __future__ import annotations

import pytest

from catbench.bench.train_speed import _matmul_bound, td3_update_flop


def test_update_flop_one_unit_networks():
    # obs 1, action 1, one hidden unit, batch 1, an actor step every update. Critic step: target actor forward 2,
    # two target critics 2 x 3, two critics forward 2 x 3, their weight gradients 2 x 3, input gradients below the
    # first layer 2 x 1 = 22 multiply-adds. Actor step: actor forward 2, Q1 forward 3, Q1 back to the action
    # column 1 + 1, actor weight gradients 2, actor input gradient below the first layer 1 = 10. 2 FLOPs each.
    assert td3_update_flop(1, 1, (1,), batch=1, policy_delay=1) == 2 * (22 + 10)


def test_update_flop_paper_settings():
    # 83 observations, 2 actions, 256-256, batch 256, policy delay 2. Per sample: actor forward 83*256 + 256*256 +
    # 256*2 = 87,296; critic forward 85*256 + 256*256 + 256 = 87,552; critic input gradients below the first layer
    # 65,792; actor's 66,048. Critic step 87,296 + 4 * 87,552 + 2 * (87,552 + 65,792) = 744,192; actor step
    # 87,296 + 87,552 + (65,792 + 2 * 256) + 87,296 + 66,048 = 394,496, every other update.
    per_sample = 744_192 + 394_496 / 2
    assert td3_update_flop(83, 2, (256, 256), batch=256, policy_delay=2) == 2 * 256 * per_sample == 482_017_280


def test_matmul_bound(synthetic_bank):
    from catbench.env.drive import CATDriveEnv

    env = CATDriveEnv(synthetic_bank, split="train")
    flop = td3_update_flop(env.observation_space.shape[0], 2, (256, 256), 256, 2)
    record = {"matmul_gflops": flop / 1e9 / 0.006, "bare_env_steps_per_s": 500.0, "train_steps_per_s": {"replay": 50.0}}
    # 6 ms of matmuls and 2 ms of env per step: 125 steps/s at most.
    bound = _matmul_bound(record, env.observation_space.shape[0], 2)
    assert bound["update_gflop_per_step"] == pytest.approx(flop / 1e9)
    assert bound["matmul_bound_steps_per_s"] == pytest.approx(125.0)
    assert bound["vs_bound"] == {"replay": pytest.approx(0.4)}
