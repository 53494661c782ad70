"""What a VLP-16 is: its channels, columns, range, noise and mount. Numbers only; the rays they
give are in `pattern`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from croprl.config_spec import check_fields, number, refuse, sequence, setting, whole
from croprl.ranges import Range, as_pair

# The sensor numbers that differ between robots and days: any may be a (min, max) range, drawn per
# environment at every reset and held as columns of a (N, NUM_SENSOR_PARAMS) float64 tensor.
PER_ENV = ("mount_height", "range_noise_std", "dropout_prob", "mount_roll_deg", "mount_pitch_deg")
MOUNT_HEIGHT, RANGE_NOISE_STD, DROPOUT_PROB, MOUNT_ROLL_DEG, MOUNT_PITCH_DEG = range(len(PER_ENV))
NUM_SENSOR_PARAMS = len(PER_ENV)
MOUNT_TILT_MAX_DEG = 30.0  # deg, a mount roll or pitch beyond this is a mistake, not a mount error

# Bounds past any spinning LiDAR: each scan casts columns x rings rays per environment
MAX_CHANNELS = 128
MAX_COLUMNS = 36_000  # 0.01 deg
MAX_RANGE = 1000.0  # m
_TILT = number(above=-MOUNT_TILT_MAX_DEG, below=MOUNT_TILT_MAX_DEG, pair=True)


@dataclass(frozen=True)
class LidarConfig:
    # deg, per ring (ring 0 lowest)
    elevations_deg: tuple[float, ...] = setting(
        tuple(float(e) for e in range(-15, 16, 2)), sequence(number(above=-89.0, below=89.0), 1, MAX_CHANNELS)
    )
    # rings cast and returned: the middle four (-3, -1, +1, +3 deg)
    rings: tuple[int, ...] = setting((6, 7, 8, 9), sequence(whole(at_least=0), 1, MAX_CHANNELS))
    columns: int = setting(1800, whole(at_least=1, at_most=MAX_COLUMNS))  # per revolution (0.2 deg at 10 Hz)
    max_range: float = setting(100.0, number(above=0.0, at_most=MAX_RANGE))  # m
    # m, nearer returns are dropped (the ROS 2 driver's default is 0.9)
    min_range: float = setting(0.0, number(at_least=0.0))
    # m, Gaussian along the ray, truncated at NOISE_CLIP = 4 sigma
    range_noise_std: Range = setting(0.01, number(at_least=0.0, pair=True))
    dropout_prob: Range = setting(0.01, number(at_least=0.0, at_most=1.0, pair=True))  # probability a return is lost
    mount_x: float = setting(0.0, number())  # m, sensor position in the robot frame
    mount_y: float = setting(0.0, number())  # m
    mount_height: Range = setting(0.40, number(above=0.0, pair=True))  # m, above the ground
    # deg, the sensor's fixed tilt on the robot (a mount error; ROS REP-103: roll about the robot's x,
    # then pitch about its y, positive pitch looks down): `pattern.tilt_matrices`
    mount_roll_deg: Range = setting(0.0, _TILT)
    mount_pitch_deg: Range = setting(0.0, _TILT)

    def __post_init__(self):
        check_fields(self)
        if any(r >= len(self.elevations_deg) for r in self.rings):
            refuse(self, "rings", f"must index elevations_deg (0..{len(self.elevations_deg) - 1}), got {self.rings}")
        if list(self.rings) != sorted(set(self.rings)):
            refuse(self, "rings", f"must be ascending without repeats, got {self.rings}")
        if list(self.elevations_deg) != sorted(self.elevations_deg):
            refuse(self, "elevations_deg", f"must ascend with the ring number, got {self.elevations_deg}")
        if self.min_range >= self.max_range:
            refuse(self, "min_range", f"must be in [0, max_range {self.max_range:g}), got {self.min_range!r}")

    @property
    def num_points(self) -> int:
        return self.columns * len(self.rings)

    def ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) of each per-environment number, in PER_ENV order."""
        return [as_pair(getattr(self, name)) for name in PER_ENV]

    def max_value(self, name: str) -> float:
        return as_pair(getattr(self, name))[1]

    def nominal(self) -> LidarConfig:
        """The one sensor in the middle of every range: for what needs a single sensor (the robot's
        policy.json, a reference caster)."""
        return replace(self, **{name: 0.5 * (lo + hi) for name, (lo, hi) in zip(PER_ENV, self.ranges(), strict=True)})


def sensor_params(cfg: LidarConfig, n: int = 1) -> np.ndarray:
    """(n, NUM_SENSOR_PARAMS) float64 of the config's nominal sensor (a fixed number exactly itself)."""
    nominal = [lo + 0.5 * (hi - lo) if lo != hi else lo for lo, hi in cfg.ranges()]
    return np.tile(np.asarray(nominal, dtype=np.float64), (n, 1))


def sample_sensors(cfg: LidarConfig, n: int, draws: np.ndarray) -> np.ndarray:
    """(n, NUM_SENSOR_PARAMS) per-environment sensor numbers from uniform `draws` (n, NUM_SENSOR_PARAMS)."""
    table = np.asarray(cfg.ranges(), dtype=np.float64)
    return table[:, 0] + draws * (table[:, 1] - table[:, 0])
