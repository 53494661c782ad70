"""A VLP-16 scan by MuJoCo's own ray queries (`mj_multiRay`), for checking croprl's caster.

Too slow to drive a sweep (20-50 ms per 7200-ray scan, SPEC.md), so evaluation scans with croprl's
caster over the same geometry; `tests/test_sim2sim_rays.py` shows the two agree ray for ray.
"""

from __future__ import annotations

import math

import numpy as np

from croprl.lidar import LidarConfig
from croprl.sim2sim._mujoco import require_mujoco


def ray_directions(cfg: LidarConfig) -> np.ndarray:
    """Unit ray directions (P, 3) in the sensor frame, in croprl's point order (column-major)."""
    el, az = cfg.elevations(), cfg.azimuths()
    ce, se = np.cos(el)[None, :], np.sin(el)[None, :]
    dirs = np.stack((ce * np.cos(az)[:, None], ce * np.sin(az)[:, None], np.broadcast_to(se, (len(az), len(el)))), -1)
    return dirs.reshape(-1, 3)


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
    hit = (geom >= 0) & (dist >= cfg.min_range) & (dist <= cfg.max_range)
    points = (local * dist[:, None]).astype(np.float32)
    points[~hit] = np.nan
    return points
