"""`croprl export`: a trained policy as `policy.onnx` plus the JSON the robot runtime preprocesses by.

The ONNX graph is the actor's deterministic path, observation normalizer included (an identity for
croprl's presets, which train without one), with a dynamic batch axis: input "obs" (batch,
tau * 30 * 30 [+ 1]) float32, the row-map history oldest first as `CropRowEnv` flattens it (then
the last action, for a policy trained with `env.last_command`: `policy_io.actor_input`); output
"actions" (batch, 1), the mean action a (omega = clip(a, -1, 1) * omega_max; the runtime clips).
rsl-rl's own exporter fixes the batch at 1, hence this one.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path

import torch

from croprl import __version__
from croprl.controllers.policy import load_policy
from croprl.deploy.config import DeployConfig, SensorConfig, sha256_of

OPSET = 18


class _MeanAction(torch.nn.Module):
    """Normalizer -> MLP -> deterministic output: what `actor(obs)` computes without sampling."""

    def __init__(self, actor):
        super().__init__()
        self.onnx_model = actor.as_onnx(verbose=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.onnx_model(obs)


def export_onnx(actor, observation_size: int, path: str | Path) -> Path:
    """The actor's mean action (normalizer included) as ONNX: "obs" (batch, size) -> "actions" (batch, 1)."""
    model = _MeanAction(actor).eval()
    example = torch.zeros(2, observation_size)
    # the exporter narrates every pass on stdout and logs that torchvision is absent; a CLI user wants one line
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        quiet.setLevel(logging.ERROR)
        torch.onnx.export(
            model,
            (example,),
            path,
            input_names=["obs"],
            output_names=["actions"],
            dynamic_shapes=({0: torch.export.Dim("batch", min=1)},),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
        quiet.setLevel(level)
    return Path(path)


def export_policy(run_or_checkpoint: str | Path, out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Write policy.onnx and policy.json for a run directory or checkpoint; returns their paths.

    The default output directory is the run directory (or the checkpoint's directory)."""
    loaded = load_policy(run_or_checkpoint)
    if loaded.observation != "row_map":
        raise ValueError(
            f"{loaded.path} was trained on {loaded.observation!r} observations; only row-map policies can be exported"
        )
    world = loaded.world
    if out_dir is None:
        source = Path(run_or_checkpoint)
        out_dir = source if source.is_dir() else source.parent
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file: give a directory for policy.onnx and policy.json")
    out_dir.mkdir(parents=True, exist_ok=True)
    onnx_path, json_path = out_dir / "policy.onnx", out_dir / "policy.json"

    size = loaded.history * world.row_map.cells_x * world.row_map.cells_y + int(loaded.last_command)
    export_onnx(loaded.actor, size, onnx_path)

    lidar, robot = world.lidar.nominal(), world.robot.nominal()  # the robot deployed: one, not a range
    config = DeployConfig(
        row_map=world.row_map,
        sensor=SensorConfig(
            elevations_deg=tuple(lidar.elevations_deg),
            rings=tuple(lidar.rings),
            min_range=lidar.min_range,
            max_range=lidar.max_range,
            mount_x=lidar.mount_x,
            mount_y=lidar.mount_y,
            mount_height=lidar.mount_height,
        ),
        history=loaded.history,
        speed=robot.speed,
        omega_max=robot.omega_max,
        control_dt=robot.control_dt,
        model_file=onnx_path.name,
        model_sha256=sha256_of(onnx_path),
        observation_size=size,
        croprl_version=__version__,
        last_command=loaded.last_command,
        source={
            "checkpoint": str(loaded.path),
            "preset": loaded.config.get("preset"),
            "world": world.name,
            "world_config": world.to_dict(),
        },
    )
    config.write(json_path)
    return onnx_path, json_path
