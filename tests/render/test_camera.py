"""The video cameras' framing, checked against hand-worked geometry and against MuJoCo's own camera.

MuJoCo places the camera (`mjv_updateScene`, no OpenGL needed): its position, forward and up vectors and its
frustum are what the renderer uses, so projecting the boxes with them is an oracle independent of
`catbench.render.camera`'s own projection.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from catbench.render.camera import (
    Box,
    ChaseCamera,
    FollowCamera,
    fit_view,
    max_extent,
    topdown_pixels,
    travel_azimuth,
)
from catbench.sim.frames import FOVY, CameraPose, TopDownView

VIEWPORT = (640, 400)  # the scene part of a 640x480 frame (two 40 px caption bands)
EGO = Box(0.0, 0.0, 0.0, 4.5, 2.0, 1.5)


def _mujoco_camera(pose: CameraPose):
    """(position, forward, up, half-height of the view at unit depth or, orthographic, in metres) of the camera
    MuJoCo renders `pose` with."""
    import mujoco

    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom type='plane' size='1 1 1'/></worldbody></mujoco>")
    model.vis.global_.fovy = FOVY
    scene = mujoco.MjvScene(model, maxgeom=10)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = pose.lookat
    cam.azimuth, cam.elevation, cam.distance = pose.azimuth, pose.elevation, pose.distance
    cam.orthographic = int(pose.orthographic)
    mujoco.mjv_updateScene(model, mujoco.MjData(model), mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL,
                           scene)  # fmt: skip
    # Without stereo, mjr_render draws from the average of the two eyes (`mjv_averageCamera`).
    c = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])
    half = c.frustum_top if pose.orthographic else c.frustum_top / c.frustum_near
    return np.array(c.pos), np.array(c.forward), np.array(c.up), float(half)


def _pixels(pose: CameraPose, points: np.ndarray, viewport=VIEWPORT) -> tuple[np.ndarray, np.ndarray]:
    """(column, row) pixels and depths of points [P, 3] through MuJoCo's camera."""
    w, h = viewport
    pos, forward, up, half = _mujoco_camera(pose)
    right = np.cross(forward, up)
    d = np.asarray(points, float) - pos
    depth = d @ forward
    scale = (0.5 * h / half) * (1.0 if pose.orthographic else 1.0 / depth)
    return np.stack([0.5 * w + scale * (d @ right), 0.5 * h - scale * (d @ up)], axis=-1), depth


def _inside(px: np.ndarray, viewport=VIEWPORT, margin: float = 0.0) -> bool:
    w, h = viewport
    return bool(np.all((px[:, 0] >= margin) & (px[:, 0] <= w - margin) & (px[:, 1] >= margin)
                       & (px[:, 1] <= h - margin)))  # fmt: skip


def _car_px(view: TopDownView, box: Box) -> float:
    """Pixel length of a box along the image's horizontal (these boxes all head along it)."""
    px, _ = _pixels(view.pose(), box.corners3())
    return float(px[:, 0].max() - px[:, 0].min())


def test_topdown_frames_an_opponent_behind_with_the_margin() -> None:
    # Ego 4.5 m long at the origin heading +x (azimuth 90: +x runs right), opponent 4.8 m long 12 m behind.
    # Along the image: corners from -14.4 to 2.25 m (16.65 m), across: -1..1 m. With 12 m margin the height
    # needed is max(2 + 24, (16.65 + 24) * 400 / 640) = max(26, 25.41) = 26 m; the 40 px limit allows
    # 400 * 4.5 / 40 = 45 m. Centre: the middle of the corners, (-6.075, 0). Cars: 4.5 * 400 / 26 = 69.2 px.
    opponent = Box(-12.0, 0.0, 0.0, 4.8, 2.0, 1.5)
    assert max_extent(400, [4.5, 4.8], 40.0) == pytest.approx(45.0)
    view = fit_view([EGO, opponent], 90.0, VIEWPORT, 12.0, 45.0)
    assert view.center == pytest.approx((-6.075, 0.0))
    assert view.extent == pytest.approx(26.0)
    for box in (EGO, opponent):
        px, _ = _pixels(view.pose(), box.corners3())
        # 12 m of margin is 12 * 400 / 26 = 184.6 px: across the image exactly that (the height sets the zoom),
        # along it (640 - 16.65 * 15.38) / 2 = 192 px.
        assert _inside(px, margin=184.0)
        assert _car_px(view, box) >= 69.0
    assert topdown_pixels(view, VIEWPORT, np.array([[-6.075, 0.0]])) == pytest.approx(np.array([[320.0, 200.0]]))


