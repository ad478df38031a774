"""The `strive` generator: geometry of its penalties, the latent optimisation's effect, determinism, the registry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from catbench.adversary import GENERATORS, EgoRolloutBuffer, get_generator
from catbench.adversary.plausibility import plan_plausibility
from catbench.adversary.strive import (
    StriveConfig,
    StriveGenerator,
    StriveObjective,
    disc_centres,
    disc_radius,
    segment_distance,
    velocity_headings,
)
from catbench.prior.cvae import CVAEConfig, CVAEModel, TrajectoryCVAE, load_default_cvae

T = np.arange(91) * 0.1


def tiny_model(config: CVAEConfig) -> CVAEModel:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        return CVAEModel(TrajectoryCVAE(config))


def oncoming_scene(scene):
    """Ego east along y = 0 at 10 m/s; the opponent west along y = 5 at 8 m/s from x = 80 (they pass 5 m apart
    at t ~ 4.4 s); a parked car at (40, 9); road edges at y = -3 and y = 11 (road on their left)."""
    edges = [np.array([[-50.0, -3.0], [200.0, -3.0]]), np.array([[200.0, 11.0], [-50.0, 11.0]])]
    return scene(
        [
            {"x": 10.0 * (T - 1.0), "y": 0.0},
            {"x": 80.0 - 8.0 * (T - 1.0), "y": 5.0},
            {"x": 40.0, "y": 9.0, "yaw": 0.0},
        ],
        edges=edges,
    )


def late_crossing_scene(scene):
    """Ego east along y = 0 at 10 m/s (at x = 40 after 4 s); the opponent south along x = 40 at 6 m/s from y = 30,
    crossing the ego's path 1 s after it has passed (the log misses by ~8 m); a parked car 6 m east of its path."""
    return scene(
        [
            {"x": 10.0 * (T - 1.0), "y": 0.0},
            {"x": 40.0, "y": 30.0 - 6.0 * (T - 1.0)},
            {"x": 46.0, "y": 15.0, "yaw": -np.pi / 2},
        ]
    )


def test_segment_distance_hand_values():
    a, b = torch.tensor([[-1.0, 0.0]]), torch.tensor([[1.0, 0.0]])
    pts = torch.tensor([[0.0, 1.0], [3.0, 0.0], [0.5, -0.25]])
    d = segment_distance(pts[:, None], a, b)[:, 0]
    torch.testing.assert_close(d, torch.tensor([1.0, 2.0, 0.25]), atol=1e-4, rtol=0)


def test_discs_cover_the_box_exactly():
    length, width = torch.tensor(4.5), torch.tensor(1.8)
    centres = disc_centres(torch.tensor([2.0, -1.0]), torch.tensor(np.pi / 2), length)  # facing +y
    torch.testing.assert_close(centres[:, 0], torch.full((3,), 2.0))
    torch.testing.assert_close(centres[:, 1], torch.tensor([-2.5, -1.0, 0.5]))
    r = disc_radius(length, width)
    assert float(r) == pytest.approx(0.5 * np.hypot(1.5, 1.8))
    # Every point of the box lies in some disc; the corners lie exactly on the end discs' circles.
    gen = torch.Generator().manual_seed(0)
    local = (torch.rand(2000, 2, generator=gen) - 0.5) * torch.tensor([1.8, 4.5])  # (x across, y along) the box
    pts = local + torch.tensor([2.0, -1.0])
    d = (pts[:, None] - centres[None]).norm(dim=-1).min(dim=1).values
    assert torch.all(d <= r + 1e-5)
    corner = torch.tensor([2.0 + 0.9, -1.0 + 2.25])
    assert float((corner - centres[2]).norm()) == pytest.approx(float(r), abs=1e-5)


def test_heading_is_held_at_walking_pace():
    vel = torch.tensor([[[1.0, 1.0], [0.2, -0.1], [0.0, 0.0], [0.0, 3.0]]])
    h = velocity_headings(vel, heading0=0.3)
    torch.testing.assert_close(h[0], torch.tensor([np.pi / 4, np.pi / 4, np.pi / 4, np.pi / 2]))
    assert velocity_headings(torch.zeros(1, 2, 2), heading0=0.3)[0].tolist() == pytest.approx([0.3, 0.3])


