"""The spinning LiDARs croprl knows by name: each one its published table, checked against the
vendor's manual, datasheet or ROS driver (`source` says which, and which numbers it could not
confirm; docs/worlds.md "Sensors" tabulates them).

A sensor is its channels' elevations, ascending (croprl's channel c is the c-th lowest beam, the
index `LidarConfig.rings` counts in), its columns per revolution at its spin rate, its range limits
and range noise, and how its ROS driver numbers the `ring` field of the points it publishes: the
Velodyne driver ranks the lasers by elevation (ring 0 the lowest, `velodyne_pointcloud`
calibration: each laser's ring is its rank by vert_correction); ouster-ros writes the beam's row in
the scan (ring 0 the top beam, `point_cloud_compose.h`: ring = u); Hesai's drivers write the
channel's index in the packet, channel 1 the top one (HesaiLidar_General_SDK `CalcXTPointXYZIT`:
ring = i; the XT manuals: "Channel # counts from 1, top to bottom"). A scan croprl writes for a
robot carries the vendor's ring numbers (`ring_of_channel`); a recording's ring field is read back
with `channel_of_ring`.

NumPy only: the robot install reads these tables too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from croprl.config_spec import SettingError

LOWEST_FIRST, HIGHEST_FIRST = "lowest_first", "highest_first"
RING_NUMBERINGS = (LOWEST_FIRST, HIGHEST_FIRST)


@dataclass(frozen=True)
class SensorModel:
    name: str  # "vlp-16", "os1-128", ...: what a world's `lidar.model` names
    vendor: str
    elevations_deg: tuple[float, ...]  # deg, ascending: channel c is the c-th lowest beam
    ring_numbering: str  # one of RING_NUMBERINGS: how the vendor's ROS driver numbers `ring`
    columns: int  # per revolution, at spin_hz
    spin_hz: float  # Hz
    max_range: float  # m
    min_range: float  # m, nearer returns are dropped
    range_noise_std: float  # m, 1 sigma
    source: str  # what each number was checked against, and what could not be confirmed
    # What a real unit's published points differ in from the table; the robot reads them
    # (croprl.deploy.beams), the simulator casts the table from the origin. 0: none
    unit_spread_deg: float = 0.0  # deg, a unit's own calibrated beams lie this far from the table at most
    beam_origin_mm: float = 0.0  # mm, the beams leave the spin axis this far out (lidar_origin_to_beam_origin_mm)
    frame_height_mm: float = 0.0  # mm, the beams' plane above the driver's sensor frame (os_lidar in os_sensor)

    @property
    def channels(self) -> int:
        return len(self.elevations_deg)


def _uniform(channels: int, half_span_deg: float) -> tuple[float, ...]:
    """`channels` beams evenly spaced over +-half_span_deg (3 decimals: a design table, not a calibration)."""
    return tuple(round(float(e), 3) for e in np.linspace(-half_span_deg, half_span_deg, channels))


VLP16 = SensorModel(
    name="vlp-16",
    vendor="Velodyne",
    elevations_deg=tuple(float(e) for e in range(-15, 16, 2)),
    ring_numbering=LOWEST_FIRST,
    columns=1800,
    spin_hz=10.0,
    max_range=100.0,
    min_range=0.0,
    range_noise_std=0.01,
    source=(
        "VLP-16 User Manual 63-9243 Table 9-1 (-15..+15 deg, 2 deg apart); velodyne_pointcloud calibration "
        "(ring = rank by elevation); 0.2 deg at 600 RPM; 100 m. min_range 0 and noise 0.01 m are croprl's "
        "defaults since the paper (the manual gives accuracy +-3 cm, not a 1 sigma; the ROS driver's own "
        "min_range, 0.9 m, is the robot's to set)"
    ),
)

VLP32C = SensorModel(
    name="vlp-32c",
    vendor="Velodyne",
    elevations_deg=(
        -25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333, -3.0, -2.667,
        -2.333, -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667, 1.0, 1.333, 1.667, 2.333,
        3.333, 4.667, 7.0, 10.333, 15.0,
    ),  # fmt: skip
    ring_numbering=LOWEST_FIRST,
    columns=1800,
    spin_hz=10.0,
    max_range=200.0,
    min_range=0.0,
    range_noise_std=0.01,
    source=(
        "VLP-32C User Manual 63-9325 Rev C Table 9-6 (elevations, as velodyne_decoder's vlp32c table); "
        "velodyne_pointcloud calibration (ring = rank by elevation); columns as the VLP-16's (0.2 deg at "
        "600 RPM; its 55.296 us firing cycle gives 1808); 200 m is the datasheet's figure, not confirmed "
        "here; min_range and noise as the VLP-16's (the datasheet gives accuracy +-3 cm, not a 1 sigma)"
    ),
)

HDL32E = SensorModel(
    name="hdl-32e",
    vendor="Velodyne",
    elevations_deg=(
        -30.67, -29.33, -28.0, -26.67, -25.33, -24.0, -22.67, -21.33, -20.0, -18.67, -17.33, -16.0, -14.67,
        -13.33, -12.0, -10.67, -9.33, -8.0, -6.67, -5.33, -4.0, -2.67, -1.33, 0.0, 1.33, 2.67, 4.0, 5.33,
        6.67, 8.0, 9.33, 10.67,
    ),  # fmt: skip
    ring_numbering=LOWEST_FIRST,
    columns=2170,
    spin_hz=10.0,
    max_range=100.0,
    min_range=0.05,
    range_noise_std=0.01,
    source=(
        "HDL-32E User's Manual: firing order table (-30.67..+10.67 deg, 1.33 apart) and 'valid data range "
        "5 cm to 100 m'; velodyne_pointcloud params/32db.yaml (the same angles); ring = rank by elevation; "
        "2170 columns from the driver's 46.08 us firing cycle at 10 Hz (0.166 deg); noise as the VLP-16's "
        "(the datasheet gives accuracy <2 cm, not a 1 sigma)"
    ),
)

_OUSTER_SOURCE = (
    "Ouster OS1 Rev 6/7, uniform beam spacing: 42.4 deg (+-21.2) is the datasheet's vertical field of "
    "view, not found in stored text here, and checked against two real OS1-128 calibrations in "
    "ouster-sdk's test metadata (Rev 06: +20.95..-21.82 deg, Rev 07: +20.47..-21.95 deg; a unit's own "
    "beam_altitude_angles differ from the design by up to 0.8 deg). The Gen 1 (2018) OS1 had 33.2 deg "
    "(64 and 16 beams) or 45 deg (128). ouster-ros: ring = the beam's row, 0 the top. 1024 columns at "
    "10 Hz (lidar_mode 1024x10, the default; 512 and 2048 exist). 120 m and 1.5 cm (1 sigma at SNR > 250) "
    "are the Gen 1 datasheet's; 0.3 m is where the Gen 2 datasheet flags blockage (quoted in ouster-sdk "
    "issue 250). The gradient and below-horizon 32/64-beam variants are not built in: no published "
    "design angles were found"
)


def _os1(channels: int) -> SensorModel:
    return SensorModel(
        name=f"os1-{channels}",
        vendor="Ouster",
        elevations_deg=_uniform(channels, 21.2),
        ring_numbering=HIGHEST_FIRST,
        columns=1024,
        spin_hz=10.0,
        max_range=120.0,
        min_range=0.3,
        range_noise_std=0.015,
        source=_OUSTER_SOURCE,
        # the calibrations above lie up to 0.8 deg off, the orchard frame's OS1-128 (../shared/real) 0.67 deg;
        # ouster_example's default_lidar_origin_to_beam_origin for OS-1-; the OS1 manual's lidar_to_sensor_transform z
        unit_spread_deg=1.0,
        beam_origin_mm=15.806,
        frame_height_mm=38.195,
    )


XT32 = SensorModel(
    name="xt32",
    vendor="Hesai",
    elevations_deg=tuple(float(e) for e in range(-16, 16)),
    ring_numbering=HIGHEST_FIRST,
    columns=2000,
    spin_hz=10.0,
    max_range=120.0,
    min_range=0.05,
    range_noise_std=0.005,
    source=(
        "Hesai PandarXT-32: HesaiLidar_General_SDK pandarXT.h (+15..-16 deg, 1 deg apart, channel 1 the "
        "top) and its ring = the channel's index; 2000 columns from the SDK's 50 us block period at 10 Hz "
        "(0.18 deg); 120 m is the XT family's instrument range (XT16 manual); min_range 0.05 m and noise "
        "0.005 m (1 sigma) are the XT32 datasheet's figures, not confirmed here"
    ),
)

SENSOR_MODELS: dict[str, SensorModel] = {
    m.name: m for m in (VLP16, VLP32C, HDL32E, _os1(32), _os1(64), _os1(128), XT32)
}


def sensor_model(name: str) -> SensorModel:
    """The built-in sensor `name`; anything else is a SettingError naming `lidar.model`."""
    if name not in SENSOR_MODELS:
        raise SettingError("lidar", "model", f"must be one of {', '.join(SENSOR_MODELS)}, got {name!r}")
    return SENSOR_MODELS[name]


def model_of_table(elevations_deg) -> SensorModel | None:
    """The built-in whose table `elevations_deg` is, or None."""
    table = tuple(elevations_deg)
    return next((m for m in SENSOR_MODELS.values() if m.elevations_deg == table), None)


def channels_in_band(elevations_deg, band_deg) -> tuple[int, ...]:
    """The channels whose elevation lies in the band [low, high] deg (ends included)."""
    low, high = band_deg
    return tuple(c for c, e in enumerate(elevations_deg) if low <= e <= high)


def _renumber(index: np.ndarray, channels: int, numbering: str) -> np.ndarray:
    if numbering not in RING_NUMBERINGS:
        raise ValueError(f"ring_numbering must be one of {', '.join(RING_NUMBERINGS)}, got {numbering!r}")
    index = np.asarray(index).astype(np.int64)
    return index if numbering == LOWEST_FIRST else channels - 1 - index


def channel_of_ring(ring: np.ndarray, channels: int, numbering: str) -> np.ndarray:
    """croprl's channel (0 = lowest beam, int64) of each vendor `ring` of a sensor of `channels` beams."""
    return _renumber(ring, channels, numbering)


def ring_of_channel(channel: np.ndarray, channels: int, numbering: str) -> np.ndarray:
    """The vendor's `ring` (int64) of each croprl channel: the inverse of `channel_of_ring`."""
    return _renumber(channel, channels, numbering)
