"""The ray pattern of a scan: which directions the LiDAR fires in, and in what order it returns them.

Sensor frame: robot frame lifted to the mount; column 0 looks along +x, azimuth grows
counter-clockwise; channel c is the beam at elevation elevations_deg[c], the c-th lowest (a
VLP-16's channel 0 is -15 deg). Points are ordered column-major: point m * C + c is column m, c-th
returned channel of `cfg.rings` (ascending). Every caster and every consumer of raw scans takes its
directions from here. A point's `ring`, as a robot's driver writes it, is the vendor's number for its
channel (`ring_of_points`: a Velodyne's ring is its channel, an Ouster's or a Hesai's counts from the
top beam); the simulator itself selects and casts by channel.

A tilted sensor (a mount error, a robot on uneven ground) is a rotation `tilt` from the sensor frame
to the level frame, the world frame turned by the sensor's yaw: a ray's level-frame direction is
tilt @ d0, d0 its sensor-frame direction. `tilt_matrices` builds them from roll and pitch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from croprl.world.lidar import LidarConfig, in_sector
from croprl.world.sensors import ring_of_channel


def elevations(cfg: LidarConfig) -> np.ndarray:
    """Elevation (rad) of each returned ring, in output order."""
    return np.radians(np.asarray(cfg.elevations_deg, dtype=np.float64)[list(cfg.rings)])


def azimuths(cfg: LidarConfig) -> np.ndarray:
    """Azimuth (rad) of each column."""
    return np.arange(cfg.columns, dtype=np.float64) * (2.0 * math.pi / cfg.columns)


def visible_columns(cfg: LidarConfig) -> np.ndarray:
    """(columns,) bool: the columns whose azimuth lies in the mount's sector (`sector_deg`)."""
    # m * 360 / columns, not m * (360 / columns): a column on a sector's edge (90 deg of 1800) is exact
    return in_sector(np.arange(cfg.columns, dtype=np.float64) * 360.0 / cfg.columns, cfg.sector_deg)


def visible_points(cfg: LidarConfig) -> np.ndarray:
    """(num_points,) bool, in point order: the rays the mount leaves the sensor (the others return nothing)."""
    return np.repeat(visible_columns(cfg), len(cfg.rings))


def channel_of_points(cfg: LidarConfig) -> np.ndarray:
    """The channel (0 = lowest beam) of each output point (int64, length num_points)."""
    return np.tile(np.asarray(cfg.rings, dtype=np.int64), cfg.columns)


def ring_of_points(cfg: LidarConfig) -> np.ndarray:
    """The vendor's `ring` of each output point (uint16, length num_points), numbered as the
    sensor's ROS driver numbers it (`cfg.ring_numbering`)."""
    rings = ring_of_channel(np.asarray(cfg.rings), len(cfg.elevations_deg), cfg.ring_numbering)
    return np.tile(rings.astype(np.uint16), cfg.columns)


def ray_directions(cfg: LidarConfig, yaw: float = 0.0, tilt: np.ndarray | None = None) -> np.ndarray:
    """Unit directions (P, 3) float64 of a scan's rays, in point order: in the sensor frame, or in
    the world frame of a sensor tilted by `tilt` (3, 3) and turned by `yaw` (rad)."""
    el, az = elevations(cfg), azimuths(cfg)
    ce, se = np.cos(el)[None, :], np.sin(el)[None, :]
    dirs = np.stack((ce * np.cos(az)[:, None], ce * np.sin(az)[:, None], np.broadcast_to(se, (len(az), len(el)))), -1)
    dirs = dirs.reshape(-1, 3)
    if tilt is not None:
        dirs = dirs @ np.asarray(tilt, dtype=np.float64).T
    c, s = math.cos(yaw), math.sin(yaw)
    return dirs @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def tilt_matrices(roll, pitch) -> np.ndarray:
    """(N, 3, 3) float64 rotations from the sensor frame to the level frame of a sensor rolled by
    `roll` and pitched by `pitch` (rad, arrays of N): R = Ry(pitch) @ Rx(roll).

    ROS REP-103's roll and pitch (the Z-Y-X Euler angles of a body whose world attitude is
    Rz(yaw) Ry(pitch) Rx(roll)): roll turns about x, y towards z (the left side up); pitch turns about
    y, x towards -z, so a positive pitch looks down. Zero roll and pitch give the identity exactly."""
    roll, pitch = np.broadcast_arrays(np.asarray(roll, dtype=np.float64), np.asarray(pitch, dtype=np.float64))
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    zero, one = np.zeros_like(cr), np.ones_like(cr)
    r_x = np.stack((one, zero, zero, zero, cr, -sr, zero, sr, cr), -1).reshape(-1, 3, 3)
    r_y = np.stack((cp, zero, sp, zero, one, zero, -sp, zero, cp), -1).reshape(-1, 3, 3)
    return r_y @ r_x


def rotation_angles(tilt: np.ndarray) -> np.ndarray:
    """Angle (rad) of each rotation (N, 3, 3): |R - I|_F = 2 sqrt(2) sin(angle / 2), which unlike the
    trace stays accurate for small angles."""
    distance = np.linalg.norm(np.asarray(tilt, dtype=np.float64) - np.eye(3), axis=(1, 2))
    return 2.0 * np.arcsin(np.minimum(distance / (2.0 * math.sqrt(2.0)), 1.0))


class RayPattern(NamedTuple):
    """The trigonometry the casters work with, in the sensor frame. For a level sensor all channels
    of a column share one horizontal ray, so a ray is a column's (cos_az, sin_az) and a channel's
    slope tan_el; a tilted sensor's casters turn each ray's d0 = (cos_el cos_az, cos_el sin_az,
    sin_el) by the tilt themselves."""

    tan_el: np.ndarray  # (channels,) float64, per returned ring
    cos_el: np.ndarray  # (channels,) float64
    sin_el: np.ndarray  # (channels,) float64
    cos_az: np.ndarray  # (columns,) float64
    sin_az: np.ndarray  # (columns,) float64
    hidden: np.ndarray  # (k,) int64, the columns the mount hides (`sector_deg`): none for the full circle


def ray_pattern(cfg: LidarConfig) -> RayPattern:
    el, az = elevations(cfg), azimuths(cfg)
    hidden = np.flatnonzero(~visible_columns(cfg)).astype(np.int64)
    return RayPattern(np.tan(el), np.cos(el), np.sin(el), np.cos(az), np.sin(az), hidden)
