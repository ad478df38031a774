"""The STRIVE-like CVAE: integrator, likelihood and KL against closed forms, shapes, seeded training, weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from prior_scenes import scene, two_car_scene

from catbench.constants import DT, N_FUTURE
from catbench.prior.cvae import (
    CVAEConfig,
    CVAEModel,
    TrajectoryCVAE,
    current_velocity,
    default_weights_path,
    gaussian_kl,
    integration_matrices,
    load_default_cvae,
)
from catbench.prior.cvae_train import CVAETrainConfig, build_cvae_targets, is_cvae_target, train_cvae
from catbench.prior.optim import laplace_nll
from catbench.prior.predictor import batch_to_torch


def tiny_net(config: CVAEConfig, seed: int = 0) -> TrajectoryCVAE:
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return TrajectoryCVAE(config)


def scenes():
    """Two hand-made scenes: the two-car road and a turning pair (6 vehicle targets in all)."""
    return [
        two_car_scene(),
        scene([(0.0, -2.0, 0.0, 6.0), (30.0, 2.0, np.pi, 5.0), (-20.0, -2.0, 0.0, 9.0)], [0.0, 0.1, 0.0]),
    ]


def test_integration_matrices_match_constant_acceleration():
    pos, vel, acc = integration_matrices(17)
    a = np.array([1.5, -0.5])
    knots = np.tile(a, (17, 1))
    t = np.arange(1, N_FUTURE + 1)
    # Constant knots: a_t = a, v_t = v0 + a t dt, p_t = v0 t dt + a dt^2 t (t + 1) / 2 (semi-implicit Euler).
    np.testing.assert_allclose(acc @ knots, np.tile(a, (N_FUTURE, 1)), atol=1e-12)
    np.testing.assert_allclose(vel @ knots, np.outer(t * DT, a), atol=1e-12)
    np.testing.assert_allclose(pos @ knots, np.outer(DT**2 * t * (t + 1) / 2, a), atol=1e-12)
    # One knot alone is a hat: full weight at its own frame (knot 4 of 17 sits at frame 20), zero two knots away.
    assert acc[19, 4] == pytest.approx(1.0) and acc[9, 4] == 0.0 and acc[29, 4] == 0.0


def test_laplace_nll_masks_frames_and_matches_its_formula():
    mean = torch.zeros(1, 3, 2)
    target = torch.tensor([[[1.0, 0.0], [0.0, -2.0], [50.0, 50.0]]])
    scale = torch.tensor([1.0, 2.0, 1.0])
    mask = torch.tensor([[True, True, False]])
    expected = (np.log(2.0) + 1.0 + np.log(2.0)) + (np.log(4.0) + np.log(4.0) + 1.0)
    assert float(laplace_nll(mean, scale, target, mask)[0]) == pytest.approx(expected, rel=1e-6)
    target2 = target.clone()
    target2[0, 2] = -7.0  # a masked frame changes nothing
    assert float(laplace_nll(mean, scale, target2, mask)[0]) == pytest.approx(expected, rel=1e-6)


def test_gaussian_kl_closed_form_and_non_negative():
    # KL(N(0, 1) || N(1, 2^2)) = log 2 + (1 + 1) / (2 * 4) - 1/2.
    kl = gaussian_kl(torch.zeros(1, 1), torch.zeros(1, 1), torch.ones(1, 1), torch.full((1, 1), np.log(2.0)))
    assert float(kl[0]) == pytest.approx(np.log(2.0) + 0.25 - 0.5, rel=1e-6)
    gen = torch.Generator().manual_seed(0)
    mu_q, mu_p = torch.randn(64, 8, generator=gen), torch.randn(64, 8, generator=gen)
    ls_q, ls_p = torch.randn(64, 8, generator=gen), torch.randn(64, 8, generator=gen)
    assert torch.all(gaussian_kl(mu_q, ls_q, mu_p, ls_p) >= 0)
    assert torch.allclose(gaussian_kl(mu_q, ls_q, mu_q, ls_q), torch.zeros(64), atol=1e-5)


def test_shapes_and_decoding_starts_from_the_logged_velocity(tiny_cvae_config):
    batch, ids = build_cvae_targets(scenes(), tiny_cvae_config)
    assert len(ids) == 6 and batch["lane"].shape[1:] == (8, 10, 4)
    x = batch_to_torch(batch)
    net = tiny_net(tiny_cvae_config)
    ctx = net.context(x)
    mu, logstd = net.prior(ctx)
    assert ctx.shape == (6, 16) and mu.shape == logstd.shape == (6, 4)
    mu_q, _ = net.posterior(ctx, x["future"], x["future_mask"])
    assert mu_q.shape == (6, 4)
    pos, vel, acc = net.decode(torch.zeros(6, 3, 4), ctx, current_velocity(x["agent"]))
    assert pos.shape == vel.shape == acc.shape == (6, 3, N_FUTURE, 2)
    # The two-car scene's SDC drives at 10 m/s along its own x: frame-10 velocity (10, 0) in the target frame.
    np.testing.assert_allclose(current_velocity(x["agent"])[0].numpy(), [10.0, 0.0], atol=1e-4)
    # First decoded frame = v0 dt + a_1 dt^2 (one step of the integrator from the logged state).
    expected = current_velocity(x["agent"])[:, None] * DT + acc[:, :, 0] * DT**2
    torch.testing.assert_close(pos[:, :, 0], expected, atol=1e-5, rtol=1e-5)
    terms = net.loss_terms(x, torch.Generator().manual_seed(0))
    assert terms["recon"].shape == terms["kl"].shape == (6,) and torch.all(terms["kl"] >= 0)


def test_targets_need_frame_10_and_enough_future():
    starts = [(0.0, -2.0, 0.0, 10.0), (60.0, 2.0, np.pi, 8.0), (20.0, -2.0, 0.0, 0.0), (-30.0, -2.0, 0.0, 9.0)]
    valid = np.ones((4, 91), bool)
    valid[2, 40:] = False  # 29 future frames: one short of MIN_FUTURE
    valid[3, 10] = False
    s = scene(starts, valid=valid)
    assert [is_cvae_target(s, a) for a in range(4)] == [True, True, False, False]
    valid[2, 40] = True  # 30 frames (11..40) now
    assert is_cvae_target(scene(starts, valid=valid), 2)


def test_tiny_training_is_deterministic_per_seed(tmp_path, tiny_cvae_config):
    batch, _ = build_cvae_targets(scenes(), tiny_cvae_config)
    train = CVAETrainConfig(epochs=2, batch_size=4, threads=1)
    a = train_cvae(batch, tmp_path / "a", 0, tiny_cvae_config, train, progress=False)
    b = train_cvae(batch, None, 0, tiny_cvae_config, train, progress=False)
    c = train_cvae(batch, None, 1, tiny_cvae_config, train, progress=False)
    for key, value in a.net.state_dict().items():
        assert torch.equal(value, b.net.state_dict()[key]), key
    assert any(not torch.equal(v, c.net.state_dict()[k]) for k, v in a.net.state_dict().items())
    losses = [{k: v for k, v in h.items() if k != "elapsed_s"} for h in a.meta["history"]]
    assert losses == [{k: v for k, v in h.items() if k != "elapsed_s"} for h in b.meta["history"]]
    assert a.meta["n_targets"] == 6
    loaded = CVAEModel.load(tmp_path / "a" / "cvae.pt")
    assert loaded.config == tiny_cvae_config and loaded.meta["seed"] == 0
    s = two_car_scene()
    np.testing.assert_array_equal(loaded.sample(s, 1, 1), a.sample(s, 1, 1))


def test_sampling_puts_the_prior_mean_first(tiny_cvae_config):
    model = CVAEModel(tiny_net(tiny_cvae_config))
    s = two_car_scene()
    one = model.sample(s, 1, 1)
    many = model.sample(s, 1, 5, torch.Generator().manual_seed(3))
    again = model.sample(s, 1, 5, torch.Generator().manual_seed(3))
    assert many.shape == (5, N_FUTURE, 2) and np.all(np.isfinite(many))
    # Batch 1 and batch 5 may run different float32 kernels (observed: 4 ulps apart at 10 m on an AMD EPYC), so compare
    # at float32 precision, not bit for bit.
    np.testing.assert_allclose(many[0], one[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(many, again)


def test_shipped_weights_load_without_womd():
    path = default_weights_path()
    assert path.exists() and path.stat().st_size < 10 * 2**20
    model = load_default_cvae()
    assert model.meta["bank_sha256"] and model.meta["split"] == "train"
    s = two_car_scene()
    futures = model.sample(s, 1, 4, torch.Generator().manual_seed(0))
    assert futures.shape == (4, N_FUTURE, 2) and np.all(np.isfinite(futures))
    # The adversary drives west at 8 m/s from x = 60: a trained model continues roughly that way for the first 1 s.
    assert futures[0, 9, 0] == pytest.approx(60.0 - 8.0, abs=2.5)


def test_load_names_a_bad_file(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"format": "other"}, bad)
    with pytest.raises(ValueError, match="bad.pt: field 'format'"):
        CVAEModel.load(bad)
    with pytest.raises(FileNotFoundError, match="no CVAE weights"):
        CVAEModel.load(tmp_path / "missing.pt")
