"""A trained rsl-rl actor as a controller, and loading one from a run directory or checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from croprl.checkpoint import CheckpointError, load_checkpoint


class PolicyController:
    """An rsl-rl actor: mean actions, or actions sampled from its Gaussian as the paper did."""

    needs_points = False

    def __init__(self, actor, sampled: bool, seed: int = 0):
        self.actor, self.sampled, self.seed = actor, sampled, seed
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int, device) -> None:
        self.generator = torch.Generator().manual_seed(self.seed)

    def __call__(self, observation) -> torch.Tensor:
        obs = observation.policy if hasattr(observation, "policy") else observation
        mean = self.actor(obs)
        if not self.sampled:
            return mean
        self.actor.distribution.update(mean)
        noise = torch.randn(mean.shape, generator=self.generator).to(mean.device)
        return mean + self.actor.output_std * noise


@dataclass
class LoadedPolicy:
    actor: MLPModel
    config: dict  # the run's resolved training config
    path: Path  # the checkpoint read

    @property
    def history(self) -> int:
        return int(self.config["env"]["history"])

    @property
    def observation(self) -> str:
        return str(self.config["env"]["observation"])

    def controller(self, sampled: bool, seed: int = 0) -> PolicyController:
        return PolicyController(self.actor, sampled=sampled, seed=seed)


def checkpoint_path(path: str | Path) -> Path:
    """A run directory's policy (its best checkpoint, else policy.pt), or the checkpoint named."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / "checkpoints" / "best.pt", path / "policy.pt", path / "checkpoints" / "latest.pt"):
            if candidate.is_file():
                return candidate
        raise CheckpointError(f"{path} holds no croprl policy (no checkpoints/best.pt, policy.pt or latest.pt)")
    if not path.exists():
        raise CheckpointError(f"policy {path} does not exist")
    return path


def load_policy(path: str | Path, device: str = "cpu") -> LoadedPolicy:
    """Rebuild the actor a croprl run trained, from its checkpoint's weights and config."""
    from croprl.train import rsl_rl_config, world_of

    ckpt = checkpoint_path(path)
    payload = load_checkpoint(ckpt, map_location=device)
    for key in ("actor_state_dict", "config"):
        if key not in payload:
            raise CheckpointError(f"{ckpt} is not a croprl policy checkpoint (no {key!r})")
    cfg = payload["config"]
    try:
        env, world = cfg["env"], world_of(cfg)
        if env["observation"] == "row_map":
            frame = world.row_map.shape[0] * world.row_map.shape[1]
        else:
            frame = world.lidar.num_points * 3
        actor_cfg = dict(rsl_rl_config(cfg)["actor"])
    except (KeyError, TypeError) as error:
        raise CheckpointError(f"{ckpt}: its config is not a croprl training config ({error!r})") from error
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(1, env["history"] * frame)}, batch_size=[1])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 1, **actor_cfg).to(device)
    try:
        actor.load_state_dict(payload["actor_state_dict"], strict=True)
    except RuntimeError as error:
        raise CheckpointError(
            f"{ckpt}: the weights do not fit the actor its config describes ({str(error).splitlines()[0]})"
        ) from error
    actor.eval()
    return LoadedPolicy(actor=actor, config=cfg, path=ckpt)
