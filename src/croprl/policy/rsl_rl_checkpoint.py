"""A checkpoint that rsl-rl's own `OnPolicyRunner.save` wrote (`model_<it>.pt`), read as a croprl policy.

Such a file holds the actor's weights, the critic's, the optimizer's state and `iter`, and no
croprl config: not the world it trained in, nor what its actor read. The world is given (`croprl
eval --policy model_100.pt --world W`); the rest is read off the weights where they tell it, and
otherwise is what croprl's presets and rsl-rl use by default:

    hidden dims          the MLP's Linear layers
    observation normalization   an `obs_normalizer` among the weights (rsl-rl's `obs_normalization`)
    std parameterization `distribution.std_param` (scalar) or `log_std_param` (log)
    history, row maps or raw scans, last action
                         the first layer's input width, checked against the world's frame size:
                         tau frames of its row map (or of raw scans), plus 1 for the last action;
                         where several fit, the presets' history (3) first, then row maps, then
                         no last action
    activation           ELU (rsl-rl's default and every preset's: weights do not say)

A width that no history of the world's frames makes is one line naming both sizes.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from croprl.policy.checkpoint import CheckpointError
from croprl.policy_io import PolicyInputs
from croprl.world import WorldConfig, load_world

ACTIVATION = "elu"  # rsl-rl's MLPModel default, and every croprl preset's


def is_rsl_rl_checkpoint(path: str | Path) -> bool:
    """Whether `path` is a checkpoint rsl-rl's own runner saved: its keys, no croprl marker. Memory-mapped,
    so a croprl checkpoint is not read twice; anything unreadable is left to `load_checkpoint` to explain."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:
        return False
    return isinstance(payload, dict) and "format" not in payload and {"actor_state_dict", "iter"} <= set(payload)


def load_rsl_rl_policy(path: Path, world: str | Path | WorldConfig | None, device: str = "cpu"):
    """The croprl `LoadedPolicy` of a plain rsl-rl checkpoint, in `world` (a built-in name, a world
    file or a WorldConfig): its config is croprl's form of what was read off the weights."""
    from croprl.policy.controller import LoadedPolicy

    if world is None:
        raise CheckpointError(
            f"{path} is a plain rsl-rl checkpoint (rsl-rl's own save: no croprl config in it): --world is needed "
            "to say the world it was trained in"
        )
    world = world if isinstance(world, WorldConfig) else load_world(world)
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:
        raise CheckpointError(f"{path} is not a readable rsl-rl checkpoint ({type(error).__name__})") from error
    weights = payload["actor_state_dict"]
    layers = _linear_layers(path, weights)
    width, outputs = layers[0][1], layers[-1][0]
    if outputs != 1:
        raise CheckpointError(
            f"{path}: its actor's last layer gives {outputs} numbers; croprl reads rsl-rl actors with a Gaussian "
            "output of one action (the yaw rate), as its own PPO trains them"
        )
    std_type = "log" if "distribution.log_std_param" in weights else "scalar"
    inputs = infer_inputs(width, world, path)
    cfg = {
        "preset": None,
        "rsl_rl_checkpoint": {"iter": int(payload["iter"]), "std_type": std_type},
        "world": world.to_dict(),
        "env": {"history": inputs.history, "observation": inputs.observation, "last_command": inputs.last_command},
        "actor": {
            "hidden_dims": [rows for rows, _ in layers[:-1]],
            "activation": ACTIVATION,
            "init_std": 1.0,
            "min_std": 0.0,
            "obs_normalization": "obs_normalizer._mean" in weights,
        },
    }
    actor = build_rsl_rl_actor(cfg, width, device)
    try:
        actor.load_state_dict(weights, strict=True)
    except RuntimeError as error:
        raise CheckpointError(
            f"{path}: its weights are not those of an rsl-rl MLPModel actor croprl can read "
            f"({str(error).splitlines()[0]})"
        ) from error
    actor.eval()
    return LoadedPolicy(actor=actor, config=cfg, path=path)


def _linear_layers(path: Path, weights: dict) -> list[tuple[int, int]]:
    """(out, in) of the actor MLP's Linear layers, in order."""
    shapes = {}
    for name, tensor in weights.items():
        parts = name.split(".")
        if len(parts) == 3 and parts[0] == "mlp" and parts[2] == "weight" and parts[1].isdigit():
            shapes[int(parts[1])] = tuple(tensor.shape)
    if not shapes or any(len(shape) != 2 for shape in shapes.values()):
        raise CheckpointError(f"{path}: its actor_state_dict holds no rsl-rl MLP (mlp.<i>.weight matrices)")
    return [shapes[i] for i in sorted(shapes)]


def infer_inputs(width: int, world: WorldConfig, path: Path | str = "the checkpoint") -> PolicyInputs:
    """What an actor whose first layer takes `width` numbers reads in `world`: tau frames of its row
    map (or raw scans), then perhaps its last action; the presets' history first where several fit."""
    preferred = PolicyInputs(world.row_map)
    fits = []
    for observation in ("row_map", "points"):
        frame = PolicyInputs(world.row_map, observation=observation).frame_size(world.lidar.num_points)
        for last_command in (False, True):
            history, rest = divmod(width - int(last_command), frame)
            if history >= 1 and rest == 0:
                fits.append(PolicyInputs(world.row_map, history, observation, last_command))
    if not fits:
        rm = world.row_map
        raise CheckpointError(
            f"{path}: its actor reads {width} numbers, but the {world.name} world's observation is "
            f"{preferred.actor_size()} ({preferred.history} row maps of {rm.cells_x} x {rm.cells_y} cells; one "
            f"raw scan is {3 * world.lidar.num_points}), and no count of its frames, with or without the last "
            f"action, makes {width}: give the world the policy was trained in"
        )
    # 3 raw scans are as many numbers as 72 row maps: the presets' history first, then row maps, then no last action
    fits.sort(key=lambda i: (i.history != preferred.history, i.observation != "row_map", i.last_command))
    return fits[0]


def build_rsl_rl_actor(cfg: dict, width: int, device: str = "cpu"):
    """The rsl-rl MLPModel actor `load_rsl_rl_policy`'s config describes, taking `width` numbers."""
    from rsl_rl.models import MLPModel

    actor = cfg["actor"]
    obs = TensorDict({"policy": torch.zeros(1, width)}, batch_size=[1])
    distribution = {
        "class_name": "GaussianDistribution",
        "init_std": actor["init_std"],
        "std_type": cfg["rsl_rl_checkpoint"]["std_type"],
    }
    return MLPModel(
        obs, {"actor": ["policy"]}, "actor", 1, hidden_dims=actor["hidden_dims"], activation=actor["activation"],
        obs_normalization=actor["obs_normalization"], distribution_cfg=distribution,
    ).to(device)
