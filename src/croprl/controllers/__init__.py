"""Controllers: what drives the robot, learned or hand-built, behind one interface.

Evaluation (and `croprl eval`) calls every controller the same way:

    controller.reset(num_envs, device)          # once per rollout
    actions = controller(observation)           # each control step: (N, 1) in [-1, 1], omega = a * omega_max

`Observation` carries what the robot senses, batched over environments: the row-map history the
policy sees and, for controllers that ask for it (`needs_points = True`), the raw middle-channel
scan in the sensor frame. A controller never sees the true pose, except the oracle (`needs_truth`), a
privileged planner that shows what the robot can drive and is labelled not deployable.

`Controller` declares everything evaluation may ask a controller, each with its default: a class
that subclasses it (as every croprl controller does) states only where it differs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDict

from croprl.policy_io import PolicyInputs


@dataclass
class Observation:
    """One control step's sensing, batched over N environments."""

    policy: TensorDict  # the env's observation TensorDict ("policy": what a learned actor reads)
    row_maps: torch.Tensor | None  # (N, tau, X, Y) row-map history, oldest first; None for raw-point envs
    points: torch.Tensor | None  # (N, P, 3) float32, sensor frame (x forward, z up), NaN = no return
    ring: torch.Tensor | None  # (P,) the VLP-16 ring of each point
    dt: float  # s, control period
    # the env's true state, for a privileged reference only (`needs_truth`; never a deployable
    # controller): "pose" (N, 3), "params" (N, field.NUM_PARAMS), "robots" (N, robot.NUM_ROBOT_PARAMS),
    # "yaw_rate" (N,), "omega_prev" (N,)
    truth: dict | None = None


@runtime_checkable
class Controller(Protocol):
    # what a trained actor reads (the env is built from it: its frames, row map and last action);
    # None for a controller that reads no actor input: the env then draws tau = 3 maps of the world's
    inputs: PolicyInputs | None = None
    needs_points: bool = False  # does it read Observation.points (the env then exposes raw scans)
    points_range: float | None = None  # m, the farthest raw return it reads (the scan is cast that far); None: all
    needs_truth: bool = False  # does it read Observation.truth: a privileged reference, never deployable

    def reset(self, num_envs: int, device: torch.device) -> None: ...

    def __call__(self, observation: Observation) -> torch.Tensor: ...


def check_controller(controller) -> None:
    """ValueError naming what `controller` lacks of `Controller` (subclass it for the defaults)."""
    if isinstance(controller, Controller):
        return
    members = ("inputs", "needs_points", "points_range", "needs_truth", "reset", "__call__")
    missing = [name for name in members if not hasattr(controller, name)]
    raise ValueError(
        f"{type(controller).__name__} is not a croprl.controllers.Controller: it has no {', '.join(missing)} "
        "(subclass Controller for the defaults)"
    )


BUILT_IN = ("geometric", "oracle")


def make_controller(name: str, world, **overrides) -> Controller:
    """A built-in controller by name, configured for `world` (its robot and sensor)."""
    if name == "geometric":
        from croprl.controllers.geometric import GeometricConfig, GeometricRowFollower

        return GeometricRowFollower(GeometricConfig(**overrides), world)
    if name == "oracle":
        from croprl.controllers.oracle import OracleConfig, OraclePlanner

        return OraclePlanner(OracleConfig(**overrides), world)
    raise ValueError(f"unknown controller {name!r}; built-in controllers: {', '.join(BUILT_IN)}")
