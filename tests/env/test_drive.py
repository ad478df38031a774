"""CATDriveEnv: the Gymnasium contract, observations, rewards, episode ends, traffic overrides, determinism."""

import math

import gymnasium as gym
import numpy as np
import pytest

import catbench.env
from catbench.env import CATDriveEnv, TrafficOverride, default_config
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank, write_bank
from catbench.scenario.traffic import AgentFuture
from catbench.testing import constant_track, handmade_scenario

EDGES = [np.array([[-50.0, 4.0], [250.0, 4.0]]), np.array([[-50.0, -4.0], [250.0, -4.0]])]
SDC = constant_track(0.0, 0.0, 0.0, 10.0)


def scenes():
    yield handmade_scenario([SDC, constant_track(80.0, 0.0, math.pi, 10.0)], edges=EDGES, scenario_id="head_on"), "test"
    yield handmade_scenario([SDC, constant_track(0.0, 30.0, 0.0, 0.0), constant_track(86.0, 0.0, 0.0, 0.0)],
                            valid=[np.ones(91, bool), np.ones(91, bool), np.arange(91) >= 85],
                            edges=EDGES, scenario_id="clear_road"), "train"  # fmt: skip
    yield handmade_scenario([SDC, constant_track(0.0, 30.0, 0.0, 0.0)], edges=EDGES, scenario_id="empty"), "train"


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("handmade") / "bank"
    write_bank(((s, split, "handmade") for s, split in scenes()), out, source="handmade")
    return Bank(out)


def rollout(env, action=(0.0, 0.0), **reset):
    obs, info = env.reset(**reset)
    observations, rewards = [obs], []
    while True:
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), terminated, truncated, info


def test_registered_and_checkers(bank, synthetic_bank):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(catbench.env.ENV_ID, bank=bank, split="train")
    assert isinstance(env.unwrapped, CATDriveEnv)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(CATDriveEnv(synthetic_bank, split="train"))
    assert env.observation_space.shape == (9 + 72 + 2,) and env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    env.close()


def test_head_on_crash_info_and_reward(bank):
    env = CATDriveEnv(bank, split="test")
    _, rewards, terminated, truncated, info = rollout(env, options={"scenario_id": "head_on"})
    assert terminated and not truncated
    assert info["crash_vehicle"] and not info["crash_vru"] and not info["out_of_road"]
    assert info["crashed_with"] == ("101",) and info["crashed_agents"] == (1,)
    assert info["first_crash_frame"] == info["frame"] == 38
    np.testing.assert_allclose(rewards[:-1], 1.0, atol=1e-6)  # 1 m of progress per 0.1 s step at 10 m/s
    assert rewards[-1] == pytest.approx(1.0 - 1.0, abs=1e-6)
    trajectory = info["ego_trajectory"]
    assert trajectory.shape == (39, 3) and trajectory.dtype == np.float32
    np.testing.assert_allclose(trajectory[:, 0], np.arange(39), atol=1e-4)
    # Without crash termination the episode runs on, and the penalty is paid on every step in contact.
    env = CATDriveEnv(bank, split="test", config={"terminate_on_crash": False, "terminate_on_arrival": False})
    _, rewards, terminated, truncated, info = rollout(env, options={"scenario_id": "head_on"})
    assert truncated and info["frame"] == 90 and info["first_crash_frame"] == 38
    assert np.sum(rewards < 0.5) >= 2


def test_observation_entries(bank):
    env = CATDriveEnv(bank, split="train")
    obs, _ = env.reset(options={"scenario_id": "empty"})
    assert obs[0] == pytest.approx(10.0 / 35.0)  # speed
    assert obs[1:5] == pytest.approx([0, 0, 0, 0], abs=1e-6)  # steer, yaw rate, heading error, lateral
    assert obs[5:9] == pytest.approx([10 / 50, 0, 20 / 50, 0], abs=1e-6)  # checkpoints 10 m and 20 m ahead
    lidar = obs[9:-2]
    assert lidar[18] == pytest.approx((30.0 - 1.0) / 50.0)  # beam 18 looks left (90 degrees): parked car 30 m away
    assert np.all(np.delete(lidar, 18) >= lidar[18])
    assert obs[-2:] == pytest.approx([0.4, 0.4])  # curbs 4 m left and right, side range 10 m
    assert env.observation_space.contains(obs)


