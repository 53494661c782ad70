"""Skid-steer robot (SPEC.md "Robot"): motion integration and exact footprint collision tests.

Pose is (x, y, yaw) in the world frame; the footprint is a 0.54 m x 0.32 m rectangle centred on the
pose; a collision is any stalk circle touching it (closed contact: touching counts).
"""

from __future__ import annotations

import math

import pytest
import torch

from croprl.sim import robot as R
from croprl.world.field import FieldConfig
from croprl.world.robot import RobotConfig

DEFAULT = RobotConfig()
CLEAN = RobotConfig(lag=0.0, yaw_gain=1.0, slip=0.0)


def drive(cfg: RobotConfig, omega_cmd: float, seconds: float, dt: float = 0.02, pose=(0.0, 0.0, 0.0)):
    """Integrate a constant command; returns the list of poses (1, 3) and the final lagged yaw rate."""
    pose = torch.tensor([pose], dtype=torch.float64)
    lagged = torch.zeros(1, dtype=torch.float64)
    cmd = torch.full((1,), omega_cmd, dtype=torch.float64)
    poses = [pose]
    for _ in range(round(seconds / dt)):
        pose, lagged = R.integrate(pose, lagged, cmd, cfg, dt)
        poses.append(pose)
    return poses, lagged


# ---------------------------------------------------------------------------------------------
# Motion
# ---------------------------------------------------------------------------------------------


def test_zero_yaw_rate_drives_straight_at_speed():
    """omega = 0: one control step (5 substeps of 0.02 s) moves 0.563 m/s * 0.1 s = 0.0563 m along the heading,
    with the default lag, gain and slip (they all act only through omega)."""
    for cfg in (RobotConfig(), CLEAN):
        poses, _ = drive(cfg, 0.0, 0.1)
        assert len(poses) == 6
        torch.testing.assert_close(poses[-1], torch.tensor([[0.0563, 0.0, 0.0]], dtype=torch.float64))
    heading = math.radians(30)
    poses, _ = drive(CLEAN, 0.0, 0.1, pose=(1.0, 2.0, heading))
    expected = [[1.0 + 0.0563 * math.cos(heading), 2.0 + 0.0563 * math.sin(heading), heading]]
    torch.testing.assert_close(poses[-1], torch.tensor(expected, dtype=torch.float64))


def test_lag_converges_to_yaw_gain_times_command():
    """The yaw-rate loop is a first-order lag (tau = 0.15 s, integrated exactly): after one time constant
    the lagged rate is (1 - 1/e) of the command, after 2 s it has converged, and the robot then turns
    at yaw_gain * omega_cmd = 0.9 rad/s (a skid-steer base turns less than commanded)."""
    cfg = RobotConfig()  # lag 0.15, gain 0.9, slip 0.05
    _, lagged = drive(cfg, 1.0, 0.15, dt=0.01)
    assert lagged.item() == pytest.approx(1.0 - math.exp(-1.0), abs=1e-12)
    poses, lagged = drive(cfg, 1.0, 2.0, dt=0.01)
    assert lagged.item() == pytest.approx(1.0, abs=1e-5)
    yaw_rate = (poses[-1][0, 2] - poses[-2][0, 2]).item() / 0.01
    assert yaw_rate == pytest.approx(0.9, abs=1e-5)
    # the lag costs heading: 0.9 * (2 - tau (1 - e^(-2/tau))) rad instead of 1.8 rad (to the integrator's
    # first-order error in yaw, at most gain * dt / 2)
    expected = 0.9 * (2.0 - 0.15 * (1 - math.exp(-2.0 / 0.15)))
    assert poses[-1][0, 2].item() == pytest.approx(expected, abs=0.9 * 0.01 / 2 + 1e-9)


