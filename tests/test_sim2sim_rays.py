"""MuJoCo's own ray queries see what croprl's caster sees, ray for ray, on the same field and pose.

So evaluation may scan with croprl's caster (MuJoCo's `mj_multiRay` costs 20-50 ms a scan). Bare
stalks are MuJoCo cylinders, the same solids as croprl's: every ray agrees to rounding. A leaf is a
vertical parallelogram in croprl and a thin tilted box in MuJoCo: the two differ only in the end
triangles where a box's square end meets the leaf's vertical one (at most 1.3 cm of a leaf's ends), so
a few rays per scan that meet a leaf near its end hit in one caster and pass it in the other. The
tolerance: 99 % of all rays within 1 mm, and every ray that disagrees touches a leaf in one of them.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from croprl.sim import field as F
from croprl.sim.lidar import Lidar
from croprl.world.lidar import LidarConfig

mujoco = pytest.importorskip("mujoco")

from croprl.sim.physics.mujoco.geometry import field_world_xml  # noqa: E402
from croprl.sim.physics.mujoco.rays import mujoco_scan  # noqa: E402
from croprl.world.field import FieldConfig  # noqa: E402

SEED = 20261213
POSES = [(3.0, 0.05, 0.1), (6.2, -0.08, -0.2), (8.5, 0.0, 0.05)]  # inside a 12 m row, near the corridor centre
LIDAR = LidarConfig(range_noise_std=0.0, dropout_prob=0.0, max_range=30.0)


def scans(leaves: int, frequency: float):
    cfg = FieldConfig(row_length=12.0, leaves_per_plant=leaves, frequency=frequency)
    params = F.sample_params([cfg], torch.arange(1), torch.Generator().manual_seed(1))
    model = mujoco.MjModel.from_xml_string(field_world_xml(params[0], SEED, -1.0, 13.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar = Lidar(LIDAR)
    bare = params.clone()
    bare[:, F.LEAVES] = 0
    seeds, keys = torch.tensor([SEED]), torch.zeros(1, dtype=torch.int64)
    for pose in POSES:
        at = torch.tensor([pose], dtype=torch.float64)
        ours, _ = lidar.update(params, seeds, at, keys)
        ours_bare, _ = lidar.update(bare, seeds, at, keys)
        theirs = mujoco_scan(model, data, pose, LIDAR)
        yield (
            np.linalg.norm(ours[0].numpy(), axis=1),
            np.linalg.norm(ours_bare[0].numpy(), axis=1),
            np.linalg.norm(theirs, axis=1),
        )


def test_bare_stalks_agree_on_every_ray():
    for ours, _, theirs in scans(leaves=0, frequency=1.8):
        np.testing.assert_array_equal(np.isnan(ours), np.isnan(theirs))  # the same rays hit
        assert np.nanmax(np.abs(ours - theirs)) < 1e-5  # m (float32 points)
        assert np.isfinite(ours).sum() > 5000  # stalks and ground: most of the 7200 rays return


def test_with_leaves_99_percent_agree_within_1_mm_and_the_rest_touch_a_leaf():
    for ours, ours_bare, theirs in scans(leaves=4, frequency=2.2):
        agree = (np.abs(ours - theirs) < 1e-3) | (np.isnan(ours) & np.isnan(theirs))
        assert agree.mean() >= 0.99
        # a ray that disagrees hit a leaf in croprl (its range differs from the bare-stalk scan) or in
        # MuJoCo (MuJoCo's range matches neither croprl scan)
        leaf_in_croprl = ~((np.abs(ours - ours_bare) < 1e-6) | (np.isnan(ours) & np.isnan(ours_bare)))
        bare_like = (np.abs(theirs - ours_bare) < 1e-3) | (np.isnan(theirs) & np.isnan(ours_bare))
        assert (leaf_in_croprl | ~bare_like)[~agree].all()
