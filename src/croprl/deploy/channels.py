"""Which points of a scan the policy reads: the middle channels, chosen by ring and checked by elevation.

The policy was trained on rings 6-9 of a VLP-16 (-3, -1, +1, +3 deg). Drivers differ in how they
number lasers: the ROS Velodyne driver numbers by elevation (ring 0 = -15 deg), the raw packet
order is the firing order (-15, +1, -13, +3, ...). A ring field that disagrees with the point's own
elevation angle would select the wrong channels and silently give a different row map, so the ring
is only trusted where the elevation agrees, and a scan where it mostly does not is refused. Without
a ring field the channel is the nearest elevation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ScanError(ValueError):
    """A scan that cannot be turned into a row map (the robot stops and says why)."""


@dataclass(frozen=True)
class ChannelCheck:
    tolerance_deg: float = 0.8  # deg, a point belongs to a channel within this of its elevation (VLP-16: 2 deg apart)
    max_disagreement: float = 0.01  # share of points whose ring and elevation disagree before the scan is refused


def channel_by_elevation(xyz: np.ndarray, elevations_deg, tolerance_deg: float) -> np.ndarray:
    """Index of the channel each finite point's elevation angle falls on, -1 where none is near enough.

    Compares tan(elevation) = z / horizontal distance with the channels' tangents (monotonic, so the
    nearest angle is the nearest tangent bin): no arctan per point, the 2 ms budget is the reason."""
    elevations = np.radians(np.asarray(elevations_deg, dtype=np.float64))
    tolerance = np.radians(tolerance_deg)
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = z / np.sqrt(x * x + y * y)  # +-inf straight up or down: no channel
    nearest = np.searchsorted(np.tan(0.5 * (elevations[1:] + elevations[:-1])), slope)
    lo, hi = np.tan(elevations - tolerance), np.tan(elevations + tolerance)
    near = (slope >= lo[nearest]) & (slope <= hi[nearest])
    return np.where(near, nearest, -1)


def select_channels(
    xyz: np.ndarray,
    ring: np.ndarray | None,
    elevations_deg,
    rings,
    min_range: float = 0.0,
    check: ChannelCheck = ChannelCheck(),
) -> np.ndarray:
    """The finite points on the policy's channels at `min_range` or farther, as (M, 3) float32.

    xyz: (N, 3) finite or not; ring: (N,) integers or None."""
    finite = np.isfinite(xyz[:, 0] + xyz[:, 1] + xyz[:, 2])  # NaN or inf in any coordinate
    count = np.count_nonzero(finite)
    if count == 0:
        raise ScanError("the scan holds no finite points")
    # every point, finite or not (a non-finite one fits no channel): one gather at the end, not two
    by_elevation = channel_by_elevation(xyz, elevations_deg, check.tolerance_deg)
    if ring is None:
        channel = by_elevation
    else:
        channel = np.asarray(ring).astype(np.int64, copy=False)
        disagree = (channel != by_elevation) & finite
        share = np.count_nonzero(disagree) / count
        if share > check.max_disagreement:
            raise ScanError(_disagreement(channel, by_elevation, disagree, share))
        if share > 0:
            channel = np.where(disagree, -1, channel)  # the few stray points are dropped, not guessed
    wanted = np.zeros(len(elevations_deg) + 1, dtype=bool)  # the last entry: "no channel" (-1)
    wanted[list(rings)] = True
    keep = wanted[np.clip(channel, -1, len(elevations_deg))] & finite
    selected = np.compress(keep, xyz, axis=0)
    if min_range > 0:
        selected = selected[np.linalg.norm(selected.astype(np.float64), axis=1) >= min_range]
    if len(selected) == 0:
        raise ScanError(f"the scan holds no points on the policy's channels (rings {list(rings)})")
    return selected.astype(np.float32, copy=False)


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
