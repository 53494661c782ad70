"""MuJoCo as a physics backend of `CropRowEnv` (`EnvConfig(physics="mujoco")`).

Every robot is a multibody skid-steer in its own MuJoCo world, stepped together: the embedded
yaw-rate servo drives the wheels, and a collision is a MuJoCo contact between the chassis and a plant
geom. Each control period the nearest stalks (and, with `leaves_collide`, leaves) of the robot's
field are moved into a pool of geoms around it. Everything else (the fields, starts, sensing, reward,
termination) is the env's, the same code as with the batched kinematic backend: this backend only
answers "where are the robots now, and did they touch a plant".
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from croprl.sim.physics.mujoco.geometry import leaf_boxes
from croprl.sim.physics.mujoco.model import RobotModelConfig
from croprl.sim.physics.mujoco.pool import as_arrays, nearest_leaves, nearest_stalks, pool_reach, stalk_slots
from croprl.sim.physics.mujoco.require import require_mujoco
from croprl.sim.physics.mujoco.servo import ServoConfig
from croprl.sim.physics.mujoco.vehicle import RobotTemplate
from croprl.world import WorldConfig
from croprl.world.field import FieldConfig
from croprl.world.robot import SPEED


class MujocoPhysics:
    """The `croprl.sim.physics.Physics` interface over N MuJoCo robots (CPU; tensors on `device`)."""

    def __init__(
        self,
        num_envs: int,
        world: WorldConfig,
        fields: tuple[FieldConfig, ...],
        device="cpu",
        model: RobotModelConfig | None = None,
        servo: ServoConfig | None = None,
        threads: int = 2,
    ):
        require_mujoco()
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
        self.robot_cfg = rc = world.robot
        self.device = torch.device(device)
        self.dt = rc.control_dt
        max_leaves = max(int(f.max_value("leaves_per_plant")) for f in fields)
        self.leaves_collide = world.leaves_collide and max_leaves > 0
        self.reach = pool_reach(rc)
        self.slots = stalk_slots(list(fields), self.reach)
        self.leaf_slots = self.slots * max_leaves if self.leaves_collide else 0
        # the chassis is the world's footprint unless a model is given
        model = model or RobotModelConfig(length=rc.length, width=rc.width, body_height=rc.body_height)
        self.template = RobotTemplate(model, servo or ServoConfig(), self.slots, self.leaf_slots)
        self.robots = [self.template.robot() for _ in range(num_envs)]
        self.pose = torch.zeros(num_envs, 3, dtype=torch.float64, device=self.device)
        self.yaw_rate = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self.path_length = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self.speed = torch.full((num_envs,), rc.nominal().speed, dtype=torch.float64)
        self._threads = threads
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None

    def place(self, ids: torch.Tensor, poses: torch.Tensor, robots: torch.Tensor) -> None:
        # of the per-environment robot numbers only the speed means something here: MuJoCo's servo,
        # wheels and contacts make their own lag, yaw gain and slip (omega_max is the task's)
        self.speed[ids.cpu()] = robots[:, SPEED].cpu()
        for i, pose in zip(ids.tolist(), poses.cpu().tolist(), strict=True):
            self.robots[i].place(pose, float(self.speed[i]))
        self.pose[ids] = poses.to(self.device, torch.float64)
        self.yaw_rate[ids] = 0.0
        self.path_length[ids] = 0.0

    def step(self, params, seeds, omega_cmd, active):
        """One control period for the active robots: refill their pools, drive, read back."""
        n = len(self.robots)
        active = torch.ones(n, dtype=torch.bool) if active is None else active.cpu()
        ids = active.nonzero().squeeze(1)
        collided = torch.zeros(n, dtype=torch.bool)
        if ids.numel():
            self._refill(ids, params.cpu(), seeds.cpu())
            hits = self._drive(ids.tolist(), omega_cmd.cpu()[ids].tolist())
            collided[ids] = torch.tensor(hits, dtype=torch.bool)
            pose, rates, path = self.pose.cpu().clone(), self.yaw_rate.cpu().clone(), self.path_length.cpu().clone()
            for i in ids.tolist():
                pose[i] = torch.tensor(self.robots[i].pose, dtype=torch.float64)
                rates[i] = self.robots[i].yaw_rate
                path[i] = self.robots[i].path_length
            self.pose, self.yaw_rate = pose.to(self.device), rates.to(self.device)
            self.path_length = path.to(self.device)
        return collided.to(self.device)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _refill(self, ids: torch.Tensor, params: torch.Tensor, seeds: torch.Tensor) -> None:
        params, seeds, poses = params[ids], seeds[ids], self.pose.cpu()[ids]
        stalks, counts = nearest_stalks(params, seeds, poses, self.reach, self.slots)
        for row, i in enumerate(ids.tolist()):
            s = as_arrays(stalks, row, int(counts[row]))
            self.robots[i].set_stalks(s["x"], s["y"], s["radius"], s["height"])
        if self.leaf_slots:
            body = self.template.model_cfg.body_height
            leaves, counts = nearest_leaves(params, seeds, poses, self.reach, self.leaf_slots, body)
            for row, i in enumerate(ids.tolist()):
                lv = as_arrays(leaves, row, int(counts[row]))
                self.robots[i].set_leaves(
                    *leaf_boxes(*(lv[k] for k in ("x0", "y0", "x1", "y1", "base", "droop", "width")))
                )

    def _drive(self, ids: list[int], omegas: list[float]) -> list[bool]:
        speed, dt = self.speed.tolist(), self.dt

        def run(part: range) -> list[bool]:
            return [self.robots[ids[k]].drive(speed[ids[k]], omegas[k], dt) for k in part]

        if self._pool is None or len(ids) < 2:
            return run(range(len(ids)))
        # mj_step releases the GIL: each thread steps its own share of the robots
        bounds = np.linspace(0, len(ids), self._threads + 1).round().astype(int)
        parts = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        return [hit for chunk in self._pool.map(run, parts) for hit in chunk]
