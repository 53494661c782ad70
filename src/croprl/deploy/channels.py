"""Which points of a scan the policy reads: the policy's channels, chosen by ring and checked by elevation.

The policy was trained on the channels of its sensor's table in the row map's band (rings 6-9 of a
VLP-16: -3, -1, +1, +3 deg). Drivers differ in how they number lasers: the ROS Velodyne driver
numbers by elevation (ring 0 = -15 deg), ouster-ros from the top beam down (ring 0 = the highest),
the raw packet order is the firing order (-15, +1, -13, +3, ...). The policy's `ring_numbering`
turns a ring into a channel (`world.sensors.channel_of_ring`); a ring field that still disagrees
with the point's own elevation angle would select the wrong channels and silently give a different
row map, so the ring is only trusted where the elevation agrees, and a scan where it mostly does not
is refused. Without a ring field the channel comes from the elevation, and a scan whose elevations
mostly fit no channel of the policy's sensor (another sensor, random points) is refused: matching by
elevation would otherwise pick "the middle channels" out of any cloud.

A sensor every unit of which has its table's beams (Velodyne, Hesai) is read by the nearest
elevation, within a share of the channels' local spacing (0.8 deg for a VLP-16, 2 deg apart). One
calibrated unit by unit (Ouster: beams up to 0.8 deg from the datasheet's, over two spacings of an
OS1-128) is read by its beams' order instead (`croprl.deploy.beams`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from croprl.deploy.beams import SIMULATED, BeamOrigin, align_beams, cylindrical, elevations_from, find_beams
from croprl.deploy.config import Bounds, SensorConfig
from croprl.deploy.reasons import FEW_POINTS, NO_POINTS, RING_MISMATCH, SENSOR_MISMATCH, ScanError
from croprl.world.sensors import LOWEST_FIRST, SENSOR_MODELS, channel_of_ring

__all__ = [
    "ChannelCheck", "ChannelTable", "Channels", "ScanError", "assign_channels", "channel_by_elevation",
    "policy_points", "read_channels", "returns_of",
]  # fmt: skip


@dataclass(frozen=True)
class ChannelCheck:
    # share of the local channel spacing: a point belongs to a channel within this of its elevation
    # (a VLP-16's channels are 2 deg apart: 0.8 deg)
    tolerance: float = 0.4
    max_disagreement: float = 0.01  # share of returns whose ring and elevation disagree before the scan is refused
    max_unmatched: float = 0.05  # share of returns whose elevation is no channel's: another sensor's scan

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"ChannelCheck.{name}", getattr(self, name)))


BOUNDS = {
    # half the spacing would give a point to two channels
    "tolerance": Bounds(0.025, 0.49),
    # past these shares another sensor's or a mis-numbered scan passes for the policy's own
    "max_disagreement": Bounds(0.0, 0.2),
    "max_unmatched": Bounds(0.0, 0.25),
}
LONE_SPACING_DEG = 2.0  # deg, the spacing a one-channel table is held to (a VLP-16's)
# share of the channels between the lowest and the highest holding returns that may hold none: a sparser
# sensor's beams on every other channel of the table (a VLP-16's on an XT32's) leave half empty, a VLP-16
# without its four middle rings a quarter
MAX_EMPTY = 1 / 3


@dataclass(frozen=True)
class ChannelTable:
    """What the channel assignment needs of the policy's sensor: its table, its driver's ring numbering,
    and how far a real unit's beams may lie from the table (0: on it) and where they may start."""

    elevations_deg: tuple[float, ...]  # deg, ascending: channel c is the c-th lowest beam
    ring_numbering: str = LOWEST_FIRST
    spread_deg: float = 0.0  # deg, a unit's calibrated beams lie this far from the table at most
    origins: tuple[BeamOrigin, ...] = (SIMULATED,)  # where the beams may start in the points' frame

    @staticmethod
    def of(sensor: SensorConfig) -> ChannelTable:
        """The policy's sensor, with what its built-in model says of real units (nothing for a custom table)."""
        model = SENSOR_MODELS.get(sensor.model)
        if model is None or model.unit_spread_deg == 0.0:
            return ChannelTable(sensor.elevations_deg, sensor.ring_numbering)
        radius, height = model.beam_origin_mm / 1000.0, model.frame_height_mm / 1000.0
        # the simulator's scans, then ouster-ros' lidar frame (on the spin axis), then its sensor frame
        origins = (SIMULATED, BeamOrigin(radius, 0.0), BeamOrigin(radius, height))
        return ChannelTable(sensor.elevations_deg, sensor.ring_numbering, model.unit_spread_deg, origins)

    def tolerances_deg(self, share: float) -> np.ndarray:
        """(channels,) deg: `share` of each channel's spacing to its nearer neighbour."""
        table = np.asarray(self.elevations_deg, dtype=np.float64)
        if len(table) == 1:
            return np.array([share * LONE_SPACING_DEG])
        gaps = np.diff(table)
        return share * np.minimum(np.append(gaps[:1], gaps), np.append(gaps, gaps[-1:]))