def test_constant_yaw_rate_traces_a_circle_of_radius_v_over_omega():
    """Lag 0, gain 1, slip 0 and a constant omega (one turn in 12.5 s, about 0.5 rad/s): the robot runs a
    circle of radius v / omega = 1.12 m centred on its left, and after one period it is back at the start."""
    omega, v = 2 * math.pi / 12.5, CLEAN.speed
    radius = v / omega
    poses, _ = drive(CLEAN, omega, 12.5, dt=0.01)
    xy = torch.cat(poses)[:, :2]
    distance = torch.hypot(xy[:, 0], xy[:, 1] - radius)  # centre at (0, v / omega): left of the start
    assert (distance - radius).abs().max() < 1e-5
    assert xy[:, 1].min() > -1e-9 and xy[:, 1].max() == pytest.approx(2 * radius, abs=1e-4)
    assert torch.hypot(*xy[-1]).item() < 1e-4


def test_slip_pushes_outward_of_the_turn():
    """Slip velocity is slip * v * omega to the outside of the turn: turning left (omega > 0) the robot
    ends to the right of (and farther from the turn centre than) the no-slip robot; turning right, left."""
    no_slip, slip = RobotConfig(lag=0.0, yaw_gain=1.0, slip=0.0), RobotConfig(lag=0.0, yaw_gain=1.0, slip=0.05)
    for omega in (1.0, -1.0):
        ref, _ = drive(no_slip, omega, 1.0)
        got, _ = drive(slip, omega, 1.0)
        (x0, y0, yaw0), (x1, y1, yaw1) = ref[-1][0].tolist(), got[-1][0].tolist()
        assert yaw1 == pytest.approx(yaw0)  # slip does not change the heading
        lateral = -math.sin(yaw0) * (x1 - x0) + math.cos(yaw0) * (y1 - y0)  # left of the no-slip robot
        # the slip velocity -slip v omega (robot frame), rotating with the robot for T = 1 s, leaves the robot
        # -slip v omega sin(omega T) / omega to the side of the no-slip one
        assert lateral == pytest.approx(-0.05 * 0.563 * omega * math.sin(omega) / omega, rel=1e-3)
        centre = (0.0, 0.563 / omega)
        assert math.dist((x1, y1), centre) > math.dist((x0, y0), centre)


def test_integrate_is_batched():
    """N robots integrate independently in one call."""
    pose = torch.zeros(3, 3, dtype=torch.float64)
    cmd = torch.tensor([-1.0, 0.0, 1.0], dtype=torch.float64)
    new, lagged = R.integrate(pose, torch.zeros(3, dtype=torch.float64), cmd, CLEAN, 0.02)
    assert new.shape == (3, 3) and torch.equal(lagged, cmd)
    assert new[0, 2] < 0 < new[2, 2] and new[1, 2] == 0
    assert new[0, 1] < 0 < new[2, 1]


# ---------------------------------------------------------------------------------------------
# Collision with stalks
# ---------------------------------------------------------------------------------------------


def stalks(*xyr, present=None) -> dict:
    """A plant dict (1, 1, K) from (x, y, radius) triples, as `field.torch_plants` would give."""
    t = torch.tensor(xyr, dtype=torch.float64).view(1, 1, -1, 3)
    mask = torch.ones(t.shape[:-1], dtype=torch.bool) if present is None else torch.tensor(present).view(1, 1, -1)
    return {"x": t[..., 0], "y": t[..., 1], "radius": t[..., 2], "present": mask}


def hits(pose, plants, cfg=DEFAULT) -> bool:
    return bool(R.footprint_hits_stalks(torch.tensor([pose], dtype=torch.float64), plants, cfg)[0])


def test_stalk_touching_the_side_edge_collides():
    """A stalk whose circle just reaches the left side (y = 0.16) collides; 1 mm clear does not."""
    r = 0.015
    assert hits((0.0, 0.0, 0.0), stalks((0.1, 0.16 + r - 1e-9, r)))
    assert not hits((0.0, 0.0, 0.0), stalks((0.1, 0.16 + r + 0.001, r)))
    # the front edge (x = 0.27) likewise
    assert hits((0.0, 0.0, 0.0), stalks((0.27 + r - 1e-9, -0.05, r)))
    assert not hits((0.0, 0.0, 0.0), stalks((0.27 + r + 0.001, -0.05, r)))


