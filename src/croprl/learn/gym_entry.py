"""`gym.make_vec("croprl/CropRow-v0", ...)`'s entry point: the Gymnasium env in a preset's settings.

`croprl.sim.gym_env` registers the id on import and names this function by string, so the env layer
imports nothing of training; a preset (plain data) is training's.
"""

from __future__ import annotations

from pathlib import Path

from croprl.learn.presets import PRESETS
from croprl.policy_io import INPUT_SETTINGS
from croprl.sim.gym_env import CropRowVectorEnv, make_vector_env
from croprl.world import WorldConfig


def make_vec(
    num_envs: int = 1,
    world: str | Path | WorldConfig | None = None,
    preset: str | None = None,
    render_mode: str | None = None,
    **settings,
) -> CropRowVectorEnv:
    """`num_envs` environments of `world` (default: the preset's, else `default`) reading what
    `preset`'s actor reads (its env settings history, observation, last_command); `settings` may set
    those three and any other EnvConfig value, over the preset's."""
    if preset is not None:
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
        env = PRESETS[preset]["env"]
        settings = {key: env[key] for key in INPUT_SETTINGS if key in env} | settings
        world = PRESETS[preset]["world"] if world is None else world
    return make_vector_env(num_envs=num_envs, world=world, render_mode=render_mode, **settings)