def test_out_of_road_by_curb_and_by_lateral_distance(bank):
    env = CATDriveEnv(bank, split="train")
    _, rewards, terminated, _, info = rollout(env, action=(0.3, 0.0), options={"scenario_id": "empty"})
    assert terminated and info["out_of_road"] and info["out_of_road_cause"] == "curb"
    assert rewards[-1] < -9.0 and info["out_of_road_frame"] == info["frame"]
    scenario = handmade_scenario([SDC, constant_track(0.0, 30.0, 0.0, 0.0)], scenario_id="no_edges")
    _, _, terminated, _, info = rollout(env, action=(0.3, 0.0), options={"scenario": scenario})
    assert terminated and info["out_of_road_cause"] == "lateral"
    assert abs(info["lateral"]) > 10.0


def test_arrival_ends_the_episode_as_a_success(bank):
    env = CATDriveEnv(bank, split="train", ego_control="replay")
    _, rewards, terminated, truncated, info = rollout(env, options={"scenario_id": "clear_road"})
    # 90 m path: arrival at 0.95 x 90 = 85.5 m, i.e. frame 86. The car at x = 86 appears only at frame 85,
    # when the ego (at x = 85) already overlaps it: a spawn overlap, not a crash.
    assert terminated and info["is_success"] and info["frame"] == 86
    assert info["route_completion"] == pytest.approx(86 / 90, abs=1e-3)
    assert not info["crash_vehicle"] and info["spawn_overlaps"] == 1


def test_an_arrival_after_a_crash_is_no_success(bank):
    # The replay ego drives through the head-on car (frame 38, crash termination off) and arrives at 0.95 x 90 m:
    # an episode that crashed is never a success, whatever its route completion.
    env = CATDriveEnv(bank, split="test", ego_control="replay", config={"terminate_on_crash": False})
    _, _, terminated, _, info = rollout(env, options={"scenario_id": "head_on"})
    assert terminated and info["route_completion"] >= 0.95 and info["first_crash_frame"] == 38
    assert info["crash_vehicle"] and not info["is_success"]


def test_traffic_override_and_provider(bank):
    scenario = Bank(bank.path).load("head_on")
    removed = TrafficOverride(remove=(1,), label="empty road")
    env = CATDriveEnv(bank, split="test", traffic_provider=lambda s, rng: removed)
    _, _, _, _, info = rollout(env, options={"scenario_id": "head_on"})
    assert info["adversarial"] and info["traffic_label"] == "empty road" and not info["crash_vehicle"]
    assert info["is_success"]
    # Explicit traffic in the options wins over the provider; None means the log.
    _, _, _, _, info = rollout(env, options={"scenario_id": "head_on", "traffic": None})
    assert info["crash_vehicle"] and not info["adversarial"]
    # A generated future: the opponent stops at x = 50 from frame 11 on; the ego hits it when 50 - x < 4.5.
    frames = np.arange(11, 91)
    stop = TrafficOverride(
        futures=(AgentFuture.create(1, frames, np.full(80, 50.0), np.zeros(80), np.full(80, math.pi)),)
    )
    _, _, _, _, info = rollout(env, options={"scenario_id": "head_on", "traffic": stop})
    assert info["crashed_agents"] == (1,) and info["first_crash_frame"] == 46
    with pytest.raises(CatbenchError, match="SDC"):
        TrafficOverride(remove=(0,)).validate(scenario)
    with pytest.raises(CatbenchError, match="frames"):
        TrafficOverride(futures=(AgentFuture.create(1, [5, 4], [0, 0], [0, 0], [0, 0]),)).validate(scenario)


