"""The controller interface and the geometric row follower."""

import math
from dataclasses import replace

import pytest
import torch

from croprl.controllers import Controller, Observation, make_controller
from croprl.controllers.geometric import GeometricConfig, GeometricRowFollower
from croprl.evaluate.protocol import evaluate_fields
from croprl.world import make_world

RINGS_DEG = (-3.0, -1.0, 1.0, 3.0)  # the middle four VLP-16 rings


def column(x: float, y: float, leaf: bool = False) -> list:
    """One azimuth column, ring by ring: a stalk returns on every ring, a leaf blade on one only."""
    reach = math.hypot(x, y)
    z = [reach * math.tan(math.radians(e)) for e in RINGS_DEG]
    return [(x, y, zk) if not leaf or k == 1 else (math.nan,) * 3 for k, zk in enumerate(z)]


def synthetic_scan(angle: float, offset: float = 0.0, spacing: float = 0.70, step: float = 0.05, gap=None, leaves=()):
    """Returns on two straight rows at `angle` (rad) to the robot, the corridor centre `offset` m to the
    left, in the VLP-16's column-major layout; `leaves` adds one-ring returns at (x, y)."""
    points = []
    for side in (+1, -1):
        for k in range(int(2.5 / step)):
            s = 0.2 + k * step  # along the row
            if gap is not None and gap[0] <= s <= gap[1]:
                continue
            x = s * math.cos(angle) - (offset + side * spacing / 2) * math.sin(angle)
            y = s * math.sin(angle) + (offset + side * spacing / 2) * math.cos(angle)
            points += column(x, y)
    for x, y in leaves:
        points += column(x, y, leaf=True)
    return torch.tensor(points, dtype=torch.float32)[None]


def observe(points: torch.Tensor) -> Observation:
    return Observation(policy=None, row_maps=None, points=points, ring=None, dt=0.1)


def test_built_in_controllers_satisfy_the_interface():
    controller = make_controller("geometric", make_world("default"))
    assert isinstance(controller, Controller)
    assert controller.needs_points
    with pytest.raises(ValueError, match="unknown controller 'magic'"):
        make_controller("magic", make_world("default"))
    with pytest.raises(ValueError, match="GeometricConfig.law"):
        GeometricConfig(law="magic")
    with pytest.raises(ValueError, match="x_min < x_max"):
        GeometricConfig(x_min=2.0, x_max=1.0)


@pytest.mark.parametrize("angle_deg", [-4.0, 0.0, 3.0])
def test_heading_and_offset_from_a_synthetic_scan(angle_deg):
    controller = GeometricRowFollower(GeometricConfig(), make_world("clean"))
    controller.reset(1, "cpu")
    scan = synthetic_scan(math.radians(angle_deg), offset=0.04)
    controller(observe(scan))
    d = controller.diagnostics
    assert bool(d["found_left"]) and bool(d["found_right"])
    assert math.degrees(float(d["heading_error"])) == pytest.approx(angle_deg, abs=0.3)
    assert float(d["lateral_offset"]) == pytest.approx(0.04 / math.cos(math.radians(angle_deg)), abs=0.01)


def test_steers_toward_the_corridor_centre():
    controller = GeometricRowFollower(GeometricConfig(), make_world("clean"))
    controller.reset(2, "cpu")
    scans = torch.cat((synthetic_scan(0.0, offset=0.08), synthetic_scan(0.0, offset=-0.08)))
    action = controller(observe(scans))
    assert action.shape == (2, 1)
    assert action[0, 0] > 0 > action[1, 0]  # centre to the left: turn left (omega > 0)
    assert bool((action.abs() <= 1).all())


def test_holds_its_estimate_through_a_gap_then_gives_up():
    world = make_world("clean")
    controller = GeometricRowFollower(GeometricConfig(hold_time=0.3), world)
    controller.reset(1, "cpu")
    for _ in range(3):
        controller(observe(synthetic_scan(0.0, offset=0.05)))
    empty = torch.full((1, 12, 3), float("nan"))
    controller(observe(empty))
    d = controller.diagnostics
    assert not bool(d["found_left"] | d["found_right"]) and not bool(d["lost"])
    assert float(d["lateral_offset"]) == pytest.approx(0.05, abs=0.02)  # held, moved by odometry
    for _ in range(3):
        action = controller(observe(empty))
    assert bool(controller.diagnostics["lost"]) and float(action) == 0.0  # lost: straight, and says so
    controller(observe(synthetic_scan(0.0)))
    assert not bool(controller.diagnostics["lost"])


def test_one_row_missing_is_inferred_from_the_other():
    controller = GeometricRowFollower(GeometricConfig(), make_world("clean"))
    controller.reset(1, "cpu")
    scan = synthetic_scan(0.0, offset=0.03)
    left_only = scan[:, scan[0, :, 1] > 0].reshape(1, -1, 3)
    controller(observe(left_only))
    d = controller.diagnostics
    assert bool(d["found_left"]) and not bool(d["found_right"])
    assert float(d["lateral_offset"]) == pytest.approx(0.03, abs=0.01)


