"""Perception: from robot poses to what the policy reads, for N robots at once.

    scan (LiDAR cast, noise, dropout) -> frame (the paper's row map phi, or the raw scan) -> history

Given poses from any physics backend, `sense` scans the robots that are running, pushes each one's
frame into the frame history (finished robots repeat their last frame) and keeps the raw points
when someone reads them. The range noise is counter-based: one key per (run, environment, scan), so
a robot's noise does not depend on what else is in the batch or what the caster culls.

The sensor is tilted by the body's attitude on the ground (`attitude`, (N, 2) roll and pitch in rad;
None is level ground) and by its own mount error (the per-environment `mount_roll_deg`,
`mount_pitch_deg`): the tilt the LiDAR casts with is attitude @ mount, composed on the host in NumPy
float64 so that either caster turns the same rays.
"""

from __future__ import annotations

import numpy as np
import torch

from croprl.policy_io import OBSERVATIONS, FrameHistory
from croprl.sim.hashing import torch_combine, torch_lowbias32
from croprl.sim.lidar import Lidar, ray_directions
from croprl.sim.lidar.pattern import tilt_matrices
from croprl.sim.memory import keep_freed_memory
from croprl.world import WorldConfig
from croprl.world.lidar import MOUNT_PITCH_DEG, MOUNT_ROLL_DEG, sensor_params


class Perception:
    def __init__(
        self,
        world: WorldConfig,
        num_envs: int,
        observation: str = "row_map",
        history: int = 3,
        raw_scale: float = 10.0,
        expose_points: bool = False,
        seed: int = 0,
        device="cpu",
        lidar_backend: str = "auto",
    ):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        self.world, self.num_envs, self.observation, self.tau = world, num_envs, observation, history
        self.raw_scale, self.expose_points, self.lidar_backend = raw_scale, expose_points, lidar_backend
        self.device = torch.device(device)
        keep_freed_memory()  # each step's history and row maps reuse the last step's memory (croprl.sim.memory)
        self.lidar = Lidar(world.lidar, self.device)
        if observation == "row_map":
            self.frame_shape = world.row_map.shape
        else:
            self.frame_shape = (world.lidar.num_points, 3)
            self._ray_dirs = torch.as_tensor(ray_directions(world.lidar), device=self.device).float()
        self.history: FrameHistory | None = None
        self.last_points: torch.Tensor | None = None
        # each robot's mount height and tilt, range noise and dropout (croprl.world.lidar.PER_ENV), per episode
        self.sensors = torch.as_tensor(sensor_params(world.lidar, num_envs), device=self.device)
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        """Start the noise streams of `seed` again: the same seed, the same noise."""
        self._run_key = int(torch_lowbias32(torch.tensor(seed & 0xFFFFFFFF)).item()) ^ 0x5EED
        self._scan_count = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    @property
    def wants_points(self) -> bool:
        return self.observation == "points" or bool(self.expose_points)

    def begin(self, params, seeds, poses, attitude=None) -> None:
        """Scan every robot and start every history with that frame. `attitude` (N, 2) float64: each
        body's (roll, pitch), rad, on the ground; None for level ground (here and below)."""
        frame, self.last_points = self.sense_frames(params, seeds, poses, None, attitude)
        self.history = FrameHistory.filled(frame, self.tau)

    def sense(self, params, seeds, poses, active=None, restart=None, attitude=None) -> None:
        """One scan of the robots `active` (all if None) into the history; `restart` (indices)
        begin new episodes, their history this first frame."""
        frame, self.last_points = self.sense_frames(params, seeds, poses, active, attitude)
        self.history.push(frame, restart)

    def restart(self, ids, params, seeds, poses, attitude=None) -> None:
        """New episodes in environments `ids` only: scan them and restart their histories."""
        frame, _ = self.scan(ids, params[ids], seeds[ids], poses[ids], _rows(attitude, ids))
        self.history.restart(ids, frame)

    def sense_frames(self, params, seeds, poses, active, attitude=None):
        """(frame (N, ...), points (N, P, 3) or None): a fresh scan of the active robots; finished
        ones keep their last frame and get NaN points (no returns)."""
        if active is None:
            return self.scan(torch.arange(self.num_envs, device=self.device), params, seeds, poses, attitude)
        ids = active.nonzero().squeeze(1)
        frame = self.history.latest.clone()
        points = None
        if self.wants_points:
            # every step carries every robot's scan, NaN (no returns) for finished ones, even once all are
            points = torch.full((self.num_envs, self.lidar.cfg.num_points, 3), float("nan"), device=self.device)
        if ids.numel() > 0:
            frame_ids, points_ids = self.scan(ids, params[ids], seeds[ids], poses[ids], _rows(attitude, ids))
            frame[ids] = frame_ids
            if points is not None:
                points[ids] = points_ids
        return frame, points

    def scan(self, ids, params, seeds, poses, attitude=None):
        """LiDAR scan of environments `ids` at `poses` (and body `attitude` (len(ids), 2) or None)
        -> (frame (len(ids), ...), raw points or None)."""
        sensors = self.sensors[ids]
        tilt = sensor_tilts(sensors, attitude)  # checked before the scan counts
        keys = torch_combine(torch_combine(torch.full_like(ids, self._run_key), ids), self._scan_count[ids])
        self._scan_count[ids] += 1
        points, maps = self.lidar.update(
            params, seeds, poses, keys, row_map=self.world.row_map, points=self.wants_points,
            backend=self.lidar_backend, sensors=sensors, tilt=tilt,
        )
        frame = maps if self.observation == "row_map" else self._normalize_points(points)
        return frame, points

    def _normalize_points(self, points: torch.Tensor) -> torch.Tensor:
        """Raw points divided by raw_scale and clipped to [-1, 1]; a miss reads as the ray's direction
        at that range."""
        scaled = points / self.raw_scale
        scaled = torch.where(torch.isnan(scaled), self._ray_dirs, scaled)
        return scaled.clamp(-1.0, 1.0)


def sensor_tilts(sensors: torch.Tensor, attitude: torch.Tensor | None = None) -> torch.Tensor | None:
    """(N, 3, 3) float64 tilt of each sensor, from its sensor frame to the level frame: the body's
    attitude (N, 2) (roll, pitch), rad, on the ground (None: level) @ the mount's roll and pitch
    (`sensors`' columns, deg). None when every sensor is level (the LiDAR's level path, unchanged)."""
    mount_deg = sensors[:, [MOUNT_ROLL_DEG, MOUNT_PITCH_DEG]].detach().cpu().numpy().astype(np.float64)
    if attitude is None and not mount_deg.any():
        return None
    tilt = tilt_matrices(np.radians(mount_deg[:, 0]), np.radians(mount_deg[:, 1]))
    if attitude is not None:
        body = torch.as_tensor(attitude).detach().cpu().numpy().astype(np.float64)
        if body.shape != (len(tilt), 2):
            raise ValueError(f"attitude must be ({len(tilt)}, 2) (roll, pitch) in rad, got shape {body.shape}")
        tilt = tilt_matrices(body[:, 0], body[:, 1]) @ tilt
    return torch.as_tensor(tilt, device=sensors.device)


def _rows(attitude: torch.Tensor | None, ids: torch.Tensor) -> torch.Tensor | None:
    return attitude[ids] if attitude is not None else None
