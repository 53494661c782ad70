"""The MuJoCo world is croprl's field: the same plants, where the field says, as MuJoCo geoms."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from croprl.sim import field as F
from croprl.world import make_world

mujoco = pytest.importorskip("mujoco")

from croprl.controllers import make_controller  # noqa: E402
from croprl.evaluate.protocol import evaluate_fields  # noqa: E402
from croprl.sim.physics.mujoco.geometry import LEAF_THICKNESS, field_world_xml, leaf_boxes  # noqa: E402
from croprl.sim.physics.mujoco.model import RobotModelConfig  # noqa: E402
from croprl.sim.physics.mujoco.require import require_mujoco  # noqa: E402
from croprl.sim.physics.mujoco.servo import ServoConfig  # noqa: E402
from croprl.sim.physics.mujoco.vehicle import RobotTemplate  # noqa: E402
from croprl.world.field import FieldConfig  # noqa: E402

SEED = 987654321


def one_field(**overrides) -> torch.Tensor:
    cfg = FieldConfig(row_length=6.0, **overrides)
    return F.sample_params([cfg], torch.arange(1), torch.Generator().manual_seed(3))


def geoms(model, prefix: str) -> list[int]:
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    return [g for g, name in enumerate(names) if name and name.startswith(prefix)]


def test_field_world_has_the_fields_stalks_at_their_positions_and_radii():
    params = one_field()
    model = mujoco.MjModel.from_xml_string(field_world_xml(params[0], SEED, 0.0, 6.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    truth = F.plants_in_box(params, torch.tensor([SEED]), 0.0, 6.0)
    stalks = geoms(model, "stalk")
    # 6 rows x 25 plants (0, 0.25, ..., 6.0 m)
    assert len(stalks) == len(truth["x"]) == 150
    assert (model.geom_type[stalks] == mujoco.mjtGeom.mjGEOM_CYLINDER).all()
    np.testing.assert_array_equal(data.geom_xpos[stalks, 0], truth["x"].numpy())
    np.testing.assert_array_equal(data.geom_xpos[stalks, 1], truth["y"].numpy())
    np.testing.assert_array_equal(model.geom_size[stalks, 0], truth["radius"].numpy())
    # a cylinder standing on the ground, as tall as the stalk
    np.testing.assert_allclose(data.geom_xpos[stalks, 2] + model.geom_size[stalks, 1], truth["height"].numpy())
    np.testing.assert_allclose(data.geom_xpos[stalks, 2] - model.geom_size[stalks, 1], 0.0, atol=1e-12)
    assert len(geoms(model, "leaf")) == 4 * 150


def test_a_leaf_box_spans_the_leafs_outline():
    """Box corners on its centre plane: the leaf's ends at mid-width; a vertical cut is `width` tall."""
    leaf = {"x0": 1.0, "y0": 0.3, "x1": 1.2, "y1": 0.4, "base": 0.8, "droop": 0.1, "width": 0.04}
    centre, half, quat = leaf_boxes(*leaf.values())
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    axis = rot.reshape(3, 3)[:, 0]  # the box's long axis in the world
    ends = centre + np.outer([-1, 1], axis * half[0])
    mid_width = leaf["width"] / 2
    np.testing.assert_allclose(ends[0], [1.0, 0.3, 0.8 + mid_width], atol=1e-12)
    np.testing.assert_allclose(ends[1], [1.2, 0.4, 0.7 + mid_width], atol=1e-12)
    assert half[1] == LEAF_THICKNESS / 2
    theta = np.arctan2(leaf["droop"], np.hypot(0.2, 0.1))
    assert 2 * half[2] / np.cos(theta) == pytest.approx(leaf["width"])


def test_the_pool_puts_live_stalks_where_the_plants_are():
    """Evaluation moves mocap stalks onto the plants near the robot: MuJoCo sees them there, sized."""
    robot = RobotTemplate(RobotModelConfig(), ServoConfig(), stalks=4).robot()
    robot.place((0.0, 0.0, 0.0), 0.0)
    x, y = np.array([0.5, 1.0]), np.array([0.35, -0.35])
    radius, height = np.array([0.011, 0.019]), np.array([1.2, 1.9])
    robot.set_stalks(x, y, radius, height)
    mujoco.mj_forward(robot.model, robot.data)
    g = robot.t.stalk_geoms
    np.testing.assert_allclose(robot.data.geom_xpos[g[:2]], np.stack((x, y, height / 2), 1))
    np.testing.assert_allclose(robot.model.geom_size[g[:2], :2], np.stack((radius, height / 2), 1))
    assert (robot.data.geom_xpos[g[2:], 2] < -10).all()  # the unused slots wait far below the ground
    with pytest.raises(ValueError, match="pool holds 4"):
        robot.set_stalks(*(np.zeros(5) for _ in range(4)))


def test_the_robot_weighs_15_kg():
    template = RobotTemplate(RobotModelConfig(), ServoConfig(), stalks=0)
    assert template.model.body_subtreemass[1] == pytest.approx(15.0)


def test_bad_configs_say_what_is_wrong():
    with pytest.raises(ValueError, match="RobotModelConfig.friction"):
        RobotModelConfig(friction=-1.0)
    with pytest.raises(ValueError, match="inside the footprint"):
        RobotModelConfig(track=0.4)
    with pytest.raises(ValueError, match="ServoConfig.ki"):
        ServoConfig(ki=float("nan"))
    with pytest.raises(ValueError, match="must divide"):
        RobotTemplate(RobotModelConfig(), ServoConfig(rate=300.0), stalks=0)


def test_without_mujoco_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # what an absent package looks like to import
    with pytest.raises(ImportError, match=r"pip install 'croprl\[mujoco\]'"):
        require_mujoco()
    with pytest.raises(ImportError, match=r"croprl\[mujoco\]"):  # before any work
        evaluate_fields(make_controller("geometric", make_world()), make_world(), {"field": FieldConfig()},
                        physics="mujoco")