def test_penalties_see_other_agents_and_road_edges(scene, tiny_cvae_config):
    s = oncoming_scene(scene)
    model = tiny_model(tiny_cvae_config)
    ctx = model.context(s, 1)
    ego = np.stack([s.x[0, 11:], s.y[0, 11:]], -1)
    region = (np.array([-60.0, -30.0]), np.array([200.0, 40.0]))
    obj = StriveObjective(s, ctx, ego, np.ones(80, bool), region, StriveConfig())
    assert obj.n_agents == 1 and len(obj.edges) == 2 and len(obj.lanes) == 0
    no_accel = torch.zeros(1, 80, 2)
    creeping = torch.tensor([-0.01, 0.0]).expand(1, 80, 2)  # below 0.5 m/s: the logged heading (west) is held
    parked = torch.tensor([40.0, 9.0]).expand(1, 80, 2)  # sitting on the parked car
    clear = torch.tensor([80.0, 5.0]).expand(1, 80, 2)  # its own frame-10 spot: 5 m from the ego's lane, on the road
    curb = torch.tensor([80.0, 10.5]).expand(1, 80, 2)  # box across the north edge
    terms = {}
    for name, pos in (("parked", parked), ("clear", clear), ("curb", curb)):
        obj.refresh(pos)
        terms[name] = obj.terms(pos, creeping, no_accel, torch.zeros(1, 4))
    assert float(terms["parked"]["agents"][0]) > 0 and float(terms["clear"]["agents"][0]) == 0
    assert float(terms["curb"]["edges"][0]) > 0 and float(terms["clear"]["edges"][0]) == 0
    # Attack: soft-min over time of the centre distance, below the true minimum by at most tau * log(80).
    d_min = float(np.hypot(ego[:, 0] - 80.0, ego[:, 1] - 5.0).min())
    attack = float(terms["clear"]["attack"][0])
    assert d_min - np.log(80) - 1e-3 <= attack <= d_min


def test_optimisation_brings_the_opponent_to_the_ego(scene):
    s = late_crossing_scene(scene)
    buf = EgoRolloutBuffer()
    buf.seed_with_log(s)
    model = load_default_cvae()
    mean_only = StriveGenerator(prior=model, iterations=0, restarts=1, init_samples=0)
    base = mean_only.generate(s, buf, np.random.default_rng(0))
    plan = StriveGenerator(prior=model).generate(s, buf, np.random.default_rng(0))
    ego = np.stack([s.x[0, 11:], s.y[0, 11:]], -1)
    gap_mean = np.hypot(base.x - ego[:, 0], base.y - ego[:, 1]).min()
    gap_plan = np.hypot(plan.x - ego[:, 0], plan.y - ego[:, 1]).min()
    assert gap_mean > 4.0 and base.extra["fallback"]  # the un-optimised prior mean misses the ego
    assert gap_plan < 1.0 and gap_plan < gap_mean - 3.0
    assert plan.extra["terms"]["attack"] < base.extra["terms"]["attack"]
    # It hits the ego where the paths cross (x = 40 at frame 50), on time, and leaves the parked car alone.
    assert 40 <= plan.extra["first_overlap_frame"] <= 55 and not plan.extra["fallback"]
    assert plan.extra["terms"]["agents"] == pytest.approx(0.0, abs=1e-3)
    assert plan_plausibility(s, plan).feasible()
    plan.validate(s)


def test_deterministic_per_seed_and_a_valid_plan(scene, tiny_cvae_config):
    s = oncoming_scene(scene)
    gen = get_generator("strive", prior=tiny_model(tiny_cvae_config), iterations=15, init_samples=8, restarts=3)
    a = gen.generate(s, None, np.random.default_rng(7))
    b = gen.generate(s, None, np.random.default_rng(7))
    for field in ("x", "y", "yaw", "speed", "vx", "vy"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.extra == b.extra and a.candidate == b.candidate
    a.validate(s)
    assert a.method == "strive" and a.opponent == 1 and a.valid.all()
    assert a.extra["ego_source"] == "log" and a.extra["restarts"] == 3
    # The plan continues from the opponent's logged frame-10 state: one step of ~8 m/s westwards.
    assert a.x[0] == pytest.approx(80.0 - 0.8, abs=0.3) and a.y[0] == pytest.approx(5.0, abs=0.3)


def test_registry_and_options(tiny_cvae_config):
    assert GENERATORS["strive"].load() is StriveGenerator
    with pytest.raises(ValueError, match="lr"):
        get_generator("strive", prior=tiny_model(tiny_cvae_config), lr=0.0)
    with pytest.raises(TypeError):
        get_generator("strive", prior=tiny_model(tiny_cvae_config), no_such_option=1)
