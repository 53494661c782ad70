"""The deployment config: everything the robot needs to preprocess a scan exactly as in training.

`croprl export` writes it as JSON beside `policy.onnx`; `RowFollower` reads it. It is what the policy
reads (`policy_io.PolicyInputs`: its row map, history and last command, as in training) plus the model
file and its hash, and the robot and sensor numbers training fixed (speed, omega limit, sensor
channels, mount and minimum range), so that the robot runtime needs neither PyTorch nor the training
code; it names the ONNX file by its SHA-256 so that a JSON beside the wrong model is refused instead
of driving wrongly. The JSON lays the inputs out flat (row_map, history, last_command), as it always has.

The JSON is held to what the robot can drive by: every entry has its type and range (a number given
as a string, a NaN mount height or a repeated ring would each preprocess scans differently from
training without any error), and it carries a SHA-256 of its own content, `config_sha256`, so that a
hand edit is refused as the ONNX's would be. JSON exported before the hash was added is read with a
warning: robots in the field carry such files, and their content is still checked entry by entry.

`Bounds` is the one range check of every robot setting: this JSON's, the watchdog's, the ground
check's and the ROS 2 node's parameters.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import re
import sys
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from croprl.policy_io import PolicyInputs
from croprl.rowmap import RowMapConfig
from croprl.world.lidar import CUSTOM, sector_width
from croprl.world.sensors import RING_NUMBERINGS, SENSOR_MODELS, model_of_table

FORMAT = "croprl-deploy-1"
DIGEST_KEY = "config_sha256"
_HEX64 = re.compile(r"[0-9a-f]{64}")
_warned_unsigned: set[Path] = set()  # JSONs without a digest already warned about in this process


class DeployConfigError(ValueError):
    """A deployment JSON or ONNX model that cannot be used, or that do not belong together."""


@dataclass(frozen=True)
class Bounds:
    """The values a robot setting may take; `check` is the one refusal every setting goes through."""

    low: float
    high: float
    unit: str = ""
    whole: bool = False  # a whole number (an int; 3.0 is refused as a typo's likely sign)
    open_low: bool = False  # `low` itself is refused (a speed or a height of 0)

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}]{unit}"

    def check(self, setting: str, value) -> float | int:
        """`value` as a float (an int where whole), or a DeployConfigError naming the setting, bounds and value.

        A bool is no number, and a string that reads as one is refused too: in a JSON or a parameter it
        means the file was written by something other than the code that reads it."""
        kind = numbers.Integral if self.whole else numbers.Real  # an int stands for a float: JSON's 1 is 1.0
        number = None
        if isinstance(value, kind) and not isinstance(value, bool):
            number = int(value) if self.whole else float(value)
        try:
            inside = number is not None and math.isfinite(number) and number <= self.high
        except OverflowError:  # an int beyond any float (10**400): no setting's bound is that far
            inside = False
        if not (inside and (self.low < number if self.open_low else self.low <= number)):
            what = "a whole number" if self.whole else "a number"
            where = f" in {self}" if math.isfinite(self.low) or math.isfinite(self.high) else " (finite)"
            given = f"the {type(value).__name__} {value!r}" if isinstance(value, str | bool) else repr(value)
            raise DeployConfigError(f"{setting}: must be {what}{where}, got {given}")
        return number


MOUNT_HEIGHT = Bounds(0.15, 3.0, "m")  # the ground check looks for planes >= ground.LOWEST (0.10 m) below: a margin
ROW_SPACING = Bounds(0.3, 5.0, "m")  # narrower than the robot's 0.32 m body: no corridor; 5 m: wide orchards
_ROBOT = ("speed", "omega_max", "control_dt")  # DeployConfig's own numbers, checked in __post_init__
_TOP = {
    "history": Bounds(1, 100, whole=True),
    "speed": Bounds(0, 3.0, "m/s", open_low=True),
    "omega_max": Bounds(0, 2 * math.pi, "rad/s", open_low=True),
    "control_dt": Bounds(0.01, 1.0, "s"),  # a VLP-16 spins at 5-20 Hz, one scan per control step
    "observation_size": Bounds(1, 10**7, whole=True),
}
_SENSOR = {
    "elevations_deg": Bounds(-89.0, 89.0, "deg"),  # each ring's
    "rings": Bounds(0, 127, whole=True),  # each ring read; and it must index elevations_deg
    "min_range": Bounds(0.0, 1000.0, "m"),
    "max_range": Bounds(0.0, 1000.0, "m", open_low=True),
    "mount_x": Bounds(-5.0, 5.0, "m"),
    "mount_y": Bounds(-5.0, 5.0, "m"),
    "mount_height": MOUNT_HEIGHT,
    "sector_deg": Bounds(-360.0, 360.0, "deg"),  # each end of the azimuth interval the mount leaves
}
FULL_CIRCLE = (-180.0, 180.0)  # deg, a sensor no mount hides anything of (policy.json before sector_deg)


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)  # frozen: store the checked value, an int given for a float as a float


def _sequence(setting: str, value, bounds: Bounds) -> tuple:
    if not isinstance(value, list | tuple) or not value:
        raise DeployConfigError(f"{setting}: must be a non-empty list, got {value!r}")
    return tuple(bounds.check(f"{setting}[{k}]", item) for k, item in enumerate(value))


def _text(setting: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise DeployConfigError(f"{setting}: must be a non-empty string, got {value!r}")
    return value


@dataclass(frozen=True)
class SensorConfig:
    elevations_deg: tuple[float, ...]  # deg, per channel: channel c looks at elevations_deg[c] (channel 0 lowest)
    rings: tuple[int, ...]  # the channels the policy reads (the middle four of a VLP-16), counted from the lowest
    min_range: float  # m, returns nearer than this are dropped, as in training
    max_range: float  # m
    mount_x: float  # m, sensor position in the robot frame
    mount_y: float  # m
    mount_height: float  # m, above the ground: the row map's height band is relative to it
    # the built-in sensor (croprl.world.sensors) or "custom"; None: the built-in whose table elevations_deg
    # is, else "custom" (policy.json before it: the VLP-16's table, so "vlp-16")
    model: str | None = None
    # how the driver numbers a point's `ring` (RING_NUMBERINGS); None: the model's ("lowest_first" for "custom")
    ring_numbering: str | None = None
    # deg, (from, to): the azimuth interval the mount leaves the sensor, counter-clockwise, as the world's
    # lidar.sector_deg; the returns outside it are dropped, as training never saw them
    sector_deg: tuple[float, float] = FULL_CIRCLE

    def __post_init__(self):
        for name, bounds in _SENSOR.items():
            setting, value = f"sensor.{name}", getattr(self, name)
            many = name in ("elevations_deg", "rings", "sector_deg")
            _set(self, name, _sequence(setting, value, bounds) if many else bounds.check(setting, value))
        elevations, rings = self.elevations_deg, self.rings
        if any(b <= a for a, b in zip(elevations, elevations[1:], strict=False)):
            raise DeployConfigError(f"sensor.elevations_deg: must ascend with the ring number, got {list(elevations)}")
        if any(b <= a for a, b in zip(rings, rings[1:], strict=False)):
            raise DeployConfigError(f"sensor.rings: must be ascending without repeats, got {list(rings)}")
        if rings[-1] >= len(elevations):
            raise DeployConfigError(
                f"sensor.rings: {list(rings)} must index sensor.elevations_deg (rings 0..{len(elevations) - 1})"
            )
        if not self.min_range < self.max_range:
            raise DeployConfigError(f"sensor.min_range: {self.min_range} must be below max_range {self.max_range}")
        self._check_model()
        if len(self.sector_deg) != 2 or not 0.0 < sector_width(self.sector_deg) <= 360.0:
            raise DeployConfigError(
                f"sensor.sector_deg: must be [from, to] spanning more than 0 and at most 360 deg of azimuth, "
                f"got {list(self.sector_deg)}"
            )

    def _check_model(self) -> None:
        """A built-in's name with its own table, or "custom"; a numbering the drivers use."""
        model = self.model
        if model is None:
            known = model_of_table(self.elevations_deg)
            model = CUSTOM if known is None else known.name
        if not isinstance(model, str) or (model != CUSTOM and model not in SENSOR_MODELS):
            known = ", ".join([*SENSOR_MODELS, CUSTOM])
            raise DeployConfigError(f"sensor.model: must be one of {known}, got {model!r}")
        if model != CUSTOM and SENSOR_MODELS[model].elevations_deg != self.elevations_deg:
            raise DeployConfigError(
                f"sensor.elevations_deg: not the {model}'s table ({SENSOR_MODELS[model].channels} channels "
                f"{SENSOR_MODELS[model].elevations_deg[0]:+g} to {SENSOR_MODELS[model].elevations_deg[-1]:+g} deg), "
                f"got {len(self.elevations_deg)} channels {self.elevations_deg[0]:+g} to {self.elevations_deg[-1]:+g}"
            )
        numbering = self.ring_numbering
        if numbering is None:
            numbering = "lowest_first" if model == CUSTOM else SENSOR_MODELS[model].ring_numbering
        if numbering not in RING_NUMBERINGS:
            known = ", ".join(RING_NUMBERINGS)
            raise DeployConfigError(f"sensor.ring_numbering: must be one of {known}, got {numbering!r}")
        _set(self, "model", model)
        _set(self, "ring_numbering", numbering)


