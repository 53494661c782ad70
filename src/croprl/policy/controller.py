"""A trained rsl-rl actor as a controller, and loading one from a run directory or checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import torch
from rsl_rl.models import MLPModel

from croprl.controllers import Controller, Observation
from croprl.policy.checkpoint import CheckpointError, load_checkpoint
from croprl.policy.rsl_rl_checkpoint import is_rsl_rl_checkpoint, load_rsl_rl_policy
from croprl.policy.run_config import build_actor, inputs_of, upgrade_config, world_of
from croprl.policy_io import PolicyInputs
from croprl.world import WorldConfig


class PolicyController(Controller):
    """An rsl-rl actor: mean actions, or actions sampled from its Gaussian as the paper did.

    `inputs` is what the actor was trained to read, and part of the policy, as its policy.json is on
    the robot: evaluation builds its env from them (`croprl.evaluate.protocol`), so that the env
    hands the actor its whole input, drawn with its own row map in whatever world judges it, and,
    for an actor trained with `env.last_command`, its last action appended by the same code as in
    training (`CropRowEnv`, through `policy_io`)."""

    def __init__(self, actor, inputs: PolicyInputs, sampled: bool, seed: int = 0):
        if not isinstance(inputs, PolicyInputs):
            raise ValueError(f"PolicyController.inputs must be a policy_io.PolicyInputs, got {inputs!r}")
        self.actor, self.inputs, self.sampled, self.seed = actor, inputs, sampled, seed
        # a raw scan's width is the sensor's: only the actor itself knows it
        self.input_width = inputs.actor_size() if inputs.observation == "row_map" else None
        self.generator = torch.Generator().manual_seed(seed)

    @classmethod
    def for_run(cls, actor, cfg: dict, sampled: bool, seed: int = 0) -> PolicyController:
        """The controller of an actor that the run `cfg` trained: it reads what that run's actor read."""
        return cls(actor, inputs_of(cfg), sampled=sampled, seed=seed)

    def reset(self, num_envs: int, device) -> None:
        self.generator = torch.Generator().manual_seed(self.seed)

    def __call__(self, observation) -> torch.Tensor:
        obs = observation.policy if isinstance(observation, Observation) else observation
        width = obs["policy"].shape[-1]
        if self.input_width is not None and width != self.input_width:
            last = " and its last action" if self.inputs.last_command else ""
            raise ValueError(
                f"this policy reads {self.input_width} numbers ({self.inputs.history} row maps{last}), the "
                f"observation holds {width}: drive it in an env built from its inputs "
                "(EnvConfig(inputs=controller.inputs), as croprl.evaluate.protocol does)"
            )
        actions = self.actor(obs)
        if self.sampled:
            self.actor.distribution.update(actions)
            noise = torch.randn(actions.shape, generator=self.generator).to(actions.device)
            actions = actions + self.actor.output_std * noise
        return actions


@dataclass
class LoadedPolicy:
    actor: MLPModel
    config: dict  # the run's resolved training config
    path: Path  # the checkpoint read

    @property
    def world(self) -> WorldConfig:
        """The world the run trained in, as its checkpoint saved it."""
        return world_of(self.config)

    @cached_property
    def inputs(self) -> PolicyInputs:
        """What the actor reads: its frames, their row map and whether its last action follows them."""
        return inputs_of(self.config)

    def controller(self, sampled: bool, seed: int = 0) -> PolicyController:
        return PolicyController(self.actor, self.inputs, sampled=sampled, seed=seed)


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


def load_policy(path: str | Path, device: str = "cpu", world: str | Path | WorldConfig | None = None) -> LoadedPolicy:
    """Rebuild the actor a croprl run trained, from its checkpoint's weights and config (its world
    included: a checkpoint from before whole world trees loads with a warning naming what it assumes).
    A plain rsl-rl checkpoint (its own runner's model_<it>.pt) carries no config: it is read in `world`
    (`croprl.policy.rsl_rl_checkpoint`); a croprl checkpoint ignores `world`, its own is in it."""
    ckpt = checkpoint_path(path)
    if is_rsl_rl_checkpoint(ckpt):
        return load_rsl_rl_policy(ckpt, world, device)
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
