"""The registry and each generator's contract: rule path geometry, raw = log, open-loop, M2I, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary import GENERATORS, EgoRolloutBuffer, get_generator
from catbench.adversary.cat import CATGenerator
from catbench.adversary.prior import default_prior
from catbench.adversary.rule import bezier, rule_positions

T = np.arange(91) * 0.1


def crossing_scene(scene):
    """Ego east along y = 0 at 10 m/s; opponent south-bound at 8 m/s, 30 m north of the ego's path at x = 40."""
    return scene([{"x": 10.0 * (T - 1.0), "y": 0.0}, {"x": 40.0, "y": 30.0 - 8.0 * (T - 1.0)}])


def test_registry_names_and_errors():
    assert set(GENERATORS) >= {"raw", "cat", "open_loop", "rule", "m2i"}
    with pytest.raises(ValueError, match="known: "):
        get_generator("nope")
    with pytest.raises(ValueError, match="ego_weighting"):
        get_generator("cat", prior=object(), ego_weighting="paper")


def test_raw_is_the_log(scene):
    s = crossing_scene(scene)
    plan = get_generator("raw").generate(s, None, np.random.default_rng(0))
    np.testing.assert_array_equal(plan.y, s.y[1, 11:])
    traffic = plan.to_traffic(s)
    assert traffic.futures == () and traffic.remove == () and not traffic.adversarial and traffic.label == "raw"
    assert plan.method == "raw"


def test_rule_bezier_passes_through_its_end_points(scene):
    s = crossing_scene(scene)
    buf = EgoRolloutBuffer()
    buf.seed_with_log(s)
    latest = buf.latest(s.scenario_id)
    positions, control, horizon = rule_positions(s, latest.xyyaw[:, :2].astype(float), latest.length)
    assert horizon == 60
    np.testing.assert_allclose(control[0], [s.x[1, 10], s.y[1, 10]])
    np.testing.assert_allclose(bezier(control, np.array([0.0, 1.0])), control[[0, 3]], atol=1e-12)
    np.testing.assert_allclose(control[3], latest.xyyaw[horizon - 1, :2], atol=1e-6)  # the ego at frame 70
    np.testing.assert_allclose(positions[horizon - 1], control[3], atol=1e-6)
    np.testing.assert_allclose(positions[horizon:], latest.xyyaw[horizon:, :2], atol=1e-5)  # then tails the ego
    # The speed profile starts at the opponent's logged 8 m/s and meets the ego's 10 m/s.
    plan = get_generator("rule").generate(s, buf, np.random.default_rng(0))
    assert plan.speed[0] == pytest.approx(8.0, abs=0.5)
    assert plan.speed[horizon - 1] == pytest.approx(10.0, abs=0.5)
    plan.validate(s)


def test_cat_and_open_loop(scene, fixed_prior):
    s = crossing_scene(scene)
    # Candidate 0 keeps the opponent north of the road; 1 crosses at the ego's arrival (t = 4 s after frame 10).
    stay = np.stack([np.full(80, 40.0), np.full(80, 30.0)], -1)
    cross = np.stack([np.full(80, 40.0), 30.0 - 7.5 * T[11:] + 7.5 * T[10]], -1)
    prior = fixed_prior(np.stack([stay, cross]), np.array([0.9, 0.1]))
    buf = EgoRolloutBuffer()
    buf.seed_with_log(s)
    gen = get_generator("cat", prior=prior)
    plan = gen.generate(s, buf, np.random.default_rng(0))
    again = gen.generate(s, buf, np.random.default_rng(1))
    assert plan.candidate == 1 and plan.score > 0 and not plan.extra["fallback"]
    np.testing.assert_array_equal(plan.xy(), again.xy())
    assert prior.calls == 1  # the scene-only work is memoised per scene object (CATGenerator's docstring)
    # A buffer whose only rollout stays clear of the crossing: closed-loop CAT falls back; open-loop attacks the log.
    other = EgoRolloutBuffer()
    other.add(s.scenario_id, np.column_stack([np.zeros(80), -20.0 - T[11:], np.zeros(80)]))
    assert get_generator("cat", prior=prior).generate(s, other, np.random.default_rng(0)).extra["fallback"]
    ol = get_generator("open_loop", prior=prior).generate(s, other, np.random.default_rng(0))
    assert ol.candidate == 1 and ol.extra["ego_source"] == "log" and ol.method == "open_loop"
    (future,) = plan.to_traffic(s).futures
    assert future.agent == 1 and future.frames[0] == 11 and future.frames[-1] == 90
    np.testing.assert_array_equal(future.yaw, plan.yaw)


def test_m2i_uses_the_predicted_ego(scene, fixed_prior):
    s = crossing_scene(scene)
    early = np.stack([np.full(80, 40.0), 30.0 - 7.5 * (T[11:] - 1.0)], -1)  # meets the logged ego at ~4 s
    late = np.stack([np.full(80, 60.0), 30.0 - 5.0 * (T[11:] - 1.0)], -1)  # meets it at ~6 s

    def ego_yields_to(future):  # the predicted ego stops 15 m short of wherever the candidate crosses y = 0
        x_cross = future[0, 0]
        return np.stack([np.minimum(10.0 * (T[11:] - 1.0), x_cross - 15.0), np.zeros(80)], -1)

    plan = get_generator("m2i", prior=fixed_prior(np.stack([early, late]), np.array([0.5, 0.5]))).generate(
        s, None, np.random.default_rng(0)
    )
    assert plan.candidate == 0  # with the logged ego as the reaction, the earlier collision wins
    yielding = fixed_prior(np.stack([early, late]), np.array([0.5, 0.5]), ego_reaction=ego_yields_to)
    plan = get_generator("m2i", prior=yielding).generate(s, None, np.random.default_rng(0))
    assert plan.extra["fallback"]  # a yielding prediction collides with neither candidate


