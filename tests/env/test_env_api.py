"""The env's Gymnasium contract beyond reset/step: stepping an ended episode is refused with Gymnasium's message, and
`render_mode="rgb_array"` renders frames through `catbench.render` (in a subprocess: MuJoCo fixes its GL backend
when first imported, which this process did without MUJOCO_GL)."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from catbench.env.drive import CATDriveEnv
from catbench.sim import gl_backend as backend


def test_step_after_the_episode_ended_says_to_reset(synthetic_bank) -> None:
    env = CATDriveEnv(synthetic_bank, split="test", ego_control="replay")
    with pytest.raises(gym.error.ResetNeeded, match=r"before calling env.reset\(\)"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        done, steps = terminated or truncated, steps + 1
    with pytest.raises(gym.error.ResetNeeded, match=r"after the episode has ended; call env.reset\(\)"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)  # a reset makes it usable again
    env.step(np.zeros(2, np.float32))
    assert steps <= env.scenario.n_frames - 1


def test_render_modes_and_a_bad_render_mode(synthetic_bank) -> None:
    assert CATDriveEnv.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(ValueError, match="render_mode"):
        CATDriveEnv(synthetic_bank, split="test", render_mode="human")
    env = CATDriveEnv(synthetic_bank, split="test")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


RENDER = """
import sys
import numpy as np
from catbench.env.drive import CATDriveEnv
env = CATDriveEnv(sys.argv[1], split="test", ego_control="replay", render_mode="rgb_array")
env.reset(seed=0)
first = env.render()
for _ in range(20):
    env.step(np.zeros(2, np.float32))
later = env.render()
env.close()
assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3, (first.dtype, first.shape)
assert first.shape == later.shape and (first != later).any(), "the frame does not follow the episode"
red = (first[..., 0] > 150) & (first[..., 1] < 90) & (first[..., 2] < 90)
assert red.sum() >= 4, "the ego (red) is not in the frame"
print("ok", first.shape)
"""


def test_rgb_array_render_returns_frames_of_the_episode(synthetic_bank) -> None:
    if all(backend.probe(name) is not None for name in backend.CANDIDATES):
        message = "neither EGL nor OSMesa can render here (apt-get install libegl1 libgl1-mesa-dri)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    gl = next(name for name in backend.CANDIDATES if backend.probe(name) is None)
    env = {**os.environ, backend.GL_ENV: gl}
    done = subprocess.run([sys.executable, "-c", RENDER, str(synthetic_bank.path)], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "ok (480, 640, 3)" in done.stdout
