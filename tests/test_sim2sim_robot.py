"""The MuJoCo robot drives like a robot: straight when told, it turns as commanded through its
embedded servo, and it collides when it touches a stalk (MuJoCo's contacts, not croprl's test)."""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from croprl.sim.physics.mujoco.model import RobotModelConfig  # noqa: E402
from croprl.sim.physics.mujoco.servo import ServoConfig  # noqa: E402
from croprl.sim.physics.mujoco.turning import measure_turn  # noqa: E402
from croprl.sim.physics.mujoco.vehicle import RobotTemplate  # noqa: E402
from croprl.world.robot import RobotConfig  # noqa: E402

SPEED = RobotConfig().speed
MODEL = RobotModelConfig()


def robot(stalks: int = 2, pose=(0.0, 0.0, 0.0)):
    r = RobotTemplate(MODEL, ServoConfig(), stalks=stalks).robot()
    r.place(pose, SPEED)
    return r


def test_omega_zero_drives_straight_at_speed():
    r = robot(pose=(0.0, 0.0, 0.3))
    for _ in range(100):  # 10 s
        assert not r.drive(SPEED, 0.0, 0.1)
    x, y, yaw = r.pose
    along = x * math.cos(0.3) + y * math.sin(0.3)
    across = -x * math.sin(0.3) + y * math.cos(0.3)
    assert along == pytest.approx(10 * SPEED, rel=0.01)  # the speed loop holds 0.563 m/s
    assert abs(across) < 0.005  # m sideways after 5.6 m
    assert abs(yaw - 0.3) < 0.002  # rad
    assert r.path_length == pytest.approx(along, rel=1e-3)


def test_a_stalk_against_the_front_is_a_collision_and_the_robot_stops_there():
    r = robot()
    # a 15 mm stalk whose surface is 2 mm ahead of the front face, on the centre line
    r.set_stalks(np.array([0.27 + 0.015 + 0.002]), np.array([0.0]), np.array([0.015]), np.array([1.5]))
    assert r.drive(SPEED, 0.0, 0.1)
    x, _, _ = r.pose
    assert 0.001 < x < 0.006  # it touched after ~2 mm of travel: within one 1 mm MuJoCo step


def test_a_stalk_beside_the_footprint_is_no_collision():
    r = robot()
    # 5 mm clear of the left side, alongside the whole body: driving straight past it must not touch
    r.set_stalks(np.array([0.3]), np.array([0.16 + 0.015 + 0.005]), np.array([0.015]), np.array([1.5]))
    for _ in range(10):
        assert not r.drive(SPEED, 0.0, 0.1)
    # turning towards one beside the front corner does
    r.place((0.0, 0.0, 0.0), SPEED)
    r.set_stalks(np.array([0.25]), np.array([0.16 + 0.015 + 0.005]), np.array([0.015]), np.array([1.5]))
    assert any(r.drive(SPEED, 1.2, 0.1) for _ in range(5))


def test_the_embedded_servo_tracks_the_commanded_yaw_rate_where_open_loop_does_not():
    closed = measure_turn(0.6, SPEED, closed_loop=True, settle=1.5, window=1.0)
    opened = measure_turn(0.6, SPEED, closed_loop=False, settle=1.5, window=1.0)
    assert closed.ratio == pytest.approx(1.0, abs=0.05)
    assert closed.lag < 0.15  # s to 63 %: the PI loop is faster than croprl's default lag
    assert closed.speed == pytest.approx(SPEED, rel=0.03)
    assert opened.ratio < 0.6  # skid-steer scrub: why the servo exists
    assert 0 < closed.slip < 0.1  # s: it slides outward of the turn, as croprl's slip model says