def test_exact_touching_counts_as_collision():
    """Contact is closed: with dyadic numbers (exact in binary) a circle exactly tangent to the side collides."""
    cfg = RobotConfig(length=0.5, width=0.5)  # half extents 0.25
    r = 2.0**-6
    assert hits((0.0, 0.0, 0.0), stalks((0.125, 0.25 + r, r)), cfg)
    assert not hits((0.0, 0.0, 0.0), stalks((0.125, 0.25 + r + 2.0**-20, r)), cfg)


def test_corner_of_a_rotated_footprint():
    """yaw = 30 deg at (5, -0.2): a stalk diagonally off the rotated corner collides when it reaches the
    corner and not when 1 mm clear of it; a stalk touching the unrotated footprint's corner is missed."""
    yaw = math.radians(30)
    pose = (5.0, -0.2, yaw)
    c, s = math.cos(yaw), math.sin(yaw)

    def world(qx, qy):  # robot frame -> world
        return pose[0] + c * qx - s * qy, pose[1] + s * qx + c * qy

    r, hx, hy = 0.02, 0.27, 0.16
    d = 1 / math.sqrt(2)
    near = world(hx + (r - 1e-6) * d, hy + (r - 1e-6) * d)
    far = world(hx + (r + 0.001) * d, hy + (r + 0.001) * d)
    assert hits(pose, stalks((*near, r)))
    assert not hits(pose, stalks((*far, r)))
    # a stalk just off the corner of the footprint at yaw 0 is clear of the rotated footprint
    off_corner = stalks((5.0 + hx + 0.003, -0.2 + hy + 0.003, 0.005))
    assert hits((5.0, -0.2, 0.0), off_corner)
    assert not hits(pose, off_corner)


def test_absent_plants_and_batches():
    """Only present plants collide, and each robot of a batch is tested against its own plants."""
    touching = (0.1, 0.17, 0.015)
    assert not hits((0.0, 0.0, 0.0), stalks(touching, present=[False]))
    plants = {k: torch.cat([v, v]) for k, v in stalks(touching, (3.0, 0.0, 0.01)).items()}
    poses = torch.tensor([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], dtype=torch.float64)
    assert R.footprint_hits_stalks(poses, plants, RobotConfig()).tolist() == [True, False]
    # a stalk fully inside the footprint (the robot was put on top of it) collides too
    assert hits((3.0, 0.0, 0.0), stalks((3.0, 0.0, 0.01)))


# ---------------------------------------------------------------------------------------------
# Collision with leaves (only with leaves_collide)
# ---------------------------------------------------------------------------------------------


def leaf(x0, y0, x1, y1, base=0.25, droop=0.05) -> dict:
    t = torch.tensor([[[x0, y0, x1, y1, base, droop]]], dtype=torch.float64)
    d = {k: t[..., i] for i, k in enumerate(("x0", "y0", "x1", "y1", "base", "droop"))}
    d["present"] = torch.ones(1, 1, dtype=torch.bool)
    return d


def leaf_hits(pose, leaves, cfg=DEFAULT) -> bool:
    return bool(R.footprint_hits_leaves(torch.tensor([pose], dtype=torch.float64), leaves, cfg)[0])


def test_leaf_crossing_the_footprint_hits():
    """A leaf segment crossing the rectangle in plan view, low enough to reach the body, hits."""
    assert leaf_hits((0.0, 0.0, 0.0), leaf(-0.1, 0.4, 0.1, -0.4))
    assert leaf_hits((0.0, 0.0, 0.0), leaf(0.0, 0.1, 0.05, 0.12))  # entirely under the body
    assert leaf_hits((0.0, 0.0, 0.0), leaf(0.2, 0.3, 0.2, 0.15))  # only the tip reaches in


