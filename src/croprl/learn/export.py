"""`croprl export`: a trained policy as `policy.onnx` plus the JSON the robot runtime preprocesses by.

The ONNX graph is the actor's deterministic path, observation normalizer included (rsl-rl's running
mean and std with `actor.obs_normalization`; an identity without, as croprl's presets train), with a
dynamic batch axis: input "obs" (batch, tau * 30 * 30 [+ 1]) float32, the row-map history oldest
first as `CropRowEnv` flattens it (then the last action, for a policy trained with `env.last_command`:
`policy_io.actor_input`); output "actions" (batch, 1), the mean action a (omega = clip(a, -1, 1) *
omega_max; the runtime clips). rsl-rl's own exporter fixes the batch at 1, hence this one.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import warnings
from pathlib import Path

import torch

from croprl import __version__
from croprl.deploy.atomic import AtomicFiles, check_writable, write_bytes
from croprl.deploy.config import DeployConfig, SensorConfig
from croprl.policy.controller import load_policy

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
    return write_bytes(path, onnx_bytes(actor, observation_size))


def onnx_bytes(actor, observation_size: int) -> bytes:
    """The ONNX model of `export_onnx`, serialized in memory: the file is then written like every other result."""
    model = _MeanAction(actor).eval()
    example = torch.zeros(2, observation_size)
    # the exporter narrates every pass on stdout and logs that torchvision is absent; a CLI user wants one line
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        quiet.setLevel(logging.ERROR)
        program = torch.onnx.export(
            model,
            (example,),
            None,
            input_names=["obs"],
            output_names=["actions"],
            dynamic_shapes=({0: torch.export.Dim("batch", min=1)},),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
        quiet.setLevel(level)
    return program.model_proto.SerializeToString()


def check_finite(actor, checkpoint: str | Path) -> None:
    """A checkpoint whose weights hold NaN or inf (a diverged run) exports a policy that commands NaN:
    refused here, naming the tensor, instead of on the robot."""
    for name, tensor in actor.state_dict().items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise ValueError(
                f"{checkpoint}: tensor {name} holds {bad} NaN or infinite value(s) of {tensor.numel()}; "
                "a policy with them cannot drive, so it is not exported"
            )


def export_policy(run_or_checkpoint: str | Path, out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Write policy.onnx and policy.json for a run directory or checkpoint; returns their paths.

    The default output directory is the run directory (or the checkpoint's directory)."""
    loaded = load_policy(run_or_checkpoint)
    inputs = loaded.inputs
    if inputs.observation != "row_map":
        raise ValueError(
            f"{loaded.path} was trained on {inputs.observation!r} observations; only row-map policies can be exported"
        )
    check_finite(loaded.actor, loaded.path)
    world = loaded.world
    if out_dir is None:
        source = Path(run_or_checkpoint)
        out_dir = source if source.is_dir() else source.parent
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file: give a directory for policy.onnx and policy.json")
    onnx_path, json_path = out_dir / "policy.onnx", out_dir / "policy.json"
    check_writable(onnx_path, "--out")  # before the graph is built

    model = onnx_bytes(loaded.actor, inputs.actor_size())

    lidar, robot = world.lidar.nominal(), world.robot.nominal()  # the robot deployed: one, not a range
    config = DeployConfig(
        inputs=inputs,
        sensor=SensorConfig(
            elevations_deg=tuple(lidar.elevations_deg),
            rings=tuple(lidar.rings),
            min_range=lidar.min_range,
            max_range=lidar.max_range,
            mount_x=lidar.mount_x,
            mount_y=lidar.mount_y,
            mount_height=lidar.mount_height,
            model=lidar.model,
            ring_numbering=lidar.ring_numbering,
            sector_deg=tuple(lidar.sector_deg),
        ),
        speed=robot.speed,
        omega_max=robot.omega_max,
        control_dt=robot.control_dt,
        model_file=onnx_path.name,
        model_sha256=hashlib.sha256(model).hexdigest(),
        croprl_version=__version__,
        # no croprl world trains in corridors bounded on one side only: the robot stops there
        # (croprl.deploy.corridor). A world that does will say so here, from its own tree, never a flag
        one_sided_corridors=False,
        source={
            "checkpoint": str(loaded.path),
            "preset": loaded.config.get("preset"),
            "world": world.name,
            "world_config": world.to_dict(),
        },
    )
    # both or neither: over a working export, a failure here leaves the old pair as it was (and the
    # JSON, which names its model by hash, is replaced last)
    with AtomicFiles() as files:
        files.open(onnx_path).write(model)
        config.write(files.path(json_path))
    return onnx_path, json_path
