"""A trained rsl-rl actor as a controller, and loading one from a run directory or checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from croprl.policy.checkpoint import CheckpointError, load_checkpoint
from croprl.policy.run_config import build_actor, reads_last_command, upgrade_config, world_of
from croprl.policy_io import actor_input
from croprl.rowmap import RowMapConfig
from croprl.world import WorldConfig


class PolicyController:
    """An rsl-rl actor: mean actions, or actions sampled from its Gaussian as the paper did.

    An actor trained with `env.last_command` also reads its own last action: the controller keeps
    it, as the robot's runtime does (`croprl.deploy.RowFollower`), and appends it to the env's row
    maps with the env's own code (`policy_io.actor_input`), 0 at the start of a rollout.

    `row_map` is the row map the actor was trained on: part of the policy, as its policy.json is on
    the robot, so that an evaluation in another world still draws the maps it reads (None: the
    world's)."""

    needs_points = False

    def __init__(
        self, actor, sampled: bool, seed: int = 0, last_command: bool = False, row_map: RowMapConfig | None = None
    ):
        self.actor, self.sampled, self.seed, self.last_command = actor, sampled, seed, last_command
        self.row_map = row_map
        self.generator = torch.Generator().manual_seed(seed)
        self.last_action: torch.Tensor | None = None

    @classmethod
    def for_run(cls, actor, cfg: dict, sampled: bool, seed: int = 0) -> PolicyController:
        """The controller of an actor that the run `cfg` trained: it feeds what that run's actor read."""
        return cls(
            actor, sampled=sampled, seed=seed, last_command=reads_last_command(cfg), row_map=world_of(cfg).row_map
        )

    def reset(self, num_envs: int, device) -> None:
        self.generator = torch.Generator().manual_seed(self.seed)
        self.last_action = torch.zeros(num_envs, device=device) if self.last_command else None

    def __call__(self, observation) -> torch.Tensor:
        obs = observation.policy if hasattr(observation, "policy") else observation
        if self.last_command:
            if self.last_action is None or self.last_action.shape[0] != obs.batch_size[0]:
                raise RuntimeError("PolicyController.reset(num_envs, device) must come before the first step")
            obs = TensorDict({"policy": actor_input(obs["policy"], self.last_action)}, batch_size=obs.batch_size)
        actions = self.actor(obs)
        if self.sampled:
            self.actor.distribution.update(actions)
            noise = torch.randn(actions.shape, generator=self.generator).to(actions.device)
            actions = actions + self.actor.output_std * noise
        if self.last_command:
            self.last_action = actions.reshape(-1).clip(-1.0, 1.0)
        return actions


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

    @property
    def world(self) -> WorldConfig:
        """The world the run trained in, as its checkpoint saved it."""
        return world_of(self.config)

    @property
    def last_command(self) -> bool:
        """Whether the actor reads its last action after the row maps (`env.last_command`)."""
        return reads_last_command(self.config)

    def controller(self, sampled: bool, seed: int = 0) -> PolicyController:
        return PolicyController.for_run(self.actor, self.config, sampled=sampled, seed=seed)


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
    """Rebuild the actor a croprl run trained, from its checkpoint's weights and config (its world
    included: a checkpoint from before whole world trees loads with a warning naming what it assumes)."""
    ckpt = checkpoint_path(path)
    payload = load_checkpoint(ckpt, map_location=device)
    for key in ("actor_state_dict", "config"):
        if key not in payload:
            raise CheckpointError(f"{ckpt} is not a croprl policy checkpoint (no {key!r})")
    try:
        cfg = upgrade_config(payload["config"], str(ckpt))
        actor = build_actor(cfg, device)
    except (KeyError, TypeError, AttributeError) as error:
        raise CheckpointError(f"{ckpt}: its config is not a croprl training config ({error!r})") from error
    except ValueError as error:
        raise CheckpointError(f"{ckpt}: {error}") from error
    try:
        actor.load_state_dict(payload["actor_state_dict"], strict=True)
    except RuntimeError as error:
        raise CheckpointError(
            f"{ckpt}: the weights do not fit the actor its config describes ({str(error).splitlines()[0]})"
        ) from error
    actor.eval()
    return LoadedPolicy(actor=actor, config=cfg, path=ckpt)