# policy.json's entries, in the order croprl export writes them: the inputs flat among the rest
JSON_ENTRIES = (
    "row_map", "sensor", "history", "speed", "omega_max", "control_dt", "model_file", "model_sha256",
    "observation_size", "croprl_version", "last_command", "one_sided_corridors", "source",
)  # fmt: skip
_ADDED_LATER = ("last_command", "one_sided_corridors", "source")  # JSON from before them: their defaults
_SENSOR_ADDED_LATER = ("model", "ring_numbering", "sector_deg")  # JSON before them: a VLP-16, full circle


@dataclass(frozen=True)
class DeployConfig:
    # what the policy reads: its row map, tau row maps oldest first and, with last_command, its last
    # action clip(a, -1, 1) after them (0 after a fresh history). Row maps: the robot makes no others
    inputs: PolicyInputs
    sensor: SensorConfig
    speed: float  # m/s, the constant forward speed the policy was trained at
    omega_max: float  # rad/s, omega = clip(action, -1, 1) * omega_max
    control_dt: float  # s, one scan per control step in training
    model_file: str  # the ONNX file, relative to the JSON
    model_sha256: str
    croprl_version: str
    # the policy was trained in corridors bounded on one side only (an outer lane, a missing row): the
    # robot drives there. False, as every croprl world trains between two rows: the robot stops there
    # (croprl.deploy.corridor). JSON written before it: false
    one_sided_corridors: bool = False
    source: dict = field(default_factory=dict)  # where it came from: checkpoint, iteration, preset, world

    def __post_init__(self):
        for name, kind in (("inputs", PolicyInputs), ("sensor", SensorConfig), ("source", dict)):
            if not isinstance(getattr(self, name), kind):
                raise DeployConfigError(f"{name}: must be a {kind.__name__}, got {getattr(self, name)!r}")
        if self.inputs.observation != "row_map":
            raise DeployConfigError(f"observation: the robot reads row maps, not {self.inputs.observation!r}")
        _TOP["history"].check("history", self.inputs.history)
        for name in _ROBOT:
            _set(self, name, _TOP[name].check(name, getattr(self, name)))
        if not isinstance(self.one_sided_corridors, bool):
            raise DeployConfigError(f"one_sided_corridors must be true or false, got {self.one_sided_corridors!r}")
        for name in ("model_file", "model_sha256", "croprl_version"):
            _text(name, getattr(self, name))
        if Path(self.model_file).name != self.model_file or self.model_file in (".", ".."):
            raise DeployConfigError(f"model_file: must be a file name beside the JSON, got {self.model_file!r}")
        if not _HEX64.fullmatch(self.model_sha256):
            raise DeployConfigError(f"model_sha256: must be 64 lowercase hex digits, got {self.model_sha256!r}")
        _TOP["observation_size"].check("observation_size", self.observation_size)

    # what the runtime reads of the inputs, by the JSON's names
    @property
    def row_map(self) -> RowMapConfig:
        return self.inputs.row_map

    @property
    def history(self) -> int:
        return self.inputs.history

    @property
    def last_command(self) -> bool:
        return self.inputs.last_command

    @property
    def observation_size(self) -> int:
        """history * cells_x * cells_y (+ 1 with last_command): the ONNX input width."""
        return self.inputs.actor_size()

    def to_dict(self) -> dict:
        """The JSON's entries (JSON_ENTRIES, in order), the inputs laid out flat."""
        inputs = {"row_map": asdict(self.row_map), "history": self.history, "last_command": self.last_command,
                  "observation_size": self.observation_size}
        rest = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "inputs"}
        rest["sensor"] = asdict(self.sensor)
        entries = {**inputs, **rest}
        return {name: entries[name] for name in JSON_ENTRIES}

    def to_json(self) -> str:
        # through JSON and back first, so that the digest is of exactly what a reader parses (lists, str keys)
        body = json.loads(json.dumps({"format": FORMAT, **self.to_dict()}))
        signed = {}
        for key, value in body.items():
            signed[key] = value
            if key == "model_sha256":  # the two digests side by side
                signed[DIGEST_KEY] = config_sha256(body)
        return json.dumps(signed, indent=2) + "\n"

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_json())
        return path

    @staticmethod
    def read(path: str | Path) -> DeployConfig:
        """The JSON at `path`, refused where it was edited after export (its `config_sha256`)."""
        path = Path(path)
        try:
            body = json.loads(path.read_text(), object_pairs_hook=_unique_keys)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise DeployConfigError(f"{path} is not a readable deployment JSON ({error})") from error
        except DeployConfigError as error:
            raise DeployConfigError(f"{path}: {error}") from None
        if isinstance(body, dict) and body.get("format") == FORMAT:
            _check_digest(body, path)
        return DeployConfig.from_dict(body, where=str(path))

    @staticmethod
    def from_dict(body: dict, where: str = "deployment config") -> DeployConfig:
        """The config a parsed JSON describes, every entry checked (its digest is `read`'s to check)."""
        if not isinstance(body, dict) or body.get("format") != FORMAT:
            raise DeployConfigError(f"{where} is not a croprl deployment config (no format {FORMAT!r})")
        try:
            top = _entries(body, JSON_ENTRIES, "", extra=("format", DIGEST_KEY), optional=_ADDED_LATER)
            history = _TOP["history"].check("history", top.pop("history"))
            size = _TOP["observation_size"].check("observation_size", top.pop("observation_size"))
            last_command = top.pop("last_command", False)
            if not isinstance(last_command, bool):
                raise DeployConfigError(f"last_command must be true or false, got {last_command!r}")
            row_map = RowMapConfig(**_row_map(top.pop("row_map")))
            sensor = _entries(top["sensor"], _names(SensorConfig), "sensor.", optional=_SENSOR_ADDED_LATER)
            for name in ("model", "ring_numbering"):  # null is no name: only a JSON without them derives them
                if name in sensor:
                    _text(f"sensor.{name}", sensor[name])
            top["sensor"] = SensorConfig(**sensor)
            config = DeployConfig(PolicyInputs(row_map, history=history, last_command=last_command), **top)
        except (DeployConfigError, ValueError) as error:  # RowMapConfig's own checks raise ValueError
            raise DeployConfigError(f"{where}: {error}") from None
        if size != config.observation_size:
            last = " + 1 (the last action)" if last_command else ""
            raise DeployConfigError(
                f"{where}: observation_size {size} != history {history} x row map "
                f"{row_map.cells_x} x {row_map.cells_y}{last} = {config.observation_size}"
            )
        return config


