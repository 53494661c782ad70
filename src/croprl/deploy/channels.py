"""Which points of a scan the policy reads: the middle channels, chosen by ring and checked by elevation.

The policy was trained on rings 6-9 of a VLP-16 (-3, -1, +1, +3 deg). Drivers differ in how they
number lasers: the ROS Velodyne driver numbers by elevation (ring 0 = -15 deg), the raw packet
order is the firing order (-15, +1, -13, +3, ...). A ring field that disagrees with the point's own
elevation angle would select the wrong channels and silently give a different row map, so the ring
is only trusted where the elevation agrees, and a scan where it mostly does not is refused. Without
a ring field the channel is the nearest elevation, and a scan whose elevations mostly fit no channel
of the policy's sensor (a 32- or 128-beam scanner, random points) is refused: nearest-elevation
matching would otherwise pick "the middle channels" out of any cloud.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from croprl.deploy.config import Bounds
from croprl.deploy.reasons import FEW_POINTS, NO_POINTS, RING_MISMATCH, SENSOR_MISMATCH, ScanError

__all__ = ["ChannelCheck", "ScanError", "assign_channels", "channel_by_elevation", "policy_points", "returns_of"]


@dataclass(frozen=True)
class ChannelCheck:
    tolerance_deg: float = 0.8  # deg, a point belongs to a channel within this of its elevation (VLP-16: 2 deg apart)
    max_disagreement: float = 0.01  # share of returns whose ring and elevation disagree before the scan is refused
    max_unmatched: float = 0.05  # share of returns whose elevation is no channel's: another sensor's scan

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"ChannelCheck.{name}", getattr(self, name)))


BOUNDS = {
    # a VLP-16's channels are 2 deg apart: a tolerance of half that would give a point to two channels
    "tolerance_deg": Bounds(0.05, 0.99, "deg"),
    # past these shares another sensor's or a mis-numbered scan passes for the policy's own
    "max_disagreement": Bounds(0.0, 0.2),
    "max_unmatched": Bounds(0.0, 0.25),
}


def returns_of(xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: the points that are returns. NaN, inf and the origin (0, 0, 0), which organized
    clouds use for "no return", are not: the origin would otherwise occupy the cell ahead of the robot."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    with np.errstate(over="ignore", invalid="ignore"):
        r2 = x * x + y * y + z * z
    return np.isfinite(r2) & (r2 > 0)


def channel_by_elevation(xyz: np.ndarray, elevations_deg, tolerance_deg: float, returns=None) -> np.ndarray:
    """Index of the channel each finite point's elevation angle falls on, -1 where none is near enough
    (and for the points that are not `returns`, where given).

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


def assign_channels(
    xyz: np.ndarray, ring: np.ndarray | None, elevations_deg, check: ChannelCheck = ChannelCheck()
) -> tuple[np.ndarray, np.ndarray]:
    """The channel of every point (N,) int64 in [-1, channels), -1 for none (every non-return among them),
    and the returns mask (N,) bool.

    Refuses (ScanError) a scan without returns, one from a sensor whose rings or elevations are not
    `elevations_deg`'s, and one whose ring field numbers the lasers differently."""
    returns = returns_of(xyz)
    count = int(np.count_nonzero(returns))
    if count == 0:
        raise ScanError(NO_POINTS, "the scan holds no returns (every point NaN, inf or at the origin)")
    n = len(elevations_deg)
    # non-returns get no channel here, so no later step needs the returns mask again
    by_elevation = channel_by_elevation(xyz, elevations_deg, check.tolerance_deg, returns)
    unmatched = (np.count_nonzero(by_elevation < 0) - (len(xyz) - count)) / count  # non-returns are -1 too
    if ring is None:
        if unmatched > check.max_unmatched:
            raise ScanError(SENSOR_MISMATCH, _unmatched(xyz, by_elevation, returns, unmatched, elevations_deg))
        return by_elevation, returns
    channel = np.asarray(ring).astype(np.int64, copy=False)
    outside = ((channel < 0) | (channel >= n)) & returns
    share_outside = np.count_nonzero(outside) / count
    if share_outside > check.max_disagreement:
        bad = channel[outside]
        raise ScanError(
            SENSOR_MISMATCH,
            f"rings outside 0-{n - 1} ({int(bad.min())} to {int(bad.max())}) on {share_outside:.0%} of returns: "
            f"the policy's sensor has {n} rings; this is another sensor, or a driver numbering them from another base",
        )
    agree = channel == by_elevation
    share = 1.0 - np.count_nonzero(agree & returns) / count
    if share > check.max_disagreement:
        if unmatched > check.max_unmatched:
            raise ScanError(SENSOR_MISMATCH, _unmatched(xyz, by_elevation, returns, unmatched, elevations_deg))
        raise ScanError(RING_MISMATCH, _disagreement(channel, by_elevation, ~agree & returns, share))
    # the few stray points are dropped, not guessed; what remains is in [-1, channels), safe to index by
    return np.where(agree, by_elevation, -1), returns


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


def _degrees(elevations_deg) -> str:
    e = [float(v) for v in elevations_deg]
    steps = {round(b - a, 6) for a, b in zip(e, e[1:], strict=False)}
    if len(e) > 2 and len(steps) == 1 and all(math.isfinite(v) for v in e):
        return f"{e[0]:+g} to {e[-1]:+g} deg every {steps.pop():g} deg"
    return ", ".join(f"{v:+g}" for v in e)


def _disagreement(ring: np.ndarray, by_elevation: np.ndarray, disagree: np.ndarray, share: float) -> str:
    rings, counts = np.unique(ring[disagree], return_counts=True)
    worst = rings[counts.argmax()]
    seen = by_elevation[disagree & (ring == worst)]
    seen = seen[seen >= 0]
    says = (
        f"their elevation says channel {np.bincount(seen).argmax()}" if len(seen) else "their elevation fits no channel"
    )
    return (
        f"the ring field disagrees with the points' elevation angles on {share:.0%} of points (ring {worst}: {says}); "
        "this driver numbers lasers differently from ring 0 = lowest elevation: select by elevation (no ring) "
        "or renumber the rings"
    )
