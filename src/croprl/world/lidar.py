"""What the LiDAR is: its model (a built-in of `world.sensors`, a VLP-16 unless named, or a table of
one's own), the channels the row map reads, its columns, range, noise and mount. Numbers only; the
rays they give are in `pattern`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from croprl.config_spec import check_fields, choice, number, refuse, sequence, setting, whole
from croprl.ranges import Range, as_pair
from croprl.world.sensors import (
    LOWEST_FIRST,
    RING_NUMBERINGS,
    SENSOR_MODELS,
    VLP16,
    SensorModel,
    channels_in_band,
    model_of_table,
)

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

CUSTOM = "custom"  # the model of a table that is no built-in's
# deg: the row map's band. The paper's middle four channels of a VLP-16 (-3, -1, +1, +3 deg) and no
# others; docs/worlds.md "Sensors" lists what each built-in reads in it
BAND_DEG = (-4.0, 4.0)
# the fields a model gives (SensorModel's names), and what a custom table takes where it leaves them out
MODEL_FIELDS = ("elevations_deg", "ring_numbering", "columns", "max_range", "min_range", "range_noise_std")


@dataclass(frozen=True)
class LidarConfig:
    # A field left None takes the model's value (world.sensors); after __post_init__ every field is set.
    # A built-in's name, or "custom" for a table of one's own. None: the built-in whose table
    # elevations_deg is ("custom" if none's), a VLP-16 if elevations_deg is None too
    model: str = setting(None, choice(*SENSOR_MODELS, CUSTOM, optional=True))
    # deg, per channel, ascending: channel c is the c-th lowest beam (the model's table)
    elevations_deg: tuple[float, ...] = setting(
        None, sequence(number(above=-89.0, below=89.0), 1, MAX_CHANNELS, optional=True)
    )
    # how the vendor's ROS driver numbers the points' `ring` (the model's; lowest_first for a custom table)
    ring_numbering: str = setting(None, choice(*RING_NUMBERINGS, optional=True))
    # deg, (low, high): the elevations the row map reads, ends included
    band_deg: tuple[float, float] = setting(BAND_DEG, sequence(number(above=-89.0, below=89.0), 2, 2))
    # channels cast and returned, counted from the lowest beam (not the vendor's ring numbers); None: the
    # channels in band_deg (a VLP-16's middle four, -3, -1, +1, +3 deg: 6, 7, 8, 9)
    rings: tuple[int, ...] = setting(None, sequence(whole(at_least=0), 1, MAX_CHANNELS, optional=True))
    # per revolution (the VLP-16's 1800: 0.2 deg at 10 Hz)
    columns: int = setting(None, whole(at_least=1, at_most=MAX_COLUMNS, optional=True))
    max_range: float = setting(None, number(above=0.0, at_most=MAX_RANGE, optional=True))  # m
    # m, nearer returns are dropped (the VLP-16's 0; its ROS 2 driver's default is 0.9)
    min_range: float = setting(None, number(at_least=0.0, optional=True))
    # m, Gaussian along the ray, truncated at NOISE_CLIP = 4 sigma
    range_noise_std: Range = setting(None, number(at_least=0.0, pair=True, optional=True))
    dropout_prob: Range = setting(0.01, number(at_least=0.0, at_most=1.0, pair=True))  # probability a return is lost
    mount_x: float = setting(0.0, number())  # m, sensor position in the robot frame
    mount_y: float = setting(0.0, number())  # m
    mount_height: Range = setting(0.40, number(above=0.0, pair=True))  # m, above the ground
    # deg, the sensor's fixed tilt on the robot (a mount error; ROS REP-103: roll about the robot's x,
    # then pitch about its y, positive pitch looks down): `pattern.tilt_matrices`
    mount_roll_deg: Range = setting(0.0, _TILT)
    mount_pitch_deg: Range = setting(0.0, _TILT)
    # deg, (from, to): the azimuth interval the mount leaves the sensor, counter-clockwise from `from`
    # (azimuth 0 along +x, as pattern.azimuths), wrapping when to < from: (-90, 90) is the front half,
    # (-160, 160) all but a mast 40 deg wide behind. Hidden columns return nothing
    sector_deg: tuple[float, float] = setting((-180.0, 180.0), sequence(number(at_least=-360.0, at_most=360.0), 2, 2))

    def __post_init__(self):
        check_fields(self)
        self._take_the_models_values()
        if any(r >= len(self.elevations_deg) for r in self.rings):
            refuse(self, "rings", f"must index elevations_deg (0..{len(self.elevations_deg) - 1}), got {self.rings}")
        if list(self.rings) != sorted(set(self.rings)):
            refuse(self, "rings", f"must be ascending without repeats, got {self.rings}")
        if self.min_range >= self.max_range:
            refuse(self, "min_range", f"must be in [0, max_range {self.max_range:g}), got {self.min_range!r}")
        if not 0.0 < sector_width(self.sector_deg) <= 360.0:
            refuse(self, "sector_deg", f"must span more than 0 and at most 360 deg of azimuth, got {self.sector_deg}")

    def _take_the_models_values(self):
        """Name the model, check its table, and fill every field left None from it (the band's
        channels for `rings`): frozen, so set once here, before any other check reads them."""
        table = self.elevations_deg
        if table is not None and list(table) != sorted(table):
            refuse(self, "elevations_deg", f"must ascend with the channel number (0 the lowest beam), got {table}")
        name = self.model or (VLP16.name if table is None else getattr(model_of_table(table), "name", CUSTOM))
        if name == CUSTOM and table is None:
            refuse(self, "model", "custom needs its own elevations_deg (a built-in's name takes its table)")
        sensor = SENSOR_MODELS.get(name)
        if sensor is not None and table is not None and tuple(table) != sensor.elevations_deg:
            refuse(self, "elevations_deg", f"is not the {name}'s table ({_describe(sensor.elevations_deg)}), got "
                   f"{_describe(table)}: leave it out to take the model's, or name model: {CUSTOM}")
        given = model_values(sensor if sensor is not None else VLP16, custom=sensor is None)
        values = {"model": name} | {key: given[key] for key in MODEL_FIELDS if getattr(self, key) is None}
        for key, value in values.items():
            object.__setattr__(self, key, value)
        low, high = self.band_deg
        if not low < high:
            refuse(self, "band_deg", f"must be (low, high) deg with low < high, got {self.band_deg}")
        if self.rings is None:
            rings = channels_in_band(self.elevations_deg, self.band_deg)
            if not rings:
                refuse(self, "band_deg", f"holds no channel of the {name} ({_describe(self.elevations_deg)}), "
                       f"got {self.band_deg}")
            object.__setattr__(self, "rings", rings)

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


def model_values(sensor: SensorModel, custom: bool = False) -> dict:
    """The values a model gives the fields it leaves unset (MODEL_FIELDS); a custom table takes the
    VLP-16's columns, ranges and noise, and lowest-first ring numbers (elevations_deg is its own)."""
    values = {key: getattr(sensor, key) for key in MODEL_FIELDS}
    return values | {"elevations_deg": None, "ring_numbering": LOWEST_FIRST} if custom else values


