"""Physics backends: advance N robots under yaw-rate commands, and say which of them touched a plant.

A backend holds each robot's pose (x, y, yaw), its yaw rate and the path it drove, and offers:

    physics.place(ids, poses, robots)                         # new episodes start here, at rest
    collided = physics.step(params, seeds, omega_cmd, active) # one control period; (N,) bool

`robots` (len(ids), croprl.sim.robot.NUM_ROBOT_PARAMS) are each new episode's robot numbers (speed,
omega_max, lag, yaw gain, slip: drawn per environment from the world's ranges); a backend uses
those that mean something in it. Environments not `active` (finished evaluation trials) stay where
they are. A robot that touches a plant stops where it touched and reports it; what follows
(termination, reward) is the task's business, not the physics'. The field (`params`, `seeds`: see
`croprl.sim.field`) comes with each step, as state comes with each call of a Brax backend.

Two backends: `kinematic`, croprl's batched model (`croprl.sim.robot`: first-order lag, yaw gain, slip,
exact footprint collision), and `mujoco`, a multibody skid-steer with its own servo and contacts
(`croprl.sim.physics.mujoco`, extra `croprl[mujoco]`). `make_physics` builds either by name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from croprl.world import WorldConfig
from croprl.world.field import FieldConfig

BACKENDS = ("kinematic", "mujoco")


@runtime_checkable
class Physics(Protocol):
    pose: torch.Tensor  # (N, 3) float64, x, y (m), yaw (rad) in the world frame
    yaw_rate: torch.Tensor  # (N,) rad/s, what the robot's yaw-rate loop tracks now (a gyro on the real one)
    path_length: torch.Tensor  # (N,) m, driven in this episode

    def place(self, ids: torch.Tensor, poses: torch.Tensor, robots: torch.Tensor) -> None: ...

    def step(
        self, params: torch.Tensor, seeds: torch.Tensor, omega_cmd: torch.Tensor, active: torch.Tensor | None
    ) -> torch.Tensor: ...


def make_physics(
    name: str, num_envs: int, world: WorldConfig, fields: tuple[FieldConfig, ...], device, **options
) -> Physics:
    """A physics backend by name; `options` go to its constructor (MuJoCo: model, servo, threads)."""
    if name == "kinematic":
        if options:
            raise ValueError(f"the kinematic physics takes no options, got {', '.join(options)}")
        from croprl.sim.physics.kinematic import KinematicPhysics

        return KinematicPhysics(num_envs, world, fields, device)
    if name == "mujoco":
        from croprl.sim.physics.mujoco.backend import MujocoPhysics

        return MujocoPhysics(num_envs, world, fields, device, **options)
    raise ValueError(f"unknown physics {name!r}; choose one of {', '.join(BACKENDS)}")