def test_leaf_beside_the_footprint_misses():
    """A leaf beside the robot misses, including one whose bounding box overlaps the rectangle but whose
    segment passes outside the corner (the separating-axis test, not a box test)."""
    assert not leaf_hits((0.0, 0.0, 0.0), leaf(-0.1, 0.2, 0.1, 0.4))
    assert not leaf_hits((0.0, 0.0, 0.0), leaf(0.2, 0.3, 0.4, 0.1))  # x + y = 0.5 > 0.27 + 0.16
    assert leaf_hits((0.0, 0.0, 0.0), leaf(0.2, 0.2, 0.3, 0.1))  # x + y = 0.4 < 0.43: cuts the corner


def test_leaf_above_the_body_misses():
    """A leaf whose lowest point (base - droop at the tip) is above body_height (0.35 m) passes over."""
    crossing = (-0.1, 0.4, 0.1, -0.4)
    assert not leaf_hits((0.0, 0.0, 0.0), leaf(*crossing, base=0.6, droop=0.1))
    assert leaf_hits((0.0, 0.0, 0.0), leaf(*crossing, base=0.4, droop=0.1))


def test_leaf_on_a_rotated_footprint():
    """The leaf test works in the robot frame: a leaf beside the unrotated robot is crossed by the same
    robot turned 90 deg."""
    segment = leaf(-0.05, 0.2, 0.05, 0.2)  # 0.2 m left of the centre: beside, or under the turned body
    assert not leaf_hits((0.0, 0.0, 0.0), segment)
    assert leaf_hits((0.0, 0.0, math.pi / 2), segment)


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"substeps": 4}, "substeps"),
        ({"substeps": 5.5}, "substeps"),
        ({"lag": -0.1}, "lag"),
        ({"speed": 0.0}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"width": -0.32}, "width"),
        ({"length": 0.0}, "length"),
        ({"omega_max": 0.0}, "omega_max"),
        ({"yaw_gain": -1.0}, "yaw_gain"),
        ({"slip": -0.05}, "slip"),
        ({"control_dt": 0.0}, "control_dt"),
    ],
)
def test_invalid_robot_config_raises_naming_the_field(kwargs, name):
    """An impossible robot is refused at construction, and the message says which field is wrong."""
    with pytest.raises(ValueError, match=name):
        RobotConfig(**kwargs)


@pytest.mark.parametrize(
    "field",
    [FieldConfig(), FieldConfig(frequency=2.6, row_spacing=0.55), FieldConfig(amplitude=0.0, row_spacing=0.9)],
)
def test_the_rows_a_contact_test_leaves_out_hold_no_plant_it_could_touch(field):
    """nearby_plants reads only the rows that can reach the robot: the contact test says what a test
    against every plant of every row near it says, in the corridor, off centre and between the rows."""
    from croprl.sim import field as F

    n = 3000
    g = torch.Generator().manual_seed(7)
    params = F.sample_params([field], torch.arange(n), g)
    seeds = F.sample_seeds([field], torch.arange(n), g)
    x = 5.0 + 10.0 * torch.rand(n, generator=g, dtype=torch.float64)
    lateral = (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * 1.5 * params[:, F.ROW_SPACING]
    yaw = (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * 1.0
    pose = torch.stack((x, F.centre_y(params, x) + lateral, yaw), dim=1)
    leaves = int(field.leaves_per_plant)
    assert R.touching(pose, *R.nearby_plants(params, seeds, pose, DEFAULT.half_diagonal + 0.05, leaves), DEFAULT).any()
    # every row of the field and every plant within 2 m along it: nothing left out by construction
    rows = torch.arange(-field.rows_per_side, field.rows_per_side).expand(n, -1)
    i_lo = torch.floor((x - 2.0) / params[:, F.PLANT_SPACING]).long()
    index = (i_lo[:, None, None] + torch.arange(int(4.0 / field.plant_spacing) + 2)).expand(-1, rows.shape[1], -1)
    plants = F.torch_plants(params, seeds, rows, index)
    every = R.touching(pose, plants, F.torch_leaves(params, plants, leaves), DEFAULT)
    near = R.touching(pose, *R.nearby_plants(params, seeds, pose, DEFAULT.half_diagonal + 0.05, leaves), DEFAULT)
    assert torch.equal(near, every), f"{int((near != every).sum())} of {n} poses disagree"
