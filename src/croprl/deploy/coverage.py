"""Does a scan go round the sensor? The share of the azimuth sectors the policy's sensor sees that hold a return.

A driver that publishes part of a revolution (a cut packet stream, a header counting fewer points
than were sent, a file cut short) hands the policy a row map with one side missing: it steers away
from the side it cannot see. On flat ground a VLP-16's downward rings return in every direction,
so a real revolution fills every sector but those its own robot hides. A mount that hides part of
the revolution in training too (the policy's `sector_deg`: a front-half sensor, a mast behind) is
measured against what it leaves: the sectors wholly inside it, so that an empty rear is no fault of
a front-half sensor's scan, while a scan that covers less than the policy's own sector still stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from croprl.deploy.config import FULL_CIRCLE, Bounds
from croprl.world.lidar import in_sector

SAMPLED = 2048  # returns the sectors are counted on: a real revolution puts hundreds in every sector


@dataclass(frozen=True)
class CoverageCheck:
    sectors: int = 36  # azimuth sectors of 10 deg
    min_coverage: float = 0.75  # share of sectors with a return: a robot may hide a quarter; half a revolution stops

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"CoverageCheck.{name}", getattr(self, name)))


BOUNDS = {
    "sectors": Bounds(4, 3600, whole=True),
    # below a quarter of the revolution, a scan cut short by a driver fault passes for a whole one
    "min_coverage": Bounds(0.25, 1.0),
}


def sectors_seen(sectors: int, sector_deg=FULL_CIRCLE) -> np.ndarray:
    """(sectors,) bool: the azimuth sectors (sector 0 starting at -180 deg) wholly inside the mount's
    `sector_deg`; the one holding its middle where it is narrower than a sector."""
    lo = -180.0 + np.arange(sectors) * (360.0 / sectors)
    inside = in_sector(lo, sector_deg) & in_sector(lo + 360.0 / sectors, sector_deg)
    if not inside.any():
        start, end = sector_deg
        middle = start + 0.5 * ((end - start) % 360.0)
        inside[int(((middle + 180.0) % 360.0) * sectors / 360.0) % sectors] = True
    return inside


def sectors_filled(xyz: np.ndarray, returns: np.ndarray, sectors: int, seen: np.ndarray | None = None) -> np.ndarray:
    """(sectors,) bool: the azimuth sectors holding returns, sector 0 starting at azimuth -180 deg.

    A sector counts when it holds a tenth of the returns an even spread over the `seen` sectors (all
    where None) would put there: a few stray points in the missing half of a revolution do not make it whole."""
    # Sample the returns, never the raw array: a stride over slots can land on nothing but the
    # non-returns (NaN at every other index of an organized cloud, +inf every 10th point) and call a
    # whole revolution empty. Drivers send returns in firing order (or ring by ring), azimuth after
    # azimuth, so every k-th return keeps each direction's share, for 2048 arctangents, not 20 000.
    valid = np.flatnonzero(returns)
    valid = valid[:: max(1, len(valid) // SAMPLED)]
    points = xyz[valid].astype(np.float64)
    azimuth = np.arctan2(points[:, 1], points[:, 0])  # [-pi, pi]
    sector = np.clip(((azimuth + math.pi) * (sectors / (2 * math.pi))).astype(np.int64), 0, sectors - 1)
    spread = sectors if seen is None else max(1, int(np.count_nonzero(seen)))
    return np.bincount(sector, minlength=sectors) >= max(1.0, 0.1 * len(points) / spread)


def describe_gap(filled: np.ndarray) -> str:
    """The longest circular run of empty sectors, in degrees of azimuth (x forward, counter-clockwise)."""
    if not (~filled).any():
        return "no sector is empty"
    if not filled.any():
        return "every sector is empty"
    start = int(np.argmax(filled))  # begin at a filled sector so that no run wraps around
    best, best_at, run = 0, 0, 0
    for k, empty in enumerate(np.roll(~filled, -start)):
        run = run + 1 if empty else 0
        if run > best:
            best, best_at = run, k - run + 1
    width = 360.0 / len(filled)
    lo = -180.0 + ((best_at + start) % len(filled)) * width
    hi = (lo + best * width + 180.0) % 360.0 - 180.0
    return f"no return from azimuth {lo:+.0f} to {hi:+.0f} deg counter-clockwise ({best * width:.0f} deg)"