def returns_of(xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: the points that are returns. NaN, inf and the origin (0, 0, 0), which organized
    clouds use for "no return", are not: the origin would otherwise occupy the cell ahead of the robot."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    with np.errstate(over="ignore", invalid="ignore"):
        r2 = x * x + y * y + z * z
    return np.isfinite(r2) & (r2 > 0)


def channel_by_elevation(xyz: np.ndarray, elevations_deg, tolerance_deg, returns=None) -> np.ndarray:
    """Index of the channel each finite point's elevation angle falls on, -1 where none is near enough
    (and for the points that are not `returns`, where given). `tolerance_deg`: one for every channel, or
    one per channel.

    Compares tan(elevation) = z / horizontal distance with the channels' tangents (monotonic, so the
    nearest angle is the nearest tangent bin): no arctan per point, the 2 ms budget is the reason."""
    elevations = np.radians(np.asarray(elevations_deg, dtype=np.float64))
    tolerance = np.radians(tolerance_deg)
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        slope = z / np.sqrt(x * x + y * y)  # +-inf straight up or down: no channel
    nearest = np.searchsorted(np.tan(0.5 * (elevations[1:] + elevations[:-1])), slope)
    lo, hi = np.tan(elevations - tolerance), np.tan(elevations + tolerance)
    near = (slope >= lo[nearest]) & (slope <= hi[nearest])
    if returns is not None:
        near &= returns
    return np.where(near, nearest, -1)


class Channels(NamedTuple):
    channel: np.ndarray  # (N,) int64 in [-1, channels): each point's channel, -1 for none (every non-return)
    returns: np.ndarray  # (N,) bool
    origin: BeamOrigin  # where the beams start in the points' frame: SIMULATED, at its origin, as cast


def read_channels(
    xyz: np.ndarray, ring: np.ndarray | None, table, check: ChannelCheck = ChannelCheck()
) -> Channels:
    """Every point's channel, the returns, and where the beams start in the points' frame. `table`: a
    ChannelTable, or the elevations of a sensor read by the nearest elevation whose ring field numbers
    from the lowest beam (a VLP-16's).

    Refuses (ScanError) a scan without returns, one from a sensor whose rings or elevations are not
    the table's, and one whose ring field numbers the lasers differently from the table's numbering."""
    table = table if isinstance(table, ChannelTable) else ChannelTable(tuple(float(e) for e in table))
    returns = returns_of(xyz)
    count = int(np.count_nonzero(returns))
    if count == 0:
        raise ScanError(NO_POINTS, "the scan holds no returns (every point NaN, inf or at the origin)")
    if table.spread_deg > 0.0:
        return Channels(*_calibrated(xyz, ring, returns, count, table, check))
    elevations_deg = table.elevations_deg
    n = len(elevations_deg)
    # non-returns get no channel here, so no later step needs the returns mask again
    by_elevation = channel_by_elevation(xyz, elevations_deg, table.tolerances_deg(check.tolerance), returns)
    unmatched = (np.count_nonzero(by_elevation < 0) - (len(xyz) - count)) / count  # non-returns are -1 too
    if ring is None:
        if unmatched > check.max_unmatched:
            raise ScanError(SENSOR_MISMATCH, _unmatched(xyz, by_elevation, returns, unmatched, elevations_deg))
        return Channels(_all_there(by_elevation, count, elevations_deg), returns, SIMULATED)
    channel = _channel_of_ring(ring, returns, count, n, table.ring_numbering, check)
    agree = channel == by_elevation
    share = 1.0 - np.count_nonzero(agree & returns) / count
    if share > check.max_disagreement:
        if unmatched > check.max_unmatched:
            raise ScanError(SENSOR_MISMATCH, _unmatched(xyz, by_elevation, returns, unmatched, elevations_deg))
        raise ScanError(RING_MISMATCH, _disagreement(channel, by_elevation, ~agree & returns, share, table))
    # the few stray points are dropped, not guessed; what remains is in [-1, channels), safe to index by
    return Channels(_all_there(np.where(agree, by_elevation, -1), count, elevations_deg), returns, SIMULATED)


def _all_there(channel: np.ndarray, count: int, elevations_deg) -> np.ndarray:
    """`channel`, or SENSOR_MISMATCH where more than MAX_EMPTY of the channels between the lowest and the
    highest holding returns hold none (a tenth of an even share or less): a sensor with fewer beams."""
    n = len(elevations_deg)
    held = np.bincount(channel + 1, minlength=n + 1)[1:] > 0.1 * count / n
    if held.any():
        low, high = int(np.argmax(held)), n - 1 - int(np.argmax(held[::-1]))
        empty = int(np.count_nonzero(~held[low : high + 1]))
        if empty > MAX_EMPTY * (high - low + 1):
            raise ScanError(
                SENSOR_MISMATCH,
                f"the scan's returns fill {high - low + 1 - empty} of the {high - low + 1} channels of the policy's "
                f"sensor from {elevations_deg[low]:+g} to {elevations_deg[high]:+g} deg, {empty} between them "
                "empty: another sensor, with fewer beams",
            )
    return channel


def assign_channels(
    xyz: np.ndarray, ring: np.ndarray | None, table, check: ChannelCheck = ChannelCheck()
) -> tuple[np.ndarray, np.ndarray]:
    """`read_channels`' channel of every point (N,) int64 in [-1, channels) and the returns mask (N,) bool."""
    channels = read_channels(xyz, ring, table, check)
    return channels.channel, channels.returns


def _channel_of_ring(ring, returns, count: int, n: int, numbering: str, check: ChannelCheck) -> np.ndarray:
    """The channel each point's ring names under the policy's numbering; SENSOR_MISMATCH where the rings
    go past the sensor's."""
    ring = np.asarray(ring)
    channel = channel_of_ring(ring, n, numbering)
    outside = ((channel < 0) | (channel >= n)) & returns
    share_outside = np.count_nonzero(outside) / count
    if share_outside > check.max_disagreement:
        bad = ring[outside]
        raise ScanError(
            SENSOR_MISMATCH,
            f"rings outside 0-{n - 1} ({int(bad.min())} to {int(bad.max())}) on {share_outside:.0%} of returns: "
            f"the policy's sensor has {n} rings; this is another sensor, or a driver numbering them from another base",
        )
    return channel


def _calibrated(xyz, ring, returns, count: int, table: ChannelTable, check: ChannelCheck):
    """A unit-calibrated sensor's channels and beam origin: the ring's channel where the point's elevation
    lies within the unit's spread of it, seen from the origin from which each ring is one elevation; the
    scan's beams in order without a ring field."""
    if ring is None:
        return _by_beams(xyz, returns, count, table, check)
    n = len(table.elevations_deg)
    channel = _channel_of_ring(ring, returns, count, n, table.ring_numbering, check)
    inside = np.clip(channel, 0, n - 1)
    horizontal, z = cylindrical(xyz, returns)
    on = returns & (channel == inside)
    elevation, origin = min(
        ((elevations_from(horizontal, z, o), o) for o in table.origins),
        key=lambda seen: _spread_within(seen[0], inside, on, n),
    )
    width = table.spread_deg + table.tolerances_deg(check.tolerance)[inside]
    expected = np.asarray(table.elevations_deg, dtype=np.float64)[inside]
    with np.errstate(invalid="ignore"):
        agree = on & (np.abs(elevation - expected) <= width)
    share = 1.0 - np.count_nonzero(agree) / count
    if share > check.max_disagreement:
        by_beams, _, _ = _by_beams(xyz, returns, count, table, check)  # not the sensor's beams: SENSOR_MISMATCH
        raise ScanError(RING_MISMATCH, _disagreement(channel, by_beams, ~agree & returns, share, table))
    return np.where(agree, channel, -1), returns, origin


def _spread_within(elevation: np.ndarray, channel: np.ndarray, on: np.ndarray, channels: int) -> float:
    """The mean squared distance (deg^2) of the points' elevations from their channel's mean."""
    e, c = elevation[on], channel[on]
    held = np.maximum(np.bincount(c, minlength=channels), 1)
    mean = np.bincount(c, weights=e, minlength=channels) / held
    return float(np.mean((e - mean[c]) ** 2)) if len(e) else 0.0


def _by_beams(xyz, returns, count: int, table: ChannelTable, check: ChannelCheck):
    """Each point's channel from the scan's beams (with the returns and the origin they were seen from),
    from the first origin where they are the table's channels; SENSOR_MISMATCH with the reason of the
    origin whose beams held the most returns."""
    channels = len(table.elevations_deg)
    spacing = float(np.min(np.diff(table.elevations_deg))) if channels > 1 else LONE_SPACING_DEG
    refusals = []  # (unmatched share, the refusal or what words it): worded for the one reported only
    horizontal, z = cylindrical(xyz, returns)
    for origin in table.origins:
        elevation = elevations_from(horizontal, z, origin)
        centres, beam = find_beams(elevation, returns, spacing, channels)
        unmatched = 1.0 - np.count_nonzero(beam >= 0) / count
        if unmatched > check.max_unmatched:
            refusals.append((unmatched, (elevation, beam)))
            continue
        try:
            channel = align_beams(centres, table.elevations_deg, table.spread_deg)
        except ScanError as refusal:
            refusals.append((unmatched, refusal))
            continue
        return np.where(beam >= 0, channel[np.maximum(beam, 0)], -1), returns, origin
    unmatched, refusal = min(refusals, key=lambda refused: refused[0])
    if isinstance(refusal, ScanError):
        raise refusal
    raise ScanError(SENSOR_MISMATCH, _off_beams(*refusal, returns, unmatched, table))


def policy_points(xyz: np.ndarray, channel: np.ndarray, channels: int, rings, min_range: float) -> np.ndarray:
    """The returns on the policy's channels at `min_range` or farther, as (M, 3) float32.

    `channel` (N,) is each point's channel in [-1, channels), -1 for none (as `assign_channels` gives it)."""
    wanted = np.zeros(channels + 1, dtype=bool)  # the last entry: "no channel" (-1)
    wanted[list(rings)] = True
    keep = wanted[channel]
    selected = np.compress(keep, xyz, axis=0)
    if min_range > 0:
        selected = selected[np.linalg.norm(selected.astype(np.float64), axis=1) >= min_range]
    if len(selected) == 0:
        raise ScanError(FEW_POINTS, f"the scan holds no points on the policy's channels (rings {list(rings)})")
    return selected.astype(np.float32, copy=False)


def _unmatched(xyz, by_elevation, returns, share: float, elevations_deg) -> str:
    off = returns & (by_elevation < 0)
    x, y, z = (xyz[off, i].astype(np.float64) for i in range(3))
    angles = np.degrees(np.arctan2(z, np.hypot(x, y)))
    lo, hi = (float(np.percentile(angles, q)) for q in (1, 99))
    return (
        f"{share:.0%} of returns have an elevation no channel of the policy's sensor has "
        f"(they span {lo:+.1f} to {hi:+.1f} deg; the sensor's channels: {_degrees(elevations_deg)}): "
        "another sensor, or points that are not a LiDAR scan in the sensor frame"
    )


def _off_beams(elevation, beam, returns, share: float, table: ChannelTable) -> str:
    angles = elevation[returns & (beam < 0)]
    lo, hi = (float(np.percentile(angles, q)) for q in (1, 99))
    return (
        f"{share:.0%} of returns lie on no beam (they span {lo:+.1f} to {hi:+.1f} deg; the sensor's channels: "
        f"{_degrees(table.elevations_deg)}): another sensor, or points that are not a LiDAR scan in the sensor frame"
    )


def _degrees(elevations_deg) -> str:
    e = [float(v) for v in elevations_deg]
    steps = {round(b - a, 6) for a, b in zip(e, e[1:], strict=False)}
    if len(e) > 2 and len(steps) <= 2 and max(steps) - min(steps) < 1e-3 and all(math.isfinite(v) for v in e):
        return f"{e[0]:+g} to {e[-1]:+g} deg every {sum(steps) / len(steps):.3g} deg"
    return ", ".join(f"{v:+g}" for v in e)


def _disagreement(ring: np.ndarray, seen: np.ndarray, disagree: np.ndarray, share: float, table: ChannelTable) -> str:
    rings, counts = np.unique(ring[disagree], return_counts=True)
    worst = rings[counts.argmax()]
    seen = seen[disagree & (ring == worst)]
    seen = seen[seen >= 0]
    says = (
        f"their elevation says channel {np.bincount(seen).argmax()}" if len(seen) else "their elevation fits no channel"
    )
    first = "lowest" if table.ring_numbering == LOWEST_FIRST else "highest"
    return (
        f"the ring field disagrees with the points' elevation angles on {share:.0%} of points "
        f"(channel {worst}: {says}); "
        f"this driver numbers lasers differently from ring 0 = {first} elevation (the policy's ring_numbering "
        f"{table.ring_numbering}): select by elevation (no ring) or renumber the rings"
    )
