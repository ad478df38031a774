"""The kinematic bicycle against analytic kinematics."""

import math

import pytest

from catbench.sim.dynamics import BicycleConfig, BicycleState, command, step_bicycle

CFG = BicycleConfig()
DT = 0.02


def drive(state, steer, accel, seconds, wheelbase=2.8):
    for _ in range(round(seconds / DT)):
        step_bicycle(state, steer, accel, wheelbase, DT, CFG)
    return state


def test_straight_acceleration_from_rest():
    state = drive(BicycleState(1.0, 2.0, 0.0, 0.0), 0.0, 3.5, 4.0)
    assert state.speed == pytest.approx(3.5 * 4.0)
    assert state.x == pytest.approx(1.0 + 0.5 * 3.5 * 4.0**2)  # s = a t^2 / 2, exact for constant acceleration
    assert state.y == pytest.approx(2.0)


def test_straight_along_heading():
    state = drive(BicycleState(0.0, 0.0, math.radians(120), 10.0), 0.0, 0.0, 2.0)
    assert (state.x, state.y) == pytest.approx((20 * math.cos(math.radians(120)), 20 * math.sin(math.radians(120))))


def test_constant_steer_circle():
    wheelbase, steer, speed = 2.8, math.radians(20), 6.0
    radius = wheelbase / math.tan(steer)
    state = BicycleState(0.0, 0.0, 0.0, speed)
    # Rear axle (half a wheelbase behind the centre) circles about (rear_x0, radius); the centre about the same point.
    centre = (-0.5 * wheelbase, radius)
    for _ in range(400):
        step_bicycle(state, steer, 0.0, wheelbase, DT, CFG)
        rear = (state.x - 0.5 * wheelbase * math.cos(state.yaw), state.y - 0.5 * wheelbase * math.sin(state.yaw))
        assert math.dist(rear, centre) == pytest.approx(radius, abs=1e-9)
        assert math.dist((state.x, state.y), centre) == pytest.approx(math.hypot(radius, 0.5 * wheelbase), abs=1e-9)
    assert state.yaw_rate == pytest.approx(speed / radius)
    # Heading after 8 s: speed * t / radius.
    expected = (speed * 8.0 / radius + math.pi) % (2 * math.pi) - math.pi
    assert state.yaw == pytest.approx(expected, abs=1e-9)


def test_clamps():
    fast = drive(BicycleState(0.0, 0.0, 0.0, 34.0), 0.0, 3.5, 2.0)
    assert fast.speed == CFG.max_speed
    stopped = drive(BicycleState(0.0, 0.0, 0.0, 4.0), 0.0, -8.0, 2.0)
    assert stopped.speed == 0.0
    # Braking from 4 m/s at 8 m/s^2 stops after v^2 / 2a = 1 m (up to one substep of the trapezoid).
    assert stopped.x == pytest.approx(1.0, abs=0.01)
    assert command(5.0, -5.0, CFG) == (CFG.max_steer, -CFG.max_brake)
    assert command(-1.0, 1.0, CFG) == (-CFG.max_steer, CFG.max_accel)
    assert command(0.5, 0.5, CFG) == pytest.approx((0.5 * math.radians(40), 1.75))
    assert command(0.0, -0.25, CFG) == (0.0, -2.0)
