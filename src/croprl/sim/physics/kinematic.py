"""The kinematic backend: croprl's batched robot model (`croprl.sim.robot`) as a `Physics`.

Every environment in one set of tensor operations: first-order yaw-rate lag, yaw gain, outward
slip, and the exact footprint test against the plants near each robot at every substep.
"""

from __future__ import annotations

import torch

from croprl.sim import robot as R
from croprl.world import WorldConfig
from croprl.world.field import FieldConfig


class KinematicPhysics:
    """croprl's batched robot model: every environment in one set of tensor operations."""

    def __init__(self, num_envs: int, world: WorldConfig, fields: tuple[FieldConfig, ...], device):
        self.robot = world.robot
        self.device = torch.device(device)
        # leaves stop the robot only with leaves_collide; the widest field decides the leaf slots
        leaves = max(int(f.max_value("leaves_per_plant")) for f in fields)
        self.collide_leaves = leaves if world.leaves_collide else 0
        self.pose = torch.zeros(num_envs, 3, dtype=torch.float64, device=self.device)
        self.yaw_rate = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self.path_length = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self.robots = R.robot_params(world.robot, num_envs).to(self.device)

    def place(self, ids: torch.Tensor, poses: torch.Tensor, robots: torch.Tensor) -> None:
        self.robots[ids] = robots
        self.pose[ids] = poses
        self.yaw_rate[ids] = 0.0
        self.path_length[ids] = 0.0

    def step(self, params, seeds, omega_cmd, active):
        """Integrate the substeps; a robot that touches a plant stops where it touched."""
        cfg = self.robot
        dt = cfg.control_dt / cfg.substeps
        reach = cfg.half_diagonal + cfg.max_value("speed") * cfg.control_dt * 1.5 + 0.05
        plants, leaf_geometry = R.nearby_plants(params, seeds, self.pose, reach, self.collide_leaves)
        pose, omega_lagged = self.pose, self.yaw_rate
        n = pose.shape[0]
        moving = torch.ones(n, dtype=torch.bool, device=self.device) if active is None else active.clone()
        collided = torch.zeros_like(moving)
        path = torch.zeros_like(self.path_length)
        for _ in range(cfg.substeps):
            new_pose, new_lagged = R.integrate(pose, omega_lagged, omega_cmd, self.robots, dt)
            hit = R.touching(new_pose, plants, leaf_geometry, cfg)
            step_ok = moving & ~hit
            path = path + torch.where(step_ok, (new_pose[:, :2] - pose[:, :2]).norm(dim=1), 0.0)
            pose = torch.where(step_ok[:, None], new_pose, pose)
            omega_lagged = torch.where(moving, new_lagged, omega_lagged)
            collided |= moving & hit
            moving = step_ok
        self.pose, self.yaw_rate = pose, omega_lagged
        self.path_length += path
        return collided