def test_topdown_never_zooms_out_below_40_px_per_car() -> None:
    # Opponent 100 m behind: fitting both would need 80 m, the 40 px limit allows 45 m (ego 4.5 m * 400 / 40).
    # Then the ego stays in the frame with the least margin, 6 % of 45 m = 2.7 m: the frame spans 72 m
    # across, so its centre is 36 - 2.25 - 2.7 = 31.05 m behind the ego. The opponent is off to the left.
    opponent = Box(-100.0, 0.0, 0.0, 4.8, 2.0, 1.5)
    camera = FollowCamera(90.0, VIEWPORT, 12.0, 40.0)
    shot = camera.shot(EGO, opponent)
    assert shot.pose.lookat[:2] == pytest.approx((-31.05, 0.0))
    assert shot.car_px == pytest.approx(40.0)
    assert not shot.opponent_in_view and shot.pointer is not None and shot.pointer[0] < 0
    view = TopDownView((-31.05, 0.0), 90.0, 45.0)
    assert _car_px(view, EGO) == pytest.approx(40.0, abs=0.01)
    px, _ = _pixels(shot.pose, EGO.corners3())
    assert _inside(px) and px[:, 0].max() == pytest.approx(640 - 2.7 * 400 / 45)


def test_topdown_turns_with_the_ego_travel() -> None:
    # Heading north: azimuth 180 puts +y to the right, so the same framing lands on (0, -6.075).
    ego = Box(0.0, 0.0, math.pi / 2, 4.5, 2.0, 1.5)
    opponent = Box(0.0, -12.0, math.pi / 2, 4.8, 2.0, 1.5)
    view = fit_view([ego, opponent], 180.0, VIEWPORT, 12.0, 45.0)
    assert view.center == pytest.approx((0.0, -6.075))
    px, _ = _pixels(view.pose(), np.array([[0.0, 5.0, 0.0], [0.0, -5.0, 0.0]]))
    assert px[0, 0] > px[1, 0]  # north is to the right


def test_travel_azimuth_puts_the_logged_travel_left_to_right() -> None:
    from catbench.testing import handmade_scenario

    # The ego drives 30 m north-east (30 deg) over the 91 frames; the opponent stands.
    t = np.linspace(0.0, 30.0, 91)
    ego = np.stack([t * math.cos(math.pi / 6), t * math.sin(math.pi / 6), np.full(91, math.pi / 6)], axis=1)
    scenario = handmade_scenario([ego, np.tile([20.0, -5.0, 0.0], (91, 1))])
    s, e = scenario, scenario.sdc
    ok = np.flatnonzero(s.valid[e])
    heading = math.pi / 6
    view = TopDownView((float(s.x[e, ok[0]]), float(s.y[e, ok[0]])), travel_azimuth(scenario), 50.0)
    start = [s.x[e, ok[0]], s.y[e, ok[0]], 0.0]
    ahead = [start[0] + 10 * math.cos(heading), start[1] + 10 * math.sin(heading), 0.0]
    px, _ = _pixels(view.pose(), np.array([start, ahead]))
    # 10 m along the travel is 10 * 400 / 50 = 80 px to the right, on the same row (MuJoCo's camera is float32).
    assert px[1, 0] - px[0, 0] == pytest.approx(80.0, abs=1e-3) and px[1, 1] == pytest.approx(px[0, 1], abs=1e-3)


def test_chase_camera_looks_round_at_an_opponent_behind() -> None:
    # The forward chase pose (lookat 6 m ahead, 24 m away, 30 deg above) stands at x = 6 - 24 cos 30 = -14.78 m,
    # 12.5 m up. The opponent's nearest top corner, 10 m behind the ego at (-7.75, 1, 1.5), is 7.03 m ahead of
    # the camera and 11 m below it: 11.59 m deep, 6.01 m below the optical axis, 0.52 > tan 22.5 = 0.41 below
    # the image's bottom edge. The camera must turn.
    opponent = Box(-10.0, 0.0, 0.0, 4.5, 2.0, 1.5)
    forward = CameraPose((6.0, 0.0, 0.5), 0.0, -30.0, 24.0)
    px, depth = _pixels(forward, opponent.corners3())
    assert depth.min() > 0 and not _inside(px)
    camera = ChaseCamera(VIEWPORT, 24.0, -30.0)
    shot = camera.shot(EGO, opponent)
    assert shot.opponent_in_view
    px, depth = _pixels(shot.pose, np.concatenate([opponent.corners3(), EGO.corners3()]))
    assert depth.min() > 0 and _inside(px)


def test_chase_camera_looks_back_at_an_opponent_far_behind() -> None:
    opponent = Box(-40.0, 0.0, 0.0, 4.5, 2.0, 1.5)
    camera = ChaseCamera(VIEWPORT, 24.0, -30.0)
    shot = camera.shot(EGO, opponent)
    assert abs(camera.turn) > 90 and shot.note == "camera looking back"
    px, depth = _pixels(shot.pose, np.concatenate([opponent.corners3(), EGO.corners3()]))
    assert depth.min() > 0 and _inside(px)


