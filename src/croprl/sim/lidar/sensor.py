"""The sensor: a batched spinning LiDAR (a VLP-16 unless its config names another) that scans every
environment's field from its robot's pose.

A scan is taken at one instant, from a sensor mount_height above the ground plane z = 0, level or
tilted (rolled and pitched: `tilt`, per environment); its points are in the sensor frame, as a tilted
real sensor reports them. Two casters give the same scans: the Numba kernel (`kernels`, CPU,
parallel over environments) and the dense PyTorch path (`torch_cast`, CUDA). With only row maps
wanted, only the geometry that can reach the row map's region is cast (`culling`), which gives the
full cast's row maps exactly.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from croprl.rowmap import RowMapConfig, batch_constants
from croprl.sim import field as F
from croprl.sim.lidar import kernels, torch_cast
from croprl.sim.lidar.culling import cull_box, hit_limits
from croprl.sim.lidar.pattern import elevations, ray_pattern, ring_of_points, rotation_angles
from croprl.world.lidar import DROPOUT_PROB, MOUNT_HEIGHT, RANGE_NOISE_STD, LidarConfig, sensor_params

# rad: a batch's largest tilt is rounded up to a multiple of this for its cull box (a larger box is
# as exact), so that a tilt that changes every step gives a few boxes and their cached hit limits
TILT_ANGLE_STEP = math.radians(0.25)
# m: and a batch's widest row spacing to a multiple of this, for a row map in units of the row spacing
# (whose region widens with the rows)
ROW_SPACING_STEP = 0.05
STEEPEST_RAY_DEG = 89.0  # deg from the horizontal: a steeper tilted ray has no useful horizontal direction
ORTHONORMAL_TOLERANCE = 1e-9  # of a tilt's R^T R - I: a tilt must be a rotation


def sensor_poses(robot_poses: torch.Tensor, cfg: LidarConfig) -> torch.Tensor:
    """World (x, y, yaw) of the sensor for robot poses (N, 3): the mount offset turned with the robot."""
    x, y, yaw = robot_poses.unbind(-1)
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack((x + c * cfg.mount_x - s * cfg.mount_y, y + s * cfg.mount_x + c * cfg.mount_y, yaw), -1)


class Lidar:
    """A batched LiDAR of `cfg` (any built-in of croprl.world.sensors, or a table of one's own; the
    columns its mount hides return nothing). `update` scans every environment's field from the given
    robot poses; `ring` (P,) int64 is each point's ring."""

    def __init__(self, cfg: LidarConfig | None = None, device: str | torch.device = "cpu"):
        cfg = cfg if cfg is not None else LidarConfig()
        self.cfg = cfg
        self.device = torch.device(device)
        self.rays = ray_pattern(cfg)
        self.ring = torch.as_tensor(ring_of_points(cfg).astype(np.int64), device=self.device)
        self._nominal = sensor_params(cfg)[0]
        self._steepest = float(np.degrees(np.abs(elevations(cfg)).max()))  # deg, the steepest ray of a level sensor
        self._limits: dict[tuple, tuple[np.ndarray, ...]] = {}  # a level sensor's hit limits per cull box

    def update(
        self,
        params: torch.Tensor,
        seeds: torch.Tensor,
        robot_poses: torch.Tensor,
        noise_keys: torch.Tensor,
        row_map: RowMapConfig | None = None,
        points: bool = True,
        backend: str = "auto",
        sensors: torch.Tensor | None = None,
        tilt: torch.Tensor | None = None,
    ):
        """Scan. Returns (points (N, P, 3) float32 or None, row maps (N, X, Y) float32 or None).

        With `row_map` given and `points=False`, only geometry that can reach the row map's region
        is cast (exact, see `culling`). `noise_keys` (N,) int64 seed the counter-based range noise
        and dropout: the same key gives the same noise whatever is culled. `sensors` (N,
        NUM_SENSOR_PARAMS) are each environment's mount height, range noise and dropout (default:
        the config's nominal sensor for all). `tilt` (N, 3, 3) float64 is each sensor's whole tilt,
        the rotation from its sensor frame to the level frame (`pattern.tilt_matrices`): the mount's
        roll and pitch in `sensors` are not read here, Perception composes them with the body's
        attitude (`perception.sensor_tilts`). None, or an identity, is a level sensor, cast exactly
        as before. A row map in units of the row spacing maps each scan at its own field's spacing
        (`params`' row-spacing column)."""
        if backend == "auto":
            backend = "numba" if self.device.type == "cpu" else "torch"
        poses = sensor_poses(robot_poses.double(), self.cfg)
        n = params.shape[0]
        tilts, tilted, tilt_angle = self._tilts(tilt, n)
        box = cull_box(self.cfg, row_map if not points else None, tilt_angle, _widest_rows(params, row_map))
        if sensors is None:
            sensors = torch.as_tensor(np.tile(self._nominal, (n, 1)), device=params.device)
        if backend == "torch":
            sensors = sensors.to(params.device, torch.float64)
            tilts_t = torch.as_tensor(tilts, device=params.device) if tilted.any() else None
            pts, maps = torch_cast.scan(
                self.cfg, self.rays, params, seeds, poses, noise_keys, box, row_map, sensors, tilts_t
            )
            return (pts if points else None), maps
        return self._update_numba(params, seeds, poses, noise_keys, row_map, points, box, sensors, (tilts, tilted))

    def _tilts(self, tilt: torch.Tensor | None, n: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(tilts (n, 3, 3) float64, tilted (n,) bool, the cull box's tilt angle in rad): the given
        rotations checked, which of them are not the identity, and their largest angle rounded up
        to TILT_ANGLE_STEP."""
        if tilt is None:
            return np.tile(np.eye(3), (n, 1, 1)), np.zeros(n, dtype=bool), 0.0
        tilts = np.ascontiguousarray(torch.as_tensor(tilt).detach().cpu().numpy(), dtype=np.float64)
        if tilts.shape != (n, 3, 3) or not np.isfinite(tilts).all():
            raise ValueError(f"tilt must be a finite ({n}, 3, 3) tensor of rotations, got shape {tuple(tilts.shape)}")
        error = np.abs(np.swapaxes(tilts, 1, 2) @ tilts - np.eye(3)).max(initial=0.0)
        if error > ORTHONORMAL_TOLERANCE or (n > 0 and np.linalg.det(tilts).min() < 0):
            raise ValueError(f"tilt must hold rotations (orthonormal, det +1): R^T R - I is off by {error:.2g}")
        tilted = ~(tilts == np.eye(3)).all(axis=(1, 2))
        if not tilted.any():
            return tilts, tilted, 0.0
        largest = float(rotation_angles(tilts[tilted]).max())
        if self._steepest + math.degrees(largest) >= STEEPEST_RAY_DEG:
            raise ValueError(
                f"a tilt of {math.degrees(largest):.1f} deg turns the {self._steepest:g} deg rays steeper than "
                f"{STEEPEST_RAY_DEG:g} deg from the horizontal"
            )
        return tilts, tilted, math.ceil(largest / TILT_ANGLE_STEP) * TILT_ANGLE_STEP

    def _update_numba(self, params, seeds, poses, noise_keys, row_map, points, box, sensors, tilts):
        n = params.shape[0]
        cells = row_map.shape if row_map is not None else (1, 1)
        points_out = np.empty((n if points else 1, self.cfg.num_points if points else 1, 3), dtype=np.float32)
        map_out = np.empty((n if row_map is not None else 1, *cells), dtype=np.float32)
        if row_map is not None:  # each scan's own: a row map in units of the row spacing reads its field's
            constants = batch_constants(row_map, params[:, F.ROW_SPACING].detach().cpu().numpy(), (n,))
        else:
            constants = np.zeros((n, 5), np.float32)
        levels = row_map.levels if row_map is not None else 1
        kernels.cast_kernel(
            params.detach().cpu().numpy(),
            seeds.cpu().numpy(),
            poses.cpu().numpy(),
            box,
            self._level(box),
            self.rays,
            tilts,
            self._scalars(sensors),
            noise_keys.cpu().numpy(),
            (points_out, map_out),
            (constants, levels, points, row_map is not None, *cells),
        )
        pts = torch.from_numpy(points_out).to(self.device) if points else None
        maps = torch.from_numpy(map_out).to(self.device) if row_map is not None else None
        return pts, maps

    def _scalars(self, sensors: torch.Tensor) -> np.ndarray:
        """(N, 5) per environment: (mount height, max range, min range, noise std, dropout probability)."""
        sensors = sensors.detach().cpu().numpy().astype(np.float64)
        scalars = np.empty((sensors.shape[0], 5), dtype=np.float64)
        scalars[:, 0] = sensors[:, MOUNT_HEIGHT]
        scalars[:, 1], scalars[:, 2] = self.cfg.max_range, self.cfg.min_range
        scalars[:, 3], scalars[:, 4] = sensors[:, RANGE_NOISE_STD], sensors[:, DROPOUT_PROB]
        return scalars

    def _level(self, box: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A level sensor's (hit limit (columns, channels), its max per channel, cos_el per column
        and channel) in `box`, as the kernel takes them."""
        key = tuple(box)
        if key not in self._limits:
            limit, limit_max = hit_limits(self.rays, self.cfg.max_range, box)
            horizontal = np.ascontiguousarray(np.broadcast_to(self.rays.cos_el, limit.shape))
            self._limits[key] = (np.ascontiguousarray(limit), limit_max, horizontal)
        return self._limits[key]


def _widest_rows(params: torch.Tensor, row_map: RowMapConfig | None) -> float | None:
    """The batch's widest row spacing rounded up to ROW_SPACING_STEP, m, for a row map in units of
    the row spacing (its cull box); None for any other."""
    if row_map is None or not row_map.per_row_spacing or params.shape[0] == 0:
        return None
    widest = float(params[:, F.ROW_SPACING].max())
    return math.ceil(widest / ROW_SPACING_STEP - 1e-9) * ROW_SPACING_STEP
