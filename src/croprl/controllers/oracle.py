"""The oracle: a privileged planner that shows what the robot can physically drive. NOT DEPLOYABLE.

It reads what no robot knows (its true pose, its field's centre line and row spacing, and its own
true lag, yaw gain, slip and yaw-rate state) and plans by sampling (model-predictive control): every
control step it rolls each candidate yaw-rate plan forward through the robot's own dynamics
(`croprl.sim.robot.integrate`, each environment with its own numbers) and keeps the plan whose footprint
corners stay farthest inside the corridor. A field it cannot drive is beyond the robot, not beyond
the policy; every table `croprl report` prints reads against its column.

The candidates are two-segment piecewise-constant plans: omega_1 for `hold` s, then omega_2 to the
horizon, on a grid of `levels` x `levels` yaw rates in [-omega_max, omega_max], plus the previous
best plan shifted by one step. All robots and candidates roll out in one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from croprl.controllers import Controller, Observation
from croprl.sim import field as F
from croprl.sim import robot as R
from croprl.world.robot import OMEGA_MAX


@dataclass(frozen=True)
class OracleConfig:
    horizon: float = 2.0  # s planned ahead
    hold: float = 0.5  # s of the first segment
    levels: int = 15  # yaw-rate levels per segment (odd: 0 is one)
    substeps: int = 2  # integration substeps per control step in the plan (the robot's own lag is exact)
    margin: float = 0.03  # m, the corners' clearance the plan asks for beyond the stalks' surface
    wall_weight: float = 1000.0  # per m^2 of a corner inside that clearance
    centre_weight: float = 1.0  # per m^2 of the footprint centre off the centre line
    smooth_weight: float = 0.02  # per (rad/s)^2 of change from the last command

    def __post_init__(self):
        if not (self.horizon > 0 and 0 < self.hold <= self.horizon):
            raise ValueError(f"OracleConfig needs 0 < hold <= horizon, got {self.hold}, {self.horizon}")
        if int(self.levels) != self.levels or self.levels < 3:
            raise ValueError(f"OracleConfig.levels must be a whole number >= 3, got {self.levels}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"OracleConfig.substeps must be a whole number >= 1, got {self.substeps}")
        for name in ("margin", "wall_weight", "centre_weight", "smooth_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"OracleConfig.{name} must be >= 0, got {getattr(self, name)}")


class OraclePlanner(Controller):
    """Batched sampling MPC over the footprint's corners; needs the env's true state (`needs_truth`)."""

    needs_truth = True
    deployable = False  # it reads the true pose and field: a reference, never a robot's controller

    def __init__(self, cfg: OracleConfig, world):
        self.cfg = cfg
        self.robot_cfg = world.robot
        self.field = world.field
        self.num_envs = 0

    def reset(self, num_envs: int, device) -> None:
        self.num_envs, self.device = num_envs, torch.device(device)
        self.plan: torch.Tensor | None = None  # (N, steps) rad/s, the best plan so far

    def __call__(self, observation: Observation) -> torch.Tensor:
        truth = observation.truth
        if truth is None:
            raise ValueError("the oracle needs the env's true state: evaluate it through croprl.evaluate.protocol")
        dt = observation.dt
        steps = max(1, round(self.cfg.horizon / dt))
        hold = max(1, min(steps, round(self.cfg.hold / dt)))
        robots = truth["robots"].to(torch.float64)
        n = robots.shape[0]
        omega_max = robots[:, OMEGA_MAX]
        if self.plan is None or self.plan.shape != (n, steps):
            self.plan = torch.zeros(n, steps, dtype=torch.float64, device=robots.device)
        plans = self._candidates(omega_max, steps, hold)  # (N, K, steps)
        cost = self._cost(plans, truth, dt)
        best = cost.argmin(dim=1)
        chosen = plans[torch.arange(n), best]  # (N, steps)
        self.plan = torch.cat((chosen[:, 1:], chosen[:, -1:]), dim=1)  # warm start: shift by one step
        return (chosen[:, 0] / omega_max)[:, None].float()

    def _candidates(self, omega_max: torch.Tensor, steps: int, hold: int) -> torch.Tensor:
        levels = torch.linspace(-1.0, 1.0, self.cfg.levels, dtype=torch.float64, device=omega_max.device)
        first, second = torch.meshgrid(levels, levels, indexing="ij")
        segment = torch.arange(steps, device=omega_max.device) < hold
        grid = torch.where(segment, first.reshape(-1, 1), second.reshape(-1, 1))  # (K, steps) in [-1, 1]
        grid = grid[None] * omega_max[:, None, None]
        return torch.cat((grid, self.plan[:, None]), dim=1)

    def _cost(self, plans: torch.Tensor, truth: dict, dt: float) -> torch.Tensor:
        """(N, K) cost of each plan: corners near the rows, the centre off the centre line, jerk."""
        cfg, rc = self.cfg, self.robot_cfg
        n, k, steps = plans.shape
        params = truth["params"].to(torch.float64)
        robots = truth["robots"].to(torch.float64).repeat_interleave(k, dim=0)
        pose = truth["pose"].to(torch.float64).repeat_interleave(k, dim=0)
        rate = truth["yaw_rate"].to(torch.float64).repeat_interleave(k, dim=0)
        fields = params.repeat_interleave(k, dim=0)  # each plan's field
        # the corridor a corner may use: half the row spacing less the stalks' reach and the margin
        half_width = (0.5 * params[:, F.ROW_SPACING] - params[:, F.RADIUS_MAX] - params[:, F.JITTER] - cfg.margin)
        half_width = half_width.repeat_interleave(k)
        hx, hy = 0.5 * rc.length, 0.5 * rc.width
        corners = torch.tensor([[hx, hy], [hx, -hy], [-hx, hy], [-hx, -hy]], dtype=torch.float64, device=pose.device)
        flat = plans.reshape(n * k, steps)
        cost = torch.zeros(n * k, dtype=torch.float64, device=pose.device)
        sub_dt = dt / cfg.substeps
        for step in range(steps):
            command = flat[:, step]
            for _ in range(cfg.substeps):
                pose, rate = R.integrate(pose, rate, command, robots, sub_dt)
            x, y, yaw = pose.unbind(-1)
            c, s = torch.cos(yaw), torch.sin(yaw)
            cx = x[:, None] + c[:, None] * corners[:, 0] - s[:, None] * corners[:, 1]
            cy = y[:, None] + s[:, None] * corners[:, 0] + c[:, None] * corners[:, 1]
            off = F.lateral_offset(fields, cx, cy).abs()
            wall = torch.relu(off - half_width[:, None]).pow(2).sum(dim=1)
            centre = F.lateral_offset(fields, x, y).pow(2)
            # near-term steps count more: the first command is the one sent
            weight = math.exp(-step / steps)
            cost += weight * (cfg.wall_weight * wall + cfg.centre_weight * centre * dt)
        jerk = (plans[:, :, 0] - truth["omega_prev"].to(torch.float64)[:, None]).pow(2)
        return cost.reshape(n, k) + cfg.smooth_weight * jerk
