"""The shipped weights: they load and predict with no WOMD data around; on WOMD they beat constant velocity."""

from __future__ import annotations

import numpy as np
import pytest
from prior_scenes import two_car_scene

from catbench.constants import SCENARIOS_ENV_VAR
from catbench.prior.evaluate import FUTURE, eval_agents
from catbench.prior.metrics import min_fde
from catbench.prior.predictor import WEIGHTS_ENV_VAR, default_weights_path, load_default_prior
from catbench.prior.reference import constant_velocity


def test_shipped_weights_load_and_predict_without_womd(monkeypatch):
    monkeypatch.delenv(SCENARIOS_ENV_VAR, raising=False)
    monkeypatch.delenv(WEIGHTS_ENV_VAR, raising=False)
    path = default_weights_path()
    assert path.exists(), f"shipped weights missing at {path}"
    assert path.stat().st_size <= 20 * 2**20
    prior = load_default_prior()
    s = two_car_scene()
    traj, probs = prior.predict(s, 1, 32)
    assert traj.shape == (32, 80, 3) and abs(probs.sum() - 1) < 1e-9
    again = load_default_prior().predict(s, 1, 32)
    np.testing.assert_array_equal(traj, again[0])
    # A westbound car at 8 m/s on an empty straight road: the most probable mode keeps going west on its lane.
    assert traj[0, -1, 0] < s.x[1, 10] - 20 and abs(traj[0, -1, 1] - 2.0) < 3.0
    assert "train_wall_s" in prior.meta and "command" in prior.meta


@pytest.mark.womd
def test_shipped_model_beats_constant_velocity_on_womd(womd_bank):
    prior = load_default_prior()
    model, cv = [], []
    for sid in womd_bank.ids("test")[:5]:
        s = womd_bank.load(sid)
        agents = eval_agents(s)
        forecasts = prior.predict_batch([(s, int(a)) for a in agents], 32)
        for a, (traj, _) in zip(agents, forecasts, strict=True):
            gt = np.stack([s.x[a, FUTURE], s.y[a, FUTURE]], -1)
            model.append(min_fde(traj, gt, 6))
            cv.append(min_fde(constant_velocity(s, int(a))[0], gt, 6))
    assert len(model) >= 10
    assert np.mean(model) < 0.8 * np.mean(cv)