def test_determinism_and_seeded_sampler(bank):
    def episodes(seed):
        env = CATDriveEnv(bank, split=None)
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(4):
            obs, info = env.reset()
            chosen = [info["scenario_id"]]
            done = False
            while not done:
                obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
                chosen.append(obs)
                done = terminated or truncated
            out.append((chosen, info["ego_trajectory"]))
        return out

    a, b = episodes(7), episodes(7)
    for (obs_a, traj_a), (obs_b, traj_b) in zip(a, b, strict=True):
        assert obs_a[0] == obs_b[0]
        np.testing.assert_array_equal(np.array(obs_a[1:]), np.array(obs_b[1:]))
        np.testing.assert_array_equal(traj_a, traj_b)
    assert len({ep[0][0] for ep in episodes(7) + episodes(8)}) > 1


def test_default_config_and_replace():
    cfg = default_config()
    assert (cfg.sim.dt, cfg.sim.substeps, cfg.sim.lidar_beams, cfg.sim.lidar_range) == (0.1, 5, 72, 50.0)
    assert (cfg.crash_penalty, cfg.out_of_road_penalty, cfg.sim.lateral_limit) == (1.0, 10.0, 10.0)
    changed = cfg.replace(terminate_on_crash=False, sim={"lateral_limit": 8.0})
    assert changed.sim.lateral_limit == 8.0 and not changed.terminate_on_crash and cfg.terminate_on_crash
    with pytest.raises(ValueError, match="no field"):
        cfg.replace(nonsense=1)


def test_replay_arrives_on_synthetic_scenes(synthetic_bank):
    env = CATDriveEnv(synthetic_bank, split=None, ego_control="replay")
    for scenario_id in env.scenario_ids:
        _, _, _, _, info = rollout(env, options={"scenario_id": scenario_id})
        assert not (info["crash_vehicle"] or info["crash_vru"] or info["out_of_road"]), (scenario_id, info)
        assert info["is_success"], (scenario_id, info["route_completion"])


def _rollout_infos(env, action=(0.0, 0.0), **reset):
    _, info = env.reset(**reset)
    infos, rewards = [info], []
    while True:
        _, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        infos.append(info)
        rewards.append(reward)
        if terminated or truncated:
            return infos, rewards


TERMS = ("reward_progress", "reward_crash", "reward_object_crash", "reward_offroad")


def test_info_reports_the_reward_terms(bank):
    env = CATDriveEnv(bank, split="test")
    infos, rewards = _rollout_infos(env, options={"scenario_id": "head_on"})
    assert all(infos[0][k] == 0.0 for k in TERMS)
    for info, reward in zip(infos[1:], rewards, strict=True):
        assert sum(info[k] for k in TERMS) == pytest.approx(reward, abs=1e-12)
    # Head-on at 10 m/s: 1 m of progress per step, the crash penalty (1) on the last step only.
    assert infos[-1]["reward_crash"] == -1.0 and all(i["reward_crash"] == 0.0 for i in infos[1:-1])
    assert infos[-1]["reward_progress"] == pytest.approx(1.0, abs=1e-6)
    env = CATDriveEnv(bank, split="train")
    infos, _ = _rollout_infos(env, action=(0.3, 0.0), options={"scenario_id": "empty"})
    assert infos[-1]["reward_offroad"] == -10.0 and all(i["reward_offroad"] == 0.0 for i in infos[:-1])


def test_import_catbench_registers_the_env_without_loading_mujoco_or_torch():
    import subprocess
    import sys

    code = (
        "import sys, gymnasium as gym, catbench; gym.register_envs(catbench); "
        "print(catbench.ENV_ID in gym.registry, 'mujoco' in sys.modules, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False", "False"]
