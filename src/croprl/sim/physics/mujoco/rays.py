"""A VLP-16 scan by MuJoCo's own ray queries (`mj_multiRay`), for checking croprl's caster.

Too slow to drive a sweep (20-50 ms per 7200-ray scan, SPEC.md), so evaluation scans with croprl's
caster over the same geometry; `tests/test_sim2sim_rays.py` shows the two agree ray for ray.
"""

from __future__ import annotations

import math

import numpy as np

from croprl.sim.lidar import ray_directions
from croprl.sim.lidar.pattern import visible_points
from croprl.sim.physics.mujoco.require import require_mujoco
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig


def mujoco_scan(model, data, robot_pose, cfg: LidarConfig, body_exclude: int = -1) -> np.ndarray:
    """Sensor-frame points (P, 3) float32 of a level VLP-16 on a robot at world pose (x, y, yaw),
    cast by MuJoCo against every geom of `model` (except `body_exclude`'s); misses are NaN."""
    mujoco = require_mujoco()
    x, y, yaw = (float(v) for v in robot_pose)
    c, s = math.cos(yaw), math.sin(yaw)
    origin = np.array([x + c * cfg.mount_x - s * cfg.mount_y, y + s * cfg.mount_x + c * cfg.mount_y, cfg.mount_height])
    local = ray_directions(cfg)
    world = np.stack((c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]), -1)
    n = len(world)
    geom = np.zeros(n, dtype=np.int32)
    dist = np.zeros(n, dtype=np.float64)
    mujoco.mj_multiRay(
        model, data, origin, world.reshape(-1), None, 1, body_exclude, geom, dist, None, n, cfg.max_range
    )
    hit = (geom >= 0) & (dist >= cfg.min_range) & (dist <= cfg.max_range) & visible_points(cfg)  # mount's sector
    points = (local * dist[:, None]).astype(np.float32)
    points[~hit] = np.nan
    return points


def agreement(params, seed: int, poses, cfg: LidarConfig) -> dict:
    """Compare croprl's caster with `mujoco_scan` on one field (params: (1, NUM_PARAMS)) at robot
    poses; returns the rays compared, the fraction within 1 mm (a miss in both agrees), the largest
    range difference where both hit, and how many disagreeing rays touch no leaf in either caster."""
    import torch

    from croprl.sim import field as F
    from croprl.sim.lidar import Lidar
    from croprl.sim.physics.mujoco.geometry import field_world_xml

    mujoco = require_mujoco()
    length = float(params[0, F.ROW_LENGTH])
    model = mujoco.MjModel.from_xml_string(field_world_xml(params[0], seed, -1.0, length + 1.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar, bare = Lidar(cfg), params.clone()
    bare[:, F.LEAVES] = 0
    seeds, keys = torch.tensor([seed]), torch.zeros(1, dtype=torch.int64)
    rays = agree = unexplained = 0
    worst = 0.0
    for pose in poses:
        at = torch.tensor([pose], dtype=torch.float64)
        ours = np.linalg.norm(lidar.update(params, seeds, at, keys)[0][0].numpy(), axis=1)
        ours_bare = np.linalg.norm(lidar.update(bare, seeds, at, keys)[0][0].numpy(), axis=1)
        theirs = np.linalg.norm(mujoco_scan(model, data, pose, cfg), axis=1)
        same = (np.abs(ours - theirs) < 1e-3) | (np.isnan(ours) & np.isnan(theirs))
        leaf_ours = ~((np.abs(ours - ours_bare) < 1e-6) | (np.isnan(ours) & np.isnan(ours_bare)))
        leaf_theirs = ~((np.abs(theirs - ours_bare) < 1e-3) | (np.isnan(theirs) & np.isnan(ours_bare)))
        both = np.isfinite(ours) & np.isfinite(theirs)
        rays += len(ours)
        agree += int(same.sum())
        unexplained += int((~same & ~leaf_ours & ~leaf_theirs).sum())
        worst = max(worst, float(np.abs(ours - theirs)[both & same].max(initial=0.0)))
    return {"rays": rays, "within_1mm": agree / rays, "max_agreeing_error": worst, "unexplained": unexplained}


def main() -> None:
    """`python -m croprl.sim.physics.mujoco.rays`: the agreement figure over straight and curved fields, bare
    and leafy, 5 poses each (noise and dropout off, 30 m range)."""
    import torch

    from croprl.sim import field as F

    cfg = LidarConfig(range_noise_std=0.0, dropout_prob=0.0, max_range=30.0)
    offsets = [(2.0, 0.0, 0.0), (3.5, 0.05, 0.1), (5.0, -0.08, -0.2), (6.5, 0.1, 0.25), (8.0, -0.03, -0.05)]
    for leaves in (0, 4):
        for amplitude, frequency in ((0.0, 0.0), (0.2, 1.8), (0.2, 2.6)):
            field = FieldConfig(row_length=10.0, leaves_per_plant=leaves, amplitude=amplitude, frequency=frequency)
            params = F.sample_params([field], torch.arange(1), torch.Generator().manual_seed(7))
            # off the corridor's centre line and tangent by the offsets
            poses = [
                (
                    x,
                    y + F.sinusoid_centre(amplitude, frequency, x),
                    yaw + math.atan(F.sinusoid_slope(amplitude, frequency, x)),
                )
                for x, y, yaw in offsets
            ]
            r = agreement(params, 424242, poses, cfg)
            print(
                f"leaves {leaves}, A {amplitude}, f {frequency}: {r['rays']} rays, {100 * r['within_1mm']:.3f} % within"
                f" 1 mm, max error of those {r['max_agreeing_error']:.1e} m, {r['unexplained']} disagree without a leaf"
            )


if __name__ == "__main__":
    main()
