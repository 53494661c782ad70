"""Evaluation episodes in MuJoCo: croprl's fields, starts and sensing, MuJoCo's physics and contacts.

`MujocoRollout` is the MuJoCo counterpart of an evaluation-mode `CropRowEnv`, and is built from one:
the env draws each trial's field parameters, field seed and start pose exactly as `croprl eval` does
for the same seed (so trial k of field j is the same field and start in both engines), and it keeps
doing the sensing. Each control step the robots' poses come from MuJoCo and the env scans them with
croprl's caster (same noise keys, row maps and history handling as the batched simulator). The
physics is MuJoCo's: the embedded yaw-rate servo drives the wheels, and a collision is a MuJoCo contact
between the chassis and a plant geom.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from croprl import field as F
from croprl.env import CropRowEnv
from croprl.sim2sim.geometry import leaf_boxes
from croprl.sim2sim.model import RobotModelConfig
from croprl.sim2sim.pool import as_arrays, nearest_leaves, nearest_stalks, pool_reach, stalk_slots
from croprl.sim2sim.servo import ServoConfig
from croprl.sim2sim.vehicle import RobotTemplate


class MujocoRollout:
    """Every trial's robot in its own MuJoCo world, stepped together; state mirrors `CropRowEnv`'s
    evaluation mode (pose, finished, success, collided, path_length, episode_length_buf, history)."""

    def __init__(
        self,
        env: CropRowEnv,
        model: RobotModelConfig | None = None,
        servo: ServoConfig | None = None,
        threads: int = 2,
    ):
        if env.cfg.mode != "eval":
            raise ValueError(f"MujocoRollout replays an evaluation-mode CropRowEnv, got mode {env.cfg.mode!r}")
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
        self.env = env
        self.robot_cfg = env.robot_cfg
        self.dt = self.robot_cfg.control_dt
        self.leaves_collide = env.world.leaves_collide and env._max_leaves > 0
        self.reach = pool_reach(self.robot_cfg)
        self.slots = stalk_slots(list(env.cfg.field_configs), self.reach)
        self.leaf_slots = self.slots * env._max_leaves if self.leaves_collide else 0
        # the chassis is the world's footprint unless a model is given
        rc = self.robot_cfg
        model = model or RobotModelConfig(length=rc.length, width=rc.width, body_height=rc.body_height)
        self.template = RobotTemplate(model, servo or ServoConfig(), self.slots, self.leaf_slots)
        n = env.num_envs
        self.num_envs = n
        self.robots = [self.template.robot() for _ in range(n)]
        start = env.pose.cpu()
        for robot, pose in zip(self.robots, start.tolist(), strict=True):
            robot.place(pose, self.robot_cfg.speed)
        self.pose = start.clone()
        self.finished = torch.zeros(n, dtype=torch.bool)
        self.success = torch.zeros(n, dtype=torch.bool)
        self.collided = torch.zeros(n, dtype=torch.bool)
        self.path_length = torch.zeros(n, dtype=torch.float64)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.time_cap = env.time_cap.cpu().clone()
        self.length = env.params[:, F.ROW_LENGTH].cpu()
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
        self._threads = threads

    @property
    def history(self) -> torch.Tensor:
        return self.env.history

    @property
    def last_points(self) -> torch.Tensor | None:
        return self.env.last_points

    def observations(self):
        return self.env.get_observations()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    @torch.inference_mode()
    def step(self, actions: torch.Tensor) -> None:
        """One control period for every unfinished trial: refill pools, drive, scan."""
        omega_cmd = self.env._apply_action(actions).cpu()
        active = ~self.finished
        ids = active.nonzero().squeeze(1)
        collided = torch.zeros(self.num_envs, dtype=torch.bool)
        if ids.numel():
            self._refill(ids)
            hits = self._drive(ids.tolist(), omega_cmd[ids].tolist())
            collided[ids] = torch.tensor(hits, dtype=torch.bool)
            for i in ids.tolist():
                self.pose[i] = torch.tensor(self.robots[i].pose, dtype=torch.float64)
                self.path_length[i] = self.robots[i].path_length
        self.collided |= collided
        self.episode_length_buf += active.long()
        reached_end = self.pose[:, 0] >= self.length
        timed_out = self.episode_length_buf >= self.time_cap
        self.success |= reached_end & ~collided & ~self.finished
        self.finished |= active & (collided | reached_end | timed_out)
        # croprl's sensing at MuJoCo's poses: the env scans the trials that were running, as it would
        env = self.env
        env.pose = self.pose.to(env.device, torch.float64).clone()
        # the env's low-dimensional "privileged" state (for critics and test controllers): the command
        # as croprl keeps it, and for croprl's lagged yaw rate the gyro's
        env.omega_prev = torch.where(active, omega_cmd, env.omega_prev.cpu()).to(env.device)
        rates = torch.tensor([r.yaw_rate for r in self.robots], dtype=torch.float64)
        env.omega_lagged = torch.where(active, rates, env.omega_lagged.cpu()).to(env.device)
        frame, points = env._sense(active.to(env.device))
        env.history = torch.cat((env.history[:, 1:], frame[:, None]), dim=1)
        env.last_points = points

    def _refill(self, ids: torch.Tensor) -> None:
        env = self.env
        params, seeds, poses = env.params[ids].cpu(), env.seeds[ids].cpu(), self.pose[ids]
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
        speed, dt = self.robot_cfg.speed, self.dt

        def run(part: range) -> list[bool]:
            return [self.robots[ids[k]].drive(speed, omegas[k], dt) for k in part]

        if self._pool is None or len(ids) < 2:
            return run(range(len(ids)))
        # mj_step releases the GIL: each thread steps its own share of the robots
        bounds = np.linspace(0, len(ids), self._threads + 1).round().astype(int)
        parts = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        return [hit for chunk in self._pool.map(run, parts) for hit in chunk]
