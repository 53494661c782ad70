"""A corridor with plants on one side only stops the robot (`one_sided_corridor`), unless the policy was trained for it.

The scans are the simulator's full revolutions along a straight row, 5.6 cm apart (a scan at 0.563
m/s): between two rows, in a field's outer lane (one row per side, the robot a row spacing off their
centre), beside a row missing all along (rows twice the spacing apart), and in a corridor whose left
plants are cut out of a run of scans (a gap). A side may go unseen for `grace_scans` scans; the next
one stops.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from croprl.deploy import STOP, DeployConfigError, RowFollower
from croprl.deploy.corridor import BOUNDS, CorridorCheck, Window
from croprl.rowmap import RowMapConfig
from deploy_support import recording

GRACE = CorridorCheck().grace_scans
SCANS = GRACE + 3


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return recording(tmp_path_factory)


@pytest.fixture(scope="module")
def trained_one_sided(rec, tmp_path_factory):
    """The recording's policy as a policy trained in one-sided corridors would be exported (no croprl world
    trains there yet): its policy.json says one_sided_corridors, signed as an export signs it."""
    import json

    from croprl.deploy.config import config_sha256
    from croprl.learn.export import export_policy

    onnx_path, json_path = export_policy(rec.checkpoint, tmp_path_factory.mktemp("one_sided"))
    body = {k: v for k, v in json.loads(json_path.read_text()).items() if k != "config_sha256"}
    body["one_sided_corridors"] = True
    json_path.write_text(json.dumps({**body, "config_sha256": config_sha256(body)}))
    return onnx_path


def scans_along(shift: float, count: int = SCANS, seed: int = 0, **field):
    """`count` full 16-ring revolutions of one straight default-world field, from x = 3 m forward 0.056 m
    apart, the robot `shift` row spacings to the left of the rows' centre line: (count, P, 3), ring (P,)."""
    import torch

    from croprl.sim import field as F
    from croprl.sim.env import CropRowEnv, EnvConfig
    from croprl.sim.lidar import Lidar
    from croprl.world import make_world

    world = make_world("default", amplitude=0.0, **field)
    env = CropRowEnv(EnvConfig(num_envs=count, world=world, mode="eval", seed=seed, expose_points=False))
    params, seeds = env.params[:1].expand(count, -1), env.seeds[:1].expand(count)  # one field, many poses
    x = 3.0 + 0.056 * torch.arange(count, dtype=torch.float64)
    poses = torch.stack((x, torch.full_like(x, shift * float(params[0, F.ROW_SPACING])), torch.zeros_like(x)), 1)
    lidar = Lidar(replace(world.lidar, rings=tuple(range(len(world.lidar.elevations_deg)))))
    with torch.inference_mode():
        points, _ = lidar.update(params, seeds, poses, torch.arange(count), points=True)
    return points.numpy(), lidar.ring.numpy()


def left_plants(xyz: np.ndarray) -> np.ndarray:
    """(P,) bool: the plant returns left of the robot (not the ground, 0.4 m below the sensor)."""
    with np.errstate(invalid="ignore"):
        return (xyz[:, 1] > 0.05) & (xyz[:, 2] > -0.3)


@pytest.mark.parametrize(
    ("field", "shift", "gap", "stops", "side"),
    [
        ({}, 0.0, 0, None, None),  # the training field's corridor
        ({"row_spacing": 0.55}, 0.0, 0, None, None),
        ({"row_spacing": 0.9, "gap_prob": 0.2, "plant_spacing": 0.35}, 0.0, 0, None, None),  # sparse, gappy
        ({"rows_per_side": 1}, -1.0, 0, range(GRACE, SCANS), "right"),  # the outer lane, plants on the left
        ({"rows_per_side": 1}, 1.0, 0, range(GRACE, SCANS), "left"),  # and on the right
        ({"rows_per_side": 2, "row_spacing": 1.4}, 0.25, 0, range(GRACE, SCANS), "right"),  # a missing row
        ({}, 0.0, GRACE, None, None),  # a gap of `grace_scans` scans on the left drives through
        ({}, 0.0, GRACE + 1, [GRACE], "left"),  # one scan more stops once; plants seen again, it drives on
    ],
)
def test_a_corridor_with_plants_on_one_side_only_stops_after_the_grace(
    rec, trained_one_sided, field, shift, gap, stops, side
):
    points, ring = scans_along(shift, **field)
    follower, trained_for_it = RowFollower(rec.onnx_path), RowFollower(trained_one_sided)
    stopped = []
    for k, xyz in enumerate(points):
        keep = ~left_plants(xyz) if k < gap else np.ones(len(xyz), dtype=bool)
        if follower.step(xyz[keep], ring[keep]) == STOP:
            stopped.append(k)
            assert follower.stop_code == "one_sided_corridor", follower.stop_reason
            assert f"no plant on the {side} of the corridor" in follower.stop_reason
        assert trained_for_it.step(xyz[keep], ring[keep]) != STOP, trained_for_it.stop_reason
        assert trained_for_it.last_report.corridor_cells is None  # off: not even measured
    assert stopped == list(stops or [])
    follower.reset()  # a new run: the grace starts again
    assert follower.step(points[-1], ring) != STOP


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("ahead", 0.0),
        ("ahead", math.nan),
        ("ahead", 3.5),  # longer than the row map
        ("margin", -0.1),
        ("margin", 0.5),  # a 0.6 m field's neighbour row would vanish in it
        ("reach", 2.0),  # wider than the row map
        ("reach", "0.7"),
        ("min_cells", 0),
        ("min_cells", 1.0),
        ("grace_scans", 1.5),
        ("grace_scans", 10**9),  # a side never seen again would never stop the robot
        ("grace_scans", True),
    ],
)
def test_a_corridor_setting_out_of_its_bounds_is_refused_naming_them(name, value):
    with pytest.raises(DeployConfigError) as refused:
        CorridorCheck(**{name: value})
    message = str(refused.value)
    assert message.startswith(f"CorridorCheck.{name}: must be ") and str(BOUNDS[name]) in message, message
    assert repr(value) in message and "\n" not in message


def test_every_corridor_setting_takes_the_ends_of_its_bounds():
    for name, bounds in BOUNDS.items():
        for end in (bounds.low, bounds.high):
            assert getattr(CorridorCheck(**{name: end}), name) == end


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda p: RowFollower(p, require_both_rows="yes"), "require_both_rows must be True or False"),
        (lambda p: RowFollower(p, require_both_rows=1), "require_both_rows must be True or False"),
        # the check is switched off only by the policy's own hashed policy.json, never from outside
        (lambda p: RowFollower(p, require_both_rows=False), "was not trained in corridors bounded on one side"),
        (lambda p: RowFollower(p, corridor={"ahead": 0.8}), "corridor must be a CorridorCheck"),
        (lambda p: RowFollower(p, corridor=CorridorCheck(margin=0.3, reach=0.3)), "between margin and reach"),
        # a row map that starts ahead of the sensor, or is narrower than the check's reach
        (lambda p: Window.of(CorridorCheck(), RowMapConfig(x_min=0.5)), "does not hold the corridor check's window"),
        (lambda p: Window.of(CorridorCheck(), RowMapConfig(y_min=-0.5, y_length=1.0)), "does not hold the corridor"),
    ],
)
def test_a_corridor_check_that_cannot_work_is_refused_before_the_robot_moves(rec, make, says):
    with pytest.raises(DeployConfigError, match=re.escape(says)):
        make(rec.onnx_path)
