"""The training loop: targets and interacting pairs, rotation augmentation, determinism, resume."""

from __future__ import annotations

import numpy as np
import torch
from prior_scenes import scene, two_car_scene

from catbench.prior.features import HISTORY, STEP_FEATURES
from catbench.prior.train import build_targets, interacting_partners, rotate_batch, train_prior


def _scenes():
    crossing = scene([(0.0, -2.0, 0.0, 8.0), (40.0, -30.0, np.pi / 2, 6.0), (-20.0, 2.0, np.pi, 5.0)], scenario_id="x")
    return [two_car_scene(), crossing]


def test_targets_and_partners(tiny_config):
    crossing = _scenes()[1]
    assert interacting_partners(crossing, 0, 3.0) == [1]  # the crossing car's path cuts the SDC's
    assert interacting_partners(two_car_scene(), 0, 3.0) == []  # oncoming lane 4 m away; the parked car never moves
    targets = build_targets(_scenes(), tiny_config, 3.0)
    # The parked car (third agent of the first scene) is passed by the moving SDC, so the SDC is its partner.
    assert len(targets) == 6 and targets.n_partners.tolist() == [0, 0, 1, 1, 1, 0]


def test_rotation_augmentation_rotates_every_vector(tiny_config):
    t = build_targets([two_car_scene()], tiny_config, 3.0)
    batch = {k: torch.from_numpy(np.ascontiguousarray(v)).float() for k, v in t.batch.items() if k != "origin"}
    rot = rotate_batch(batch, torch.full((3,), np.pi / 2))
    np.testing.assert_allclose(rot["future"][:, :, 0], -batch["future"][:, :, 1], atol=1e-4)
    np.testing.assert_allclose(rot["future"][:, :, 1], batch["future"][:, :, 0], atol=1e-4)
    hist = rot["agent"][:, : HISTORY * STEP_FEATURES].reshape(3, HISTORY, STEP_FEATURES)
    np.testing.assert_allclose(hist[0, -1, 2:4], [0.0, 1.0], atol=1e-6)  # heading (1, 0) turned to (0, 1)
    np.testing.assert_array_equal(
        rot["agent"][:, HISTORY * STEP_FEATURES :], batch["agent"][:, HISTORY * STEP_FEATURES :]
    )
    np.testing.assert_allclose(
        np.linalg.norm(rot["lane"][..., 2:], axis=-1), np.linalg.norm(batch["lane"][..., 2:], axis=-1), atol=1e-5
    )


def _state(prior):
    return {k: v.clone() for k, v in prior.net.state_dict().items()}


def test_same_seed_same_weights_and_resume_is_exact(tiny_config, tiny_train, tmp_path):
    targets = build_targets(_scenes(), tiny_config, 3.0)
    a = _state(train_prior(targets, tmp_path / "a", 7, tiny_config, tiny_train, progress=False))
    b = _state(train_prior(targets, tmp_path / "b", 7, tiny_config, tiny_train, progress=False))
    assert all(torch.equal(a[k], b[k]) for k in a)
    c = _state(train_prior(targets, tmp_path / "c", 8, tiny_config, tiny_train, progress=False))
    assert not all(torch.equal(a[k], c[k]) for k in a)
    assert train_prior(targets, tmp_path / "d", 7, tiny_config, tiny_train, progress=False, stop_after=1) is None
    assert not (tmp_path / "d" / "prior.pt").exists()
    d = _state(train_prior(targets, tmp_path / "d", 7, tiny_config, tiny_train, resume=True, progress=False))
    assert all(torch.equal(a[k], d[k]) for k in a)
