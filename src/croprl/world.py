"""World presets: field, robot, sensor and row map together.

`default` is as hard as we can honestly make a field (leaves, range noise, dropout, lag, yaw gain,
slip) and is what every result is reported on first; `clean` is the idealized world (bare stalks, a
noise-free sensor, lag only), reported beside it. An idealized world made the paper's task trivial in
a prototype, so every result names the world it was measured in.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from dataclasses import field as dc_field

from croprl.field import FieldConfig
from croprl.lidar import LidarConfig
from croprl.robot import RobotConfig
from croprl.rowmap import RowMapConfig


@dataclass
class WorldConfig:
    name: str = "default"
    field: FieldConfig = dc_field(default_factory=FieldConfig)
    robot: RobotConfig = dc_field(default_factory=RobotConfig)
    lidar: LidarConfig = dc_field(default_factory=LidarConfig)
    row_map: RowMapConfig = dc_field(default_factory=RowMapConfig)
    leaves_collide: bool = False  # leaves are soft unless set (the paper's plants were rigid meshes)

    def to_dict(self) -> dict:
        return asdict(self)


WORLDS = ("default", "clean")


def make_world(name: str = "default", **field_overrides) -> WorldConfig:
    """A preset world; keyword arguments override its field's parameters."""
    if name == "default":
        world = WorldConfig(name="default")
    elif name == "clean":
        world = WorldConfig(
            name="clean",
            field=FieldConfig(leaves_per_plant=0),
            robot=RobotConfig(lag=0.1, yaw_gain=1.0, slip=0.0),
            lidar=LidarConfig(range_noise_std=0.0, dropout_prob=0.0),
        )
    else:
        raise ValueError(f"unknown world {name!r}; choose one of {', '.join(WORLDS)}")
    if field_overrides:
        world.field = replace(world.field, **field_overrides)
    return world
