"""An untrained policy in a trained run's format: something to export and replay without training.

The tests and CI's recording need a policy that `croprl export` accepts and that drives the
simulator for a few dozen scans; a randomly initialised actor of the cpu preset's shape is one.
"""

from __future__ import annotations

from pathlib import Path

import torch

from croprl.learn import presets
from croprl.policy.checkpoint import save_checkpoint
from croprl.policy.run_config import build_actor


def small_checkpoint(
    path: str | Path, seed: int = 0, hidden: tuple[int, ...] = (64, 32), field: dict | None = None,
    last_command: bool = False, row_map: dict | None = None,
):
    """A randomly initialised actor in the cpu preset's format, saved as a checkpoint at `path`;
    `field` and `row_map` override the world's field and row-map parameters ({"amplitude": 0.0},
    {"spacing_reference": 0.7}, say); `last_command`, an actor that also reads its last action
    (`env.last_command`)."""
    overrides = {"actor.hidden_dims": list(hidden), "env.last_command": last_command,
                 **{f"world.field.{k}": v for k, v in (field or {}).items()},
                 **{f"world.row_map.{k}": v for k, v in (row_map or {}).items()}}
    cfg = presets.resolve("cpu", overrides)
    torch.manual_seed(seed)
    actor = build_actor(cfg)
    return save_checkpoint({"actor_state_dict": actor.state_dict(), "config": cfg, "iteration": 0}, path)
