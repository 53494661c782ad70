"""Evaluation by SPEC.md's protocol: each trial on its own field, from x = 0 to the end of its row.

`evaluate` drives any controller (a function from the observation TensorDict to actions) through an
evaluation-mode `CropRowEnv` and returns per-trial figures and their summary: success rate, distance
along the row (the primary figure), path length, simulated time, RMS and max lateral deviation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from croprl import field as F
from croprl.env import CropRowEnv, EnvConfig
from croprl.world import WorldConfig

Controller = Callable[[object], torch.Tensor]


def evaluate(
    controller: Controller,
    world: WorldConfig,
    field: F.FieldConfig | None = None,
    trials: int = 15,
    length: float = 100.0,
    seed: int = 0,
    history: int = 3,
    observation: str = "row_map",
    device: str = "cpu",
) -> dict:
    """Run `trials` evaluation episodes on rows of `length` m of `field` (default: the world's)."""
    if trials < 1:
        raise ValueError(f"evaluation needs at least one trial, got {trials}")
    if not length > 0:
        raise ValueError(f"evaluation row length must be > 0, got {length}")
    field = replace(field or world.field, row_length=float(length), seed=None)
    env = CropRowEnv(
        EnvConfig(
            num_envs=trials,
            world=world,
            fields=(field,),
            history=history,
            observation=observation,
            mode="eval",
            expose_points=False,
            seed=seed,
            device=device,
        )
    )
    obs = env.get_observations()
    sum_sq = torch.zeros(trials, dtype=torch.float64)
    max_dev = torch.zeros(trials, dtype=torch.float64)
    samples = torch.zeros(trials, dtype=torch.float64)
    while not bool(env.finished.all()):
        active = (~env.finished).cpu()
        with torch.inference_mode():
            actions = controller(obs)
        obs, _, _, _ = env.step(actions)
        x, y = env.pose[:, 0].cpu(), env.pose[:, 1].cpu()
        a, f = env.params[:, F.AMPLITUDE].cpu(), env.params[:, F.FREQUENCY].cpu()
        deviation = (y - a * torch.sin(f * x)).abs()
        sum_sq += torch.where(active, deviation**2, 0.0)
        max_dev = torch.where(active, torch.maximum(max_dev, deviation), max_dev)
        samples += active.double()
    trial = {
        "success": env.success.cpu().numpy(),
        "distance": env.pose[:, 0].clamp(0.0, length).cpu().numpy(),
        "path_length": env.path_length.cpu().numpy(),
        "time": (env.episode_length_buf.double() * env.dt).cpu().numpy(),
        "rms_lateral": torch.sqrt(sum_sq / samples.clamp_min(1)).numpy(),
        "max_lateral": max_dev.numpy(),
    }
    return {"trials": trial, "summary": summarize(trial)}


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