def rederived(base: LidarConfig, given: dict) -> tuple[str, ...]:
    """The fields of `base` that a partial lidar tree `given` (a world file's `lidar:`) leaves to be
    derived again rather than kept: naming a model (or a table) re-derives what the base took from
    its own model, while a value the base world chose itself stays (the clean world's noise-free
    sensor stays noise-free on an OS1-128); a new model, table or band re-derives the rings."""
    names = []
    if "model" in given or "elevations_deg" in given:
        own = model_values(SENSOR_MODELS.get(base.model, VLP16), custom=base.model == CUSTOM)
        names += ["model"] + [key for key in MODEL_FIELDS if getattr(base, key) == own[key] or key == "elevations_deg"]
    if names or "band_deg" in given:
        names.append("rings")
    return tuple(name for name in names if name not in given)


def _describe(table) -> str:
    return f"{len(table)} channels, {min(table):g} to {max(table):g} deg"


def sector_width(sector_deg: tuple[float, float]) -> float:
    """Degrees of azimuth the sector (from, to) spans counter-clockwise: to - from, a turn more when it wraps."""
    start, end = sector_deg
    return end - start if end >= start else end - start + 360.0


def in_sector(azimuth_deg, sector_deg: tuple[float, float]) -> np.ndarray:
    """Whether each azimuth (deg, any turn) lies in the sector, its edges included."""
    width = sector_width(sector_deg)
    if width >= 360.0:
        return np.ones(np.shape(azimuth_deg), dtype=bool)
    return np.mod(np.asarray(azimuth_deg, dtype=np.float64) - sector_deg[0], 360.0) <= width


def sensor_params(cfg: LidarConfig, n: int = 1) -> np.ndarray:
    """(n, NUM_SENSOR_PARAMS) float64 of the config's nominal sensor (a fixed number exactly itself)."""
    nominal = [lo + 0.5 * (hi - lo) if lo != hi else lo for lo, hi in cfg.ranges()]
    return np.tile(np.asarray(nominal, dtype=np.float64), (n, 1))


def sample_sensors(cfg: LidarConfig, n: int, draws: np.ndarray) -> np.ndarray:
    """(n, NUM_SENSOR_PARAMS) per-environment sensor numbers from uniform `draws` (n, NUM_SENSOR_PARAMS)."""
    table = np.asarray(cfg.ranges(), dtype=np.float64)
    return table[:, 0] + draws * (table[:, 1] - table[:, 0])