def test_cat_plan_crashes_the_replayed_ego_where_predicted(scene, fixed_prior, synthetic_bank):
    from catbench.env.drive import CATDriveEnv

    s = crossing_scene(scene)
    # 0.3 m east of the ego's touching point at frame 47, so the first overlap (frame 48) is not a tie.
    cross = np.stack([np.full(80, 40.3), 30.0 - 7.5 * (T[11:] - 1.0)], -1)
    stay = np.stack([np.full(80, 40.0), np.full(80, 30.0)], -1)
    buf = EgoRolloutBuffer()
    buf.seed_with_log(s)
    plan = get_generator("cat", prior=fixed_prior(np.stack([stay, cross]), np.array([0.6, 0.4]))).generate(
        s, buf, np.random.default_rng(0)
    )
    env = CATDriveEnv(synthetic_bank, split=None, ego_control="replay")
    env.reset(seed=0, options={"scenario": s, "traffic": plan.to_traffic(s)})
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        done = term or trunc
    assert tuple(info["crashed_agents"]) == (1,) and info["adversarial"]
    assert info["first_crash_frame"] == plan.extra["first_overlap_frame"]
    assert buf.add_episode(s.scenario_id, info["ego_trajectory"])  # the episode's rollout enters the buffer
    assert buf.latest(s.scenario_id).length == info["first_crash_frame"] - 10


def test_onroad_preference_and_filter_options(scene, fixed_prior):
    # A road edge at y = 12: candidate 0 crosses it to meet the ego at t = 4 s; candidate 1 waits on the ego's road
    # and is hit later. The earlier collision scores higher; the on-road preference (default) and the off-road
    # filter both choose the on-road one.
    edge = np.array([[35.0, 12.0], [45.0, 12.0]])
    s = scene([{"x": 10.0 * (T - 1.0), "y": 0.0}, {"x": 40.0, "y": 30.0 - 8.0 * (T - 1.0)}], edges=[edge])
    early = np.stack([np.full(80, 40.0), 30.0 - 7.5 * (T[11:] - 1.0)], -1)  # crosses the edge at ~2.4 s
    late = np.stack([np.full(80, 60.0), np.full(80, 1.0)], -1)  # waits on the ego's road, hit at ~5.7 s
    away = np.stack([np.full(80, 40.0), np.full(80, 30.0)], -1)  # stays where it is, north of the edge: no hit

    def cat(candidates, **options):
        prior = fixed_prior(np.stack(candidates), np.full(len(candidates), 1.0 / len(candidates)))
        # `late` teleports onto the ego's road, so the candidates are scored as given (no kinematic tracking).
        gen = get_generator("cat", prior=prior, kinematic_tracking=False, **options)
        return gen.generate(s, None, np.random.default_rng(0))

    assert cat([early, late], prefer_onroad=False).candidate == 0
    assert cat([early, late]).candidate == 1
    onroad = cat([early, late], prefer_onroad=False, filter_offroad=True)
    assert onroad.candidate == 1 and onroad.extra["n_rejected"] == 1
    # When only the off-road candidate hits, the preference keeps the attack; the filter gives it up.
    kept = cat([early, away])
    assert kept.candidate == 0 and not kept.extra["fallback"]
    assert cat([early, away], filter_offroad=True).extra["fallback"]
    # Nothing hits: the fallback is the closest candidate, on the road first.
    near = np.stack([np.full(80, 40.0), np.maximum(30.0 - 7.5 * (T[11:] - 1.0), 8.0)], -1)  # over the edge, stops
    assert cat([near, away], prefer_onroad=False).candidate == 0
    fallback = cat([near, away])
    assert fallback.candidate == 1 and fallback.extra["fallback"]


class _CountingPrior:
    def __init__(self):
        self.prior, self.calls = default_prior(), 0

    def predict(self, scenario, agent_index, num_modes=32):
        self.calls += 1
        return self.prior.predict(scenario, agent_index, num_modes=num_modes)


def test_cat_scene_memo_plans_as_without_and_asks_the_prior_once_per_scene(synthetic_bank):
    scenes = [synthetic_bank.load(i) for i in synthetic_bank.ids("train")[:3]]
    plain_prior, memo_prior = _CountingPrior(), _CountingPrior()
    plain, memo = CATGenerator(plain_prior, memo_scenes=False, n_ego=5), CATGenerator(memo_prior, n_ego=5)
    buffer = EgoRolloutBuffer(5)
    for scenario in scenes:
        buffer.seed_with_log(scenario, copies=5)
    for round_ in range(3):  # the buffer changes between rounds, as in training: the scoring must follow it
        for scenario in scenes:
            a, b = (g.generate(scenario, buffer, np.random.default_rng(0)) for g in (plain, memo))
            assert (a.opponent, a.candidate, a.removed, a.score) == (b.opponent, b.candidate, b.removed, b.score)
            np.testing.assert_array_equal(np.stack([a.x, a.y]), np.stack([b.x, b.y]))
            drift = buffer.latest(scenario.scenario_id).xyyaw + np.array([0.0, 1.5 * (round_ + 1), 0.0])
            buffer.add(scenario.scenario_id, drift)
    assert plain_prior.calls == 3 * len(scenes) and memo_prior.calls == len(scenes)
    cand = memo.scene_candidates(scenes[0], scenes[0].adversary)[0]
    with pytest.raises(ValueError, match="read-only"):
        cand[0, 0, 0] = 0.0
