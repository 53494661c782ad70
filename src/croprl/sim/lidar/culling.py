"""Exact culling: which geometry a cast needs, and how far each ray can usefully reach.

A point inside the row map's region of interest can only come from a ray whose true hit lies within
that region grown by the largest range noise, and everything that could occlude it lies on the
segment from the sensor, inside the same (convex) region. Casting against just the geometry in that
region therefore gives the same row map as the full cast; tests/test_lidar.py checks this.

The casters cull in the level frame (the world turned by the sensor's yaw, at the sensor), the
row map is taken in the sensor frame: for a tilted sensor the box grows by how far the tilt can move
a point of the region horizontally.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from croprl.rowmap import RowMapConfig
from croprl.sim.lidar.noise import NOISE_CLIP
from croprl.sim.lidar.pattern import RayPattern
from croprl.world.lidar import LidarConfig


def cull_box(
    cfg: LidarConfig, row_map: RowMapConfig | None, tilt_angle: float = 0.0, row_spacing: float | None = None
) -> np.ndarray:
    """Level-frame horizontal box (x_lo, x_hi, y_lo, y_hi), m, holding every hit that can matter to
    a batch whose sensors are tilted by at most `tilt_angle` (rad, the largest rotation angle) and
    whose rows are at most `row_spacing` apart (m; read by a row map in units of the row spacing).

    For a full scan: the disc of max_range. For row maps only: the hull of the sensor and the
    region of interest, grown by the largest range noise drawn (so a noisy point that lands inside the
    region comes from a true hit inside the box), and then by the tilt: a rotation by theta moves a
    sensor-frame point p by at most 2 sin(theta / 2) |p|, the largest |p| being at a corner of the
    region's 3-D box (its height band included, grown by the noise too)."""
    if not tilt_angle >= 0.0:
        raise ValueError(f"cull_box: tilt_angle must be an angle >= 0 in rad, got {tilt_angle}")
    r = cfg.max_range
    if row_map is None:
        return np.array([-r, r, -r, r], dtype=np.float64)
    margin = NOISE_CLIP * cfg.max_value("range_noise_std") + 1e-6
    x_lo = min(0.0, row_map.x_min) - margin
    x_hi = max(0.0, row_map.x_min + row_map.x_length) + margin
    y_min, y_max = row_map.lateral_extent(row_spacing)
    y_lo = min(0.0, y_min) - margin
    y_hi = max(0.0, y_max) + margin
    corners = itertools.product((x_lo, x_hi), (y_lo, y_hi), (row_map.z_min - margin, row_map.z_max + margin))
    farthest = max(math.sqrt(x * x + y * y + z * z) for x, y, z in corners)
    shift = 2.0 * math.sin(0.5 * tilt_angle) * farthest
    x_lo, x_hi, y_lo, y_hi = x_lo - shift, x_hi + shift, y_lo - shift, y_hi + shift
    return np.array([max(x_lo, -r), min(x_hi, r), max(y_lo, -r), min(y_hi, r)], dtype=np.float64)


def hit_limits(rays: RayPattern, max_range: float, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal distance (columns, channels), m, beyond which a level sensor's hit is no return:
    the exit of the ray from `box`, or max range, and 0 in the columns the mount hides; and its
    maximum per channel. A caster's depth buffer starts at this, so geometry past it is rejected at
    once, and a hidden column's rays (no hit is nearer than 0) return nothing: the sector costs no
    test of its own. (A tilted sensor's casters compute theirs per ray, the same way.)"""
    with np.errstate(divide="ignore"):
        tx = np.where(rays.cos_az > 0, box[1] / rays.cos_az, np.where(rays.cos_az < 0, box[0] / rays.cos_az, np.inf))
        ty = np.where(rays.sin_az > 0, box[3] / rays.sin_az, np.where(rays.sin_az < 0, box[2] / rays.sin_az, np.inf))
    exit_t = np.minimum(tx, ty)
    limit = np.minimum(exit_t[:, None], max_range * rays.cos_el[None, :])
    limit[rays.hidden] = 0.0
    return limit, limit.max(axis=0)
