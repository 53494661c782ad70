"""Per-environment worlds: a robot number given as a (min, max) range is drawn for each environment at
every reset and held as a batched tensor; each robot then drives by its own numbers."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from croprl.sim import robot as R
from croprl.sim.env import CropRowEnv
from croprl.world import make_world
from croprl.world.robot import LAG, OMEGA_MAX, PER_ENV, SPEED, RobotConfig

RANGES = {"speed": (0.4, 0.7), "omega_max": (1.0, 1.5), "lag": (0.05, 0.3), "yaw_gain": (0.8, 1.0), "slip": (0.0, 0.1)}


def ranged_world(**robot):
    world = make_world("clean", amplitude=0.0)
    world.robot = replace(world.robot, **robot)
    return world


def test_each_environment_draws_its_own_robot_within_the_ranges_at_every_reset():
    env = CropRowEnv(num_envs=64, world=ranged_world(**RANGES), seed=3)
    first = env.robots.clone()
    for name, (lo, hi) in RANGES.items():
        column = first[:, PER_ENV.index(name)]
        assert (column >= lo).all() and (column <= hi).all() and column.std() > 0.1 * (hi - lo), name
    env.reset()
    assert not torch.equal(env.robots, first)  # a new episode, a new robot
    again = CropRowEnv(num_envs=64, world=ranged_world(**RANGES), seed=3)
    assert torch.equal(again.robots, first)  # a seed fixes the draws


def test_a_range_changes_the_robots_drawn_not_the_fields_or_starts():
    fixed = CropRowEnv(num_envs=16, world=ranged_world(), seed=5)
    ranged = CropRowEnv(num_envs=16, world=ranged_world(lag=(0.05, 0.3)), seed=5)
    assert torch.equal(fixed.params, ranged.params) and torch.equal(fixed.seeds, ranged.seeds)
    assert torch.equal(fixed.pose, ranged.pose)
    assert (fixed.robots[:, LAG] == 0.1).all() and ranged.robots[:, LAG].std() > 0


def test_each_robot_drives_at_its_own_speed_and_turns_by_its_own_omega_max():
    world = ranged_world(speed=(0.4, 0.7), omega_max=(1.0, 1.5), lag=0.0, yaw_gain=1.0, slip=0.0)
    env = CropRowEnv(num_envs=8, world=world, seed=0)
    speed, omega_max = env.robots[:, SPEED].clone(), env.robots[:, OMEGA_MAX].clone()
    x0, yaw0 = env.pose[:, 0].clone(), env.pose[:, 2].clone()
    torch.testing.assert_close(env.commanded_omega(torch.ones(8, 1)), omega_max)
    env.step(torch.full((8, 1), 0.01))  # almost straight: the distance is speed * dt
    torch.testing.assert_close(env.pose[:, 0] - x0, speed * 0.1, atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(env.pose[:, 2] - yaw0, 0.01 * omega_max * 0.1, atol=1e-9, rtol=1e-9)


def test_a_fixed_robot_is_the_config_itself_and_its_nominal_robot_is_the_middle_of_each_range():
    assert (CropRowEnv(num_envs=4, world=ranged_world(), seed=0).robots[:, LAG] == 0.1).all()
    nominal = RobotConfig(**RANGES).nominal()
    assert nominal.speed == pytest.approx(0.55) and nominal.lag == pytest.approx(0.175)


@pytest.mark.parametrize(
    "value, message", [((0.3, 0.1), "min 0.3 > max 0.1"), ((-0.1, 0.2), ">= 0"), ((0.1, 0.2, 0.3), "(min, max)")]
)
def test_a_bad_range_is_refused_naming_the_number(value, message):
    with pytest.raises(ValueError, match="RobotConfig.lag"):
        RobotConfig(lag=value)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RobotConfig(lag=value)


def test_the_integration_of_a_config_and_of_its_batched_numbers_agree():
    pose = torch.tensor([[0.0, 0.0, 0.1]] * 3, dtype=torch.float64)
    cmd = torch.tensor([0.5, -0.3, 1.0], dtype=torch.float64)
    cfg = RobotConfig()
    a = R.integrate(pose, torch.zeros(3, dtype=torch.float64), cmd, cfg, 0.02)
    b = R.integrate(pose, torch.zeros(3, dtype=torch.float64), cmd, R.robot_params(cfg, 3), 0.02)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


SENSOR_RANGES = {"mount_height": (0.35, 0.45), "range_noise_std": (0.0, 0.03), "dropout_prob": (0.0, 0.1)}
TILTED_MOUNT = {**SENSOR_RANGES, "mount_roll_deg": (-3.0, 3.0), "mount_pitch_deg": (-3.0, 3.0)}


def sensor_world(**lidar):
    world = make_world("default", amplitude=0.0)
    world.lidar = replace(world.lidar, **lidar)
    return world


@pytest.mark.parametrize(
    "ranges, max_range", [(SENSOR_RANGES, 100.0), (TILTED_MOUNT, 5.0)], ids=["level-mount", "tilted-mount"]
)
def test_each_environment_draws_its_own_sensor_and_both_casters_agree_bit_for_bit(ranges, max_range):
    """Each robot's own sensor numbers, its mount's roll and pitch among them, within their ranges;
    both casters scan them alike. (A tilted mount at 5 m: the dense PyTorch full scan of tilted
    rays at 100 m takes minutes on a CPU.)"""
    from croprl.world.lidar import PER_ENV

    world = sensor_world(max_range=max_range, **ranges)
    envs = {
        backend: CropRowEnv(num_envs=6, world=world, seed=2, lidar_backend=backend, expose_points=True)
        for backend in ("numba", "torch")
    }
    sensors = envs["numba"].sensors
    for name, (lo, hi) in ranges.items():
        column = sensors[:, PER_ENV.index(name)]
        assert (column >= lo).all() and (column <= hi).all() and column.std() > 0, name
    for _ in range(3):
        out = {b: env.step(torch.zeros(6, 1)) for b, env in envs.items()}
        assert torch.equal(out["numba"][0]["policy"], out["torch"][0]["policy"])
        assert torch.equal(envs["numba"].last_points.isnan(), envs["torch"].last_points.isnan())
        finite = ~envs["numba"].last_points.isnan()
        assert torch.equal(envs["numba"].last_points[finite], envs["torch"].last_points[finite])


def test_a_higher_mount_sees_the_ground_farther_away():
    """The lowest returned ring (-3 deg) meets the ground at mount_height / tan(3 deg): each robot's own."""
    import math

    world = sensor_world(mount_height=(0.3, 0.5), range_noise_std=0.0, dropout_prob=0.0)
    world.field = replace(world.field, leaves_per_plant=0, row_spacing=2.0)  # nothing but ground ahead
    env = CropRowEnv(num_envs=4, world=world, seed=0, expose_points=True, mode="eval")
    points = env.last_points.reshape(4, -1, 4, 3)[:, 0, 0]  # column 0 (straight ahead), ring 6 (-3 deg)
    expected = env.sensors[:, 0] / math.tan(math.radians(3.0))
    torch.testing.assert_close(points[:, 0].double(), expected, atol=2e-4, rtol=1e-5)
