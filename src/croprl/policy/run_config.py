"""A run's config, read: the world it trains in, its environment, rsl-rl's dict and its actor.

A run's config is a plain dict (rsl-rl style): the preset's values with the command line's
overrides, and the whole world tree under "world". Training, the controllers that drive a trained
actor, export and evaluation all rebuild what they need from it through these functions, so they
sit below all of them.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDict

from croprl.world import WorldConfig, legacy_world, world_from_dict


def world_of(cfg: dict) -> WorldConfig:
    """The world a run's config holds (a config from before whole trees: see `upgrade_config`)."""
    tree = cfg.get("world")
    if not isinstance(tree, dict):
        raise ValueError(f"the config names world {tree!r} but holds no world tree: upgrade it with upgrade_config")
    return world_from_dict(tree)


def upgrade_config(cfg: dict, source: str) -> dict:
    """A config as this version writes it. One saved before worlds were saved whole (its "world" a
    name, its field's f and A under "field", the time limit under "env") gets the tree of this
    version's built-in world, with a warning naming the values assumed (`world.legacy_world`)."""
    if isinstance(cfg.get("world"), dict):
        return cfg
    cfg = copy.deepcopy(cfg)
    cfg["world"] = legacy_world(cfg, source).to_dict()
    cfg.pop("field", None)
    cfg.get("env", {}).pop("episode_time", None)
    return cfg


def reads_last_command(cfg: dict) -> bool:
    """Whether a run's actor reads its last action after the frames (configs before it: no)."""
    return bool(cfg["env"].get("last_command", False))


def observation_size(cfg: dict) -> int:
    """Numbers in the actor's input: tau row maps, or tau raw scans of (x, y, z); then the last
    action, for an actor that reads it."""
    world, env = world_of(cfg), cfg["env"]
    if env["observation"] == "row_map":
        frame = world.row_map.cells_x * world.row_map.cells_y
    else:
        frame = world.lidar.num_points * 3
    return int(env["history"]) * frame + int(reads_last_command(cfg))


def rsl_rl_config(cfg: dict) -> dict:
    """The dict rsl-rl's OnPolicyRunner and PPO.construct_algorithm take."""
    actor, critic = cfg["actor"], cfg["critic"]
    return {
        "num_steps_per_env": cfg["num_steps_per_env"],
        "save_interval": cfg["save_interval"],
        "check_for_nan": True,  # rsl-rl's default, stated: a NaN from the env stops training at once
        "logger": "tensorboard",
        "obs_groups": {"actor": ["policy"], "critic": [critic["observation"]]},
        "algorithm": copy.deepcopy(cfg["algorithm"]),
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(actor["hidden_dims"]),
            "activation": actor["activation"],
            "distribution_cfg": {
                "class_name": "GaussianDistribution",
                "init_std": actor["init_std"],
                "std_range": [max(actor["min_std"], 1e-6), 1e6],
            },
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(critic["hidden_dims"]),
            "activation": critic["activation"],
        },
        "multi_gpu": None,
    }


def build_actor(cfg: dict, device: str = "cpu"):
    """The untrained actor a run's config describes (the shape its checkpoints' weights fit)."""
    from rsl_rl.models import MLPModel

    actor_cfg = dict(rsl_rl_config(cfg)["actor"])
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(1, observation_size(cfg))}, batch_size=[1])
    return MLPModel(obs, {"actor": ["policy"]}, "actor", 1, **actor_cfg).to(device)


def make_env(cfg: dict, rank: int = 0):
    """The training environment of a run: every key of cfg["env"] reaches `EnvConfig`."""
    from croprl.sim.env import CropRowEnv, EnvConfig

    try:
        env_cfg = EnvConfig(**cfg["env"], world=world_of(cfg), seed=cfg["seed"] * 1000 + rank, device=cfg["device"])
    except TypeError as error:  # an unknown key under env
        raise ValueError(f"config env: {error}") from None
    return CropRowEnv(env_cfg)
