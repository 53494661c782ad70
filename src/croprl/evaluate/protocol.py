"""Evaluation by SPEC.md's protocol: each trial on its own field, from x = 0 to the end of its row.

`evaluate_fields` drives any controller (`croprl.controllers.Controller`, learned or classical) through
one evaluation-mode `CropRowEnv` holding every trial of every field, and returns per-trial figures and
their summary: success rate, distance along the row (the primary figure), path length, simulated
time, RMS and max lateral deviation. `evaluate` is the one-field case.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
import torch

from croprl.controllers import Controller, Observation, check_controller
from croprl.policy_io import PolicyInputs
from croprl.ranges import as_pair
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.sim.threads import torch_threads
from croprl.world import WorldConfig
from croprl.world.field import FieldConfig


def evaluate(
    controller: Controller,
    world: WorldConfig,
    field: FieldConfig | None = None,
    trials: int = 15,
    length: float = 100.0,
    seed: int = 0,
    *,
    device: str = "cpu",
    record: bool = False,
) -> dict:
    """Run `trials` evaluation episodes on rows of `length` m of `field` (default: the world's)."""
    out = evaluate_fields(controller, world, {"field": field or world.field}, trials, length, seed, device=device,
                          record=record)
    return out["field"]


def evaluate_fields(
    controller: Controller,
    world: WorldConfig,
    fields: dict[str, FieldConfig],
    trials: int = 15,
    length: float = 100.0,
    seed: int = 0,
    *,
    device: str = "cpu",
    record: bool = False,
    progress: Callable[[float, int], None] | None = None,
    physics: str = "kinematic",
    physics_options: dict | None = None,
) -> dict[str, dict]:
    """All trials of all fields in one batched rollout; {field name: {"trials", "summary"}}.

    Trial t of field k runs in environment t * len(fields) + k, each on its own field seed and
    start drawn from `seed`: the same `seed` gives every controller the same fields and starts, in
    either physics backend (`physics`: "kinematic", croprl's batched model, or "mujoco").
    `controller` is a `croprl.controllers.Controller`: the env is built for what it reads (its
    `inputs`, `needs_points`, ...). With `record`, each result also holds the poses driven ("poses",
    (steps, trials, 3), NaN once a trial has ended). `progress(fraction, running)` is called now
    and then with the fraction of the time cap simulated and the number of trials still running."""
    env, names = evaluation_env(
        controller, world, fields, trials, length, seed, device=device, physics=physics, physics_options=physics_options
    )
    try:
        # the controller's ops too run between kernels (Numba's, or MuJoCo's threads) that use every core
        with torch_threads(1):
            log = TrialLog(env.params, env.pose, record)
            cap = int(env.time_cap.max())
            report_every = max(1, cap // 20)
            for step in rollout(env, controller):
                log.step(env.pose, step.active)
                if progress is not None and step.index % report_every == 0:
                    progress(step.index / cap, int((~env.finished).sum()))
            return log.results(env, names, length, env.success, env.pose, env.path_length, env.episode_length_buf)
    finally:
        env.close()


@dataclass
class RolloutStep:
    """One control step of a rollout, yielded after the env has stepped."""

    index: int  # steps taken so far: 1 after the first
    pose: torch.Tensor  # (N, 3) where the robots were when they sensed `observation`
    observation: Observation  # what the controller was handed
    actions: torch.Tensor  # (N, 1) what it answered
    omega: torch.Tensor  # (N,) rad/s, the yaw rates those actions command
    active: torch.Tensor  # (N,) bool (CPU), the environments that were running during the step


def rollout(env: CropRowEnv, controller: Controller, max_steps: int | None = None) -> Iterator[RolloutStep]:
    """Drive an evaluation-mode env with a controller until every environment has finished (or for
    `max_steps`): the one loop behind evaluation, `croprl play` and the deployment parity check.
    The env must be built for what the controller reads (`evaluation_env` builds it so)."""
    check_controller(controller)
    controller.reset(env.num_envs, env.device)
    truth = bool(controller.needs_truth)
    obs = env.get_observations()
    index = 0
    while not bool(env.finished.all()) and (max_steps is None or index < max_steps):
        active = (~env.finished).cpu()
        observation = observation_of(env, obs, truth)
        pose = env.pose.clone()
        with torch.inference_mode():
            actions = controller(observation)
        obs, _, _, _ = env.step(actions)
        index += 1
        omega = env.commanded_omega(actions)
        yield RolloutStep(index, pose, observation, actions, omega, active)


class TrialLog:
    """Each trial's lateral deviation (and, with `record`, its poses), step by step: the same
    bookkeeping for every engine."""

    def __init__(self, params: torch.Tensor, pose: torch.Tensor, record: bool):
        n = params.shape[0]
        self.params = params.cpu()
        self.sum_sq = torch.zeros(n, dtype=torch.float64)
        self.max_dev = torch.zeros(n, dtype=torch.float64)
        self.samples = torch.zeros(n, dtype=torch.float64)
        self.poses = [pose.cpu().clone()] if record else None

    def step(self, pose: torch.Tensor, active: torch.Tensor) -> None:
        """After a step: `pose` (N, 3) now, `active` (N,) the trials that were running during it."""
        pose, active = pose.cpu(), active.cpu()
        deviation = F.lateral_offset(self.params, pose[:, 0], pose[:, 1]).abs()
        self.sum_sq += torch.where(active, deviation**2, 0.0)
        self.max_dev = torch.where(active, torch.maximum(self.max_dev, deviation), self.max_dev)
        self.samples += active.double()
        if self.poses is not None:
            self.poses.append(torch.where(active[:, None], pose, float("nan")))

    def results(self, env: CropRowEnv, names, length, success, pose, path_length, steps) -> dict[str, dict]:
        """{field name: {"trials", "summary"} (+ "poses", "params", "seeds")}; trial t of field k is
        environment t * len(names) + k."""
        per_env = {
            "success": success.cpu().numpy(),
            "distance": pose[:, 0].clamp(0.0, length).cpu().numpy(),
            "path_length": path_length.cpu().numpy(),
            "time": (steps.double() * env.dt).cpu().numpy(),
            "rms_lateral": torch.sqrt(self.sum_sq / self.samples.clamp_min(1)).numpy(),
            "max_lateral": self.max_dev.numpy(),
        }
        results = {}
        for k, name in enumerate(names):
            trial = {key: values[k :: len(names)] for key, values in per_env.items()}
            results[name] = {"trials": trial, "summary": summarize(trial)}
            if self.poses is not None:
                results[name]["poses"] = torch.stack(self.poses)[:, k :: len(names)].numpy()
                results[name]["params"] = env.params[k :: len(names)].cpu().numpy()
                results[name]["seeds"] = env.seeds[k :: len(names)].cpu().numpy()
        return results


def evaluation_env(
    controller: Controller, world: WorldConfig, fields: dict, trials: int, length: float, seed: int, *,
    device: str = "cpu", physics: str = "kinematic", physics_options: dict | None = None,
) -> tuple[CropRowEnv, list[str]]:
    """The evaluation-mode env holding every trial of every field (any engine starts from it: it draws
    the fields, seeds, starts and time caps), built for what `controller` reads, and the field names in
    environment order."""
    check_controller(controller)
    if not fields:
        raise ValueError("evaluation needs at least one field, got an empty field list")
    if trials < 1:
        raise ValueError(f"evaluation needs at least one trial, got {trials}")
    if not length > 0:
        raise ValueError(f"evaluation row length must be > 0, got {length}")
    names = list(fields)
    configs = tuple(replace(fields[name], row_length=float(length), seed=None) for name in names)
    env = CropRowEnv(
        EnvConfig(
            num_envs=trials * len(names),
            world=_world_for(controller, world, configs),
            fields=configs,
            inputs=controller.inputs or PolicyInputs(world.row_map),  # no actor's: tau = 3 maps of the world's
            mode="eval",
            expose_points=bool(controller.needs_points),
            seed=seed,
            device=device,
            physics=physics,
            physics_options=physics_options,
        )
    )
    return env, names


def _world_for(controller: Controller, world: WorldConfig, fields) -> WorldConfig:
    """`world` as `controller` reads it on `fields` (FieldConfigs): a trained policy's own row map
    (its `inputs`: preprocessing is part of the policy, whichever world judges it), and a scan cast
    only as far as its raw points are read (`points_range`, m)."""
    if controller.inputs is not None and controller.inputs.row_map != world.row_map:
        world = replace(world, row_map=controller.inputs.row_map)
    return _sensor_for(controller, world, max(max(as_pair(f.row_spacing)) for f in fields))


def _sensor_for(controller, world: WorldConfig, widest_rows: float | None = None) -> WorldConfig:
    """A controller that reads raw points only out to `points_range` m gets a scan cast only that far
    (`widest_rows`, m: the fields' widest row spacing; None: the world's field's).

    Exact for everything it reads, and for the row map too (its region lies within that range): only
    returns beyond it, which nobody reads, are dropped. A full 100 m cast with points costs about 4x a
    4 m one."""
    reach = controller.points_range
    if reach is None:
        return world
    rm = world.row_map
    widest_rows = max(as_pair(world.field.row_spacing)) if widest_rows is None else widest_rows
    y_lo, y_hi = rm.lateral_extent(widest_rows)  # a map in units of the row spacing widens with the rows
    roi = math.hypot(max(abs(rm.x_min), abs(rm.x_min + rm.x_length)), max(abs(y_lo), abs(y_hi)))
    limit = max(float(reach), roi + 0.5)
    if limit >= world.lidar.max_range:
        return world
    return replace(world, lidar=replace(world.lidar, max_range=limit))


def observation_of(env: CropRowEnv, obs, truth: bool = False) -> Observation:
    """What a controller is handed: the env's observation and its row maps and raw scan (and, for a
    privileged reference that asks with `truth`, the env's true state)."""
    return Observation(
        policy=obs,
        row_maps=env.history if env.inputs.observation == "row_map" else None,
        points=env.last_points,
        ring=env.lidar.ring if env.last_points is not None else None,
        dt=env.dt,
        truth=(
            {"pose": env.pose, "params": env.params, "robots": env.robots, "yaw_rate": env.omega_lagged,
             "omega_prev": env.omega_prev}
            if truth
            else None
        ),
    )


def summarize(trial: dict) -> dict:
    """Mean, sample std (ddof = 1) and a 95 % t-interval half-width of each per-trial figure."""
    out = {}
    for name, values in trial.items():
        v = np.asarray(values, dtype=np.float64)
        n = len(v)
        std = float(v.std(ddof=1)) if n > 1 else 0.0
        out[name] = {"mean": float(v.mean()), "std": std, "ci95": _t95(n) * std / math.sqrt(n) if n > 1 else 0.0}
    return out


def _t95(n: int) -> float:
    """Two-sided 95 % Student-t quantile for n - 1 degrees of freedom."""
    table = {
        1: 12.706,
        2: 4.303,
        3: 3.182,
        4: 2.776,
        5: 2.571,
        6: 2.447,
        7: 2.365,
        8: 2.306,
        9: 2.262,
        10: 2.228,
        11: 2.201,
        12: 2.179,
        13: 2.160,
        14: 2.145,
        15: 2.131,
        20: 2.086,
        30: 2.042,
        60: 2.000,
    }
    dof = n - 1
    if dof in table:
        return table[dof]
    keys = sorted(table)
    for lo, hi in zip(keys[:-1], keys[1:], strict=True):
        if lo < dof < hi:
            return table[lo] + (table[hi] - table[lo]) * (dof - lo) / (hi - lo)
    return 1.96
