"""The deployment config: everything the robot needs to preprocess a scan exactly as in training.

`croprl export` writes it as JSON beside `policy.onnx`; `RowFollower` reads it. It repeats what the
training config fixed (row map, history, speed, omega limit, sensor channels, mount and minimum
range) so that the robot runtime needs neither PyTorch nor the training code, and it names the ONNX
file by its SHA-256 so that a JSON beside the wrong model is refused instead of driving wrongly.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from croprl.rowmap import RowMapConfig

FORMAT = "croprl-deploy-1"


class DeployConfigError(ValueError):
    """A deployment JSON or ONNX model that cannot be used, or that do not belong together."""


@dataclass(frozen=True)
class SensorConfig:
    elevations_deg: tuple[float, ...]  # deg, per ring: ring r looks at elevations_deg[r] (ring 0 lowest)
    rings: tuple[int, ...]  # the rings the policy reads (the middle four of a VLP-16)
    min_range: float  # m, returns nearer than this are dropped, as in training
    max_range: float  # m
    mount_x: float  # m, sensor position in the robot frame
    mount_y: float  # m
    mount_height: float  # m, above the ground: the row map's height band is relative to it


@dataclass(frozen=True)
class DeployConfig:
    row_map: RowMapConfig
    sensor: SensorConfig
    history: int  # tau, row maps in the observation, oldest first
    speed: float  # m/s, the constant forward speed the policy was trained at
    omega_max: float  # rad/s, omega = clip(action, -1, 1) * omega_max
    control_dt: float  # s, one scan per control step in training
    model_file: str  # the ONNX file, relative to the JSON
    model_sha256: str
    observation_size: int  # history * cells_x * cells_y (+ 1 with last_command), the ONNX input width
    croprl_version: str
    # the policy also reads its last action, clip(a, -1, 1), after the maps (0 after a fresh history)
    last_command: bool = False
    source: dict = field(default_factory=dict)  # where it came from: checkpoint, iteration, preset, world

    def __post_init__(self):
        if not isinstance(self.last_command, bool):
            raise DeployConfigError(f"last_command must be true or false, got {self.last_command!r}")
        expected = self.history * self.row_map.cells_x * self.row_map.cells_y + int(self.last_command)
        if self.observation_size != expected:
            last = " + 1 (the last action)" if self.last_command else ""
            raise DeployConfigError(
                f"observation_size {self.observation_size} != history {self.history} x row map "
                f"{self.row_map.cells_x} x {self.row_map.cells_y}{last} = {expected}"
            )
        for name in ("speed", "omega_max", "control_dt"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise DeployConfigError(f"{name} must be a finite number > 0, got {value!r}")
        s = self.sensor
        if not s.rings or any(not 0 <= r < len(s.elevations_deg) for r in s.rings):
            raise DeployConfigError(f"sensor.rings {s.rings} must index sensor.elevations_deg")
        if not 0 <= s.min_range < s.max_range:
            raise DeployConfigError(f"sensor.min_range {s.min_range} must be in [0, max_range {s.max_range})")

    def to_json(self) -> str:
        body = {"format": FORMAT, **asdict(self)}
        return json.dumps(body, indent=2) + "\n"

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_json())
        return path

    @staticmethod
    def read(path: str | Path) -> DeployConfig:
        path = Path(path)
        try:
            body = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise DeployConfigError(f"{path} is not a readable deployment JSON ({error})") from error
        return DeployConfig.from_dict(body, where=str(path))

    @staticmethod
    def from_dict(body: dict, where: str = "deployment config") -> DeployConfig:
        if not isinstance(body, dict) or body.get("format") != FORMAT:
            raise DeployConfigError(f"{where} is not a croprl deployment config (no format {FORMAT!r})")
        try:
            return DeployConfig(
                row_map=RowMapConfig(**body["row_map"]),
                sensor=SensorConfig(
                    **{
                        **body["sensor"],
                        "elevations_deg": tuple(body["sensor"]["elevations_deg"]),
                        "rings": tuple(body["sensor"]["rings"]),
                    }
                ),
                history=int(body["history"]),
                speed=float(body["speed"]),
                omega_max=float(body["omega_max"]),
                control_dt=float(body["control_dt"]),
                model_file=str(body["model_file"]),
                model_sha256=str(body["model_sha256"]),
                observation_size=int(body["observation_size"]),
                croprl_version=str(body["croprl_version"]),
                last_command=body.get("last_command", False),  # JSON written before it: maps only
                source=dict(body.get("source", {})),
            )
        except DeployConfigError:
            raise
        except (KeyError, TypeError, ValueError) as error:
            raise DeployConfigError(f"{where}: missing or malformed entry ({type(error).__name__}: {error})") from error


def sha256_of(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def find_config(policy: str | Path) -> tuple[DeployConfig, Path]:
    """The deployment config and ONNX path for `policy`: the .onnx file, its JSON, or their directory."""
    policy = Path(policy)
    if policy.is_dir():
        policy = policy / "policy.json"
    elif policy.suffix == ".onnx":
        policy = policy.with_suffix(".json")
    if not policy.is_file():
        raise DeployConfigError(f"no deployment JSON at {policy} (write one with `croprl export`)")
    config = DeployConfig.read(policy)
    model = policy.parent / config.model_file
    if not model.is_file():
        raise DeployConfigError(f"{policy} names model {config.model_file}, which is not beside it")
    digest = sha256_of(model)
    if digest != config.model_sha256:
        raise DeployConfigError(
            f"{model} does not match {policy}: SHA-256 {digest[:12]}... but the JSON was written for "
            f"{config.model_sha256[:12]}... (export the policy again)"
        )
    return config, model
