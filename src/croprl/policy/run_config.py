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

from croprl.config_spec import SettingError
from croprl.policy_io import INPUT_SETTINGS, PolicyInputs
from croprl.world import WorldConfig, legacy_world, world_from_dict

# the keys of cfg["env"] that say what the actor reads (`inputs_of`); the rest configure the env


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


def inputs_of(cfg: dict, world: WorldConfig | None = None) -> PolicyInputs:
    """What a run's actor reads: env.history, env.observation and env.last_command (a config from
    before it: false) with its world's row map (`world`, if the caller has it built already)."""
    env = cfg["env"]
    world = world_of(cfg) if world is None else world
    try:
        return PolicyInputs(
            world.row_map, history=env["history"], observation=env["observation"],
            last_command=env.get("last_command", False),
        )
    except SettingError as error:
        raise ValueError(f"config env.{error.name} {error.problem}") from None


def observation_size(cfg: dict) -> int:
    """Numbers in the actor's input: tau row maps, or tau raw scans of (x, y, z); then the last
    action, for an actor that reads it."""
    world = world_of(cfg)
    return inputs_of(cfg, world).actor_size(world.lidar.num_points)


def rsl_rl_config(cfg: dict) -> dict:
    """The dict rsl-rl's OnPolicyRunner and PPO.construct_algorithm take."""
    actor, critic = cfg["actor"], cfg["critic"]
    groups = {"actor": ["policy"], "critic": [critic["observation"]]}
    if cfg["algorithm"].get("rnd_cfg"):
        groups["rnd_state"] = ["policy"]  # RND's novelty is that of what the actor reads
    return {
        "num_steps_per_env": cfg["num_steps_per_env"],
        "save_interval": cfg["save_interval"],
        "check_for_nan": True,  # rsl-rl's default, stated: a NaN from the env stops training at once
        "logger": logger_config(cfg),
        "obs_groups": groups,
        "algorithm": copy.deepcopy(cfg["algorithm"]),
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(actor["hidden_dims"]),
            "activation": actor["activation"],
            "obs_normalization": bool(actor.get("obs_normalization", False)),  # configs before it: none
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
            "obs_normalization": bool(critic.get("obs_normalization", False)),
        },
        "multi_gpu": None,
    }


def logger_config(cfg: dict) -> str | dict:
    """rsl-rl's `logger`: "tensorboard", or its dict form for W&B and Neptune (its plain "wandb" and
    "neptune" strings are deprecated there), the project being the run's `logger_project`."""
    name = cfg.get("logger", "tensorboard")
    if name == "tensorboard":
        return name
    writer = {"wandb": "WandbLogWriter", "neptune": "NeptuneLogWriter"}[name]
    return {"class_name": f"rsl_rl.utils:{writer}", "project_name": cfg.get("logger_project", "croprl")}


def build_actor(cfg: dict, device: str = "cpu"):
    """The untrained actor a run's config describes (the shape its checkpoints' weights fit)."""
    from rsl_rl.models import MLPModel

    actor_cfg = dict(rsl_rl_config(cfg)["actor"])
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(1, observation_size(cfg))}, batch_size=[1])
    return MLPModel(obs, {"actor": ["policy"]}, "actor", 1, **actor_cfg).to(device)


def make_env(cfg: dict, rank: int = 0):
    """The training environment of a run: every key of cfg["env"] reaches `EnvConfig`, those of what the
    actor reads as its `inputs`."""
    from croprl.sim.env import CropRowEnv, EnvConfig

    world = world_of(cfg)
    options = {key: value for key, value in cfg["env"].items() if key not in INPUT_SETTINGS}
    try:
        env_cfg = EnvConfig(
            **options, inputs=inputs_of(cfg, world), world=world, seed=cfg["seed"] * 1000 + rank, device=cfg["device"]
        )
    except TypeError as error:  # an unknown key under env
        raise ValueError(f"config env: {error}") from None
    return CropRowEnv(env_cfg)