def test_leaf_blades_in_the_corridor_do_not_move_the_estimate():
    controller = GeometricRowFollower(GeometricConfig(), make_world("clean"))
    controller.reset(1, "cpu")
    leaves = [(0.4 + 0.1 * k, 0.2) for k in range(10)]  # a wall of one-ring returns 0.15 m inside the left row
    controller(observe(synthetic_scan(0.0, leaves=leaves)))
    assert float(controller.diagnostics["lateral_offset"]) == pytest.approx(0.0, abs=0.01)


def test_drives_straight_rows_and_gaps_in_the_default_world():
    """Small start offsets, 30 m of straight row, and a field with a third of its plants missing."""
    world = make_world("default")
    controller = make_controller("geometric", world)
    straight = replace(world.field, amplitude=0.0)
    fields = {"straight": straight, "gaps": replace(straight, gap_prob=0.3)}
    out = evaluate_fields(controller, world, fields, trials=4, length=30.0, seed=3)
    for name in fields:
        assert out[name]["summary"]["success"]["mean"] == 1.0, name
        assert out[name]["summary"]["rms_lateral"]["mean"] < 0.05, name


def test_a_scan_cast_only_as_far_as_the_controller_reads_is_the_same_where_it_reads():
    from croprl.evaluate.protocol import _sensor_for
    from croprl.sim.env import CropRowEnv, EnvConfig

    world = make_world("default")
    controller = make_controller("geometric", world)
    short = _sensor_for(controller, world)
    assert short.lidar.max_range < 5.0 <= controller.points_range + 1.5
    envs = [CropRowEnv(EnvConfig(num_envs=3, world=w, mode="eval", expose_points=True, seed=5)) for w in (world, short)]
    for env in envs:
        env.step(torch.zeros(3, 1))
    assert torch.equal(envs[0].history, envs[1].history)  # the row maps the policy would see
    full, cut = envs[0].last_points, envs[1].last_points
    reach = torch.linalg.vector_norm(full, dim=-1)
    read = reach < controller.points_range
    assert torch.equal(full[read], cut[read])
    assert torch.isnan(cut[reach > short.lidar.max_range + 0.05]).all()


def test_a_held_line_averages_noisy_scans_and_gives_way_to_persistent_evidence():
    world = make_world("clean")
    spread = {}
    for gain in (1.0, 0.5):
        controller = GeometricRowFollower(GeometricConfig(update_gain=gain), world)
        controller.reset(1, "cpu")
        offsets = []
        for k in range(8):  # scans whose rows seem to jump +-3 cm about the true centre
            controller(observe(synthetic_scan(0.0, offset=0.03 * (-1) ** k)))
            offsets.append(float(controller.diagnostics["lateral_offset"]))
        spread[gain] = max(offsets[2:]) - min(offsets[2:])
    assert spread[0.5] < 0.6 * spread[1.0]
    # a fit that turns the line by more than max_jump is rejected... until it has persisted for
    # max_rejections scans: then the held line is what is wrong
    controller = GeometricRowFollower(GeometricConfig(update_gain=1.0, max_rejections=3), world)
    controller.reset(1, "cpu")
    controller(observe(synthetic_scan(0.0)))
    seen = []
    for _ in range(4):
        controller(observe(synthetic_scan(0.3)))  # 0.31 m off the held line 1 m ahead
        seen.append(float(controller.diagnostics["heading_error"]))
    assert seen[:3] == pytest.approx([0.0] * 3, abs=0.01) and seen[3] == pytest.approx(0.3, abs=0.01)
    with pytest.raises(ValueError, match="update_gain"):
        GeometricConfig(update_gain=0.0)


# ---------------------------------------------------------------------------------------------
# The oracle: a privileged reference, not a deployable controller
# ---------------------------------------------------------------------------------------------


def test_the_oracle_drives_a_curve_the_robot_can_drive_and_says_it_is_not_deployable():
    world = make_world("default")
    oracle = make_controller("oracle", world)
    assert oracle.needs_truth and not oracle.deployable
    fields = {"tight": replace(world.field, frequency=2.6), "narrow": replace(world.field, row_spacing=0.6)}
    out = evaluate_fields(oracle, world, fields, trials=3, length=8.0, seed=1)
    for name, result in out.items():
        assert result["summary"]["success"]["mean"] == 1.0, name


def test_the_oracle_refuses_to_run_without_the_true_state():
    oracle = make_controller("oracle", make_world("default"))
    oracle.reset(1, "cpu")
    with pytest.raises(ValueError, match="true state"):
        oracle(Observation(policy=None, row_maps=None, points=None, ring=None, dt=0.1))