def config_sha256(body: dict) -> str:
    """The SHA-256 of a deployment JSON's parsed content without its own digest, in canonical form
    (sorted keys, no whitespace): the same whatever the indentation or key order of the file."""
    content = {key: value for key, value in body.items() if key != DIGEST_KEY}
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _unique_keys(pairs: list) -> dict:
    """json's object hook: a key given twice is refused (json.loads would keep the last one silently)."""
    body = {}
    for key, value in pairs:
        if key in body:
            raise DeployConfigError(f"entry {key!r} appears twice")
        body[key] = value
    return body


def _check_digest(body: dict, path: Path) -> None:
    if DIGEST_KEY not in body:
        if path.resolve() not in _warned_unsigned:
            _warned_unsigned.add(path.resolve())
            print(
                f"warning: {path} carries no {DIGEST_KEY} (exported before croprl checked its JSON for edits): "
                "its entries are checked, but an edit to them cannot be told; export the policy again to add it",
                file=sys.stderr,
            )
        return
    if body[DIGEST_KEY] != config_sha256(body):
        raise DeployConfigError(
            f"{path} was edited after export: its content does not match its {DIGEST_KEY} "
            "(export the policy again with `croprl export`)"
        )


def _names(kind) -> tuple[str, ...]:
    return tuple(f.name for f in fields(kind))


def _entries(body, names: tuple[str, ...], prefix: str, extra: tuple = (), optional: tuple = ()) -> dict:
    """A JSON object's entries `names`: every one there (but `optional`), nothing else."""
    where = prefix.rstrip(".") or "the JSON"
    if not isinstance(body, dict):
        raise DeployConfigError(f"{where}: must be an object, got {body!r}")
    unknown = sorted(set(body) - set(names) - set(extra))
    if unknown:
        raise DeployConfigError(f"{prefix}{unknown[0]}: unknown entry (known: {', '.join(names)})")
    missing = [name for name in names if name not in body and name not in optional]
    if missing:
        raise DeployConfigError(f"{prefix}{missing[0]}: missing")
    return {name: body[name] for name in names if name in body}


def _row_map(body) -> dict:
    """The row map's entries, each a number (spacing_reference may be null); RowMapConfig checks the rest."""
    entries = _entries(body, _names(RowMapConfig), "row_map.", optional=("spacing_reference",))
    anything = Bounds(-math.inf, math.inf)
    for name, value in entries.items():
        if not (name == "spacing_reference" and value is None):
            anything.check(f"row_map.{name}", value)
    return entries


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