def test_chase_camera_keeps_the_heading_for_an_opponent_ahead() -> None:
    opponent = Box(15.0, 3.5, 0.0, 4.5, 2.0, 1.5)
    camera = ChaseCamera(VIEWPORT, 24.0, -30.0)
    shot = camera.shot(EGO, opponent)
    assert camera.turn == 0.0
    assert shot.pose == CameraPose((6.0, 0.0, 0.5), 0.0, -30.0, 24.0)


def test_chase_camera_follows_an_opponent_overtaking_from_behind() -> None:
    # An opponent coming from 60 m behind in the next lane and passing the ego: in the picture on every frame.
    camera = ChaseCamera(VIEWPORT, 24.0, -30.0)
    turns = []
    for k in range(140):
        ego = Box(1.0 * k, 0.0, 0.0, 4.5, 2.0, 1.5)
        opponent = Box(-60.0 + 2.0 * k, 3.5, 0.0, 4.5, 2.0, 1.5)
        shot = camera.shot(ego, opponent)
        px, depth = _pixels(shot.pose, opponent.corners3())
        assert shot.opponent_in_view and depth.min() > 0 and _inside(px), k
        turns.append(camera.turn)
    assert max(abs(t) for t in turns[:40]) > 90  # it looked back
    assert turns[100] == 0.0  # and ahead again with the opponent 40 m in front


WOMD_REAR_END = "e7951bb8c4dabeb6"
"""A WOMD test scene where CAT (N = 1, seed 0) makes its adversary, 30 m behind the pretrained agent at frame 0,
rear-end it at frame 38 (`bench generation` classifies the contact `rear_end_by_adversary`)."""


def test_womd_rear_end_attack_is_framed_in_both_cameras(womd_bank) -> None:
    # The episode `render --scenario e7951bb8c4dabeb6 --agent pretrained --generator cat1` shows, rebuilt
    # without rendering; the cameras are fed the scene's boxes frame by frame, and MuJoCo's camera checks them.
    import torch

    from catbench.agents import get_agent
    from catbench.bench.realism.fault import classify_contact
    from catbench.bench.runner import run_episode
    from catbench.env.drive import CATDriveEnv
    from catbench.render.episode import EpisodeSpec, episode_traffic
    from catbench.render.marks import agent_box, ego_box

    scenario = womd_bank.load(WOMD_REAR_END)
    agent = get_agent("pretrained")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as render_episode and the benchmark's workers
    try:
        env = CATDriveEnv(womd_bank, split=None, ego_control=agent.ego_control, scenario_ids=[WOMD_REAR_END])
        _, attack = episode_traffic(env, agent, scenario, EpisodeSpec(WOMD_REAR_END, "pretrained", "cat1", 0))
        boxes: list[tuple[Box, Box | None]] = []
        hook = lambda info: boxes.append((ego_box(env.sim, scenario), agent_box(env.sim, scenario, attack.opponent)))  # noqa: E731
        row = run_episode(env, agent, WOMD_REAR_END, attack.seed, attack.override, hook).row
        env.close()
    finally:
        torch.set_num_threads(threads)
    assert row.crashed and row.crashed_with == (str(scenario.track_id[attack.opponent]),)
    ego, opponent = boxes[row.first_crash_frame]
    assert classify_contact(np.array([ego.x, ego.y, ego.yaw]), np.array([opponent.x, opponent.y, opponent.yaw]),
                            1.0) == "rear_end_by_adversary"  # fmt: skip
    e0, o0 = boxes[0]
    assert (o0.x - e0.x) * math.cos(e0.yaw) + (o0.y - e0.y) * math.sin(e0.yaw) < -20.0  # 20 m behind, or more

    chase = ChaseCamera(VIEWPORT, 24.0, -30.0)
    top = FollowCamera(travel_azimuth(scenario), VIEWPORT, 12.0, 40.0)
    for k, (ego, opponent) in enumerate(boxes):
        shot = chase.shot(ego, opponent)
        px, depth = _pixels(shot.pose, opponent.corners3())
        assert shot.opponent_in_view and depth.min() > 0 and _inside(px), f"chase view, frame {k}"
        shot = top.shot(ego, opponent)
        for box in (ego, opponent):
            px, _ = _pixels(shot.pose, box.corners3())
            assert _inside(px), f"top-down view, frame {k}"
            ends = _pixels(shot.pose, np.array([[box.x + s * 0.5 * box.length * math.cos(box.yaw),
                                                 box.y + s * 0.5 * box.length * math.sin(box.yaw), 0.0]
                                                for s in (-1, 1)]))[0]  # fmt: skip
            assert np.linalg.norm(ends[1] - ends[0]) >= 40.0 - 1e-3, f"top-down view, frame {k}"
