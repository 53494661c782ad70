"""Where the ground is, from the scan itself: the sensor's height above it, checked against the policy's.

The row map's height band is relative to the sensor, so a policy trained at 0.40 m reads other
plants (and at 0.20 m the ground itself) from a sensor mounted elsewhere. Every scan carries its
own answer: the downward rings of a VLP-16 hit the ground 1.5-2.5 m around a sensor at 0.40 m.
A plane is fitted to those returns by RANSAC and refined by least squares on its inliers; the
sensor's height is its distance from that plane, which a roll or pitch of the robot over the
ground does not change, and the plane's tilt is the robot's roll and pitch. Nothing lies below the
ground, so the best plane is no ground at all where returns lie well beneath it (the lowest leaves
of a layer hiding the ground, plants cut at some height by a plane through them). Only the channels
of the policy's own sensor table pointing further down than the largest accepted tilt are used
(a VLP-16's -15 to -9 deg, an OS1-128's 37 lowest), so that each of them points at the ground
whichever way the robot leans. The height is the beams' (the follower moves a scan published below
them, ouster-ros' sensor frame, up to where they start), as the simulator's mount height is.

Every setting of the check has bounds (`BOUNDS`): a tolerance of a metre or a grace of 10**9 scans
would be a check that never stops the robot.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from croprl.deploy.config import Bounds

SAMPLE = 128  # returns the hypotheses are scored on
FITTED = 512  # returns the plane is refined on (every k-th candidate): a millimetre, well inside the tolerance
SEED = 20240601  # the same hypotheses for the same scan: a replay repeats the robot's decisions
SEARCH_TILT_DEG = 30.0  # deg, planes up to this tilt are looked for (and a tilt past max_tilt_deg reported)
LOWEST = 0.10  # m, planes nearer the sensor are not looked for: a leaf touching it lies on every plane through it
BELOW = 0.15  # m, a return this far beneath a plane is below it: more than ground that bends away within 2.5 m
# (10 cm on a crest of 3-degree undulations 12 m long), less than the gap under the lowest leaves
MAX_BELOW = 0.10  # share of the downward rings' returns below the plane allowed (the ground through gaps in leaves)


BOUNDS = {
    # past a whole 0.1 m level of the row map's height band, the band reads other parts of the plants
    "tolerance": Bounds(0.005, 0.10, "m"),
    # a VLP-16's lowest ring (-15 deg) must point further down than max_tilt_deg + 1 (`rings`)
    "max_tilt_deg": Bounds(1.0, 12.0, "deg"),
    "min_returns": Bounds(50, 3600, whole=True),  # 3600: two rings' revolution, all that max_tilt_deg 12 leaves
    "inlier_distance": Bounds(0.01, 0.10, "m"),  # wider: the plants' lowest leaves would be on the plane
    "grace_scans": Bounds(0, 30, whole=True),  # 3 s at 10 Hz, the watchdog's longest scan_timeout
    "hypotheses": Bounds(16, 4096, whole=True),
}


@dataclass(frozen=True)
class GroundCheck:
    tolerance: float = 0.03  # m, a measured height further than this from the policy's mount stops the robot
    max_tilt_deg: float = 8.0  # deg, roll/pitch of the ground in the sensor frame the robot still drives at
    min_returns: int = 200  # ground returns (plane inliers) needed to measure; fewer: the ground is not seen
    inlier_distance: float = 0.03  # m, a return this near the plane is on it (VLP-16 range accuracy +-3 cm)
    grace_scans: int = 10  # scans (1 s at 10 Hz) a hidden ground may last after the last one measured in tolerance
    hypotheses: int = 256  # RANSAC planes per scan: misses a ground that is a third of the returns with p < 1e-4

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"GroundCheck.{name}", getattr(self, name)))

    def rings(self, elevations_deg) -> np.ndarray:
        """(channels + 1,) bool by channel (the last entry: no channel): the rings that can see the ground."""
        low = np.asarray(elevations_deg, dtype=np.float64) <= -(self.max_tilt_deg + 1.0)
        return np.append(low, False)


@dataclass(frozen=True)
class Ground:
    height: float  # m, the sensor's distance from the ground plane
    tilt_deg: float  # deg, the plane's normal from the sensor's z axis
    returns: int  # returns on the plane


def measure_ground(
    xyz: np.ndarray, channel: np.ndarray, elevations_deg, check: GroundCheck = GroundCheck()
) -> Ground | None:
    """The ground plane the scan's downward rings see, or None where too little of it is seen.

    `channel` (N,) is each point's channel, -1 for none and for non-returns (as `assign_channels` gives it)."""
    candidates = np.flatnonzero(check.rings(elevations_deg)[channel])
    if len(candidates) < check.min_returns:
        return None
    stride = -(-len(candidates) // FITTED)  # every stride-th candidate: the fit needs several hundred
    points = xyz[candidates[::stride]].astype(np.float64)
    sample = points[:: max(1, len(points) // SAMPLE)]
    hypotheses = _hypotheses(sample, check)
    if hypotheses is None:
        return None
    normals, offsets = hypotheses  # planes n . p + d = 0 with n pointing up: d is the sensor's height above it
    best = int(np.argmax((np.abs(sample @ normals.T + offsets) < check.inlier_distance).sum(axis=0)))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(2):  # least squares on the inliers, twice: the second pass on the refined plane's inliers
        on = points[np.abs(points @ normal + offset) < check.inlier_distance]
        if len(on) * stride < check.min_returns:
            return None
        normal, offset = _fit_plane(on)
    above = points @ normal + offset  # signed distance from the plane, + towards the sensor
    count = int(np.count_nonzero(np.abs(above) < check.inlier_distance)) * stride
    below = np.count_nonzero(above < -BELOW) / len(points)
    if offset <= 0 or count < check.min_returns or below > MAX_BELOW:
        return None
    return Ground(height=offset, tilt_deg=math.degrees(math.acos(min(1.0, float(normal[2])))), returns=count)


@functools.cache
def _triples(count: int) -> np.ndarray:
    """(count, 3) fractions in [0, 1): which returns each hypothesis is drawn through, the same every scan."""
    return np.random.default_rng(SEED).random((count, 3))


def _hypotheses(sample: np.ndarray, check: GroundCheck) -> tuple[np.ndarray, np.ndarray] | None:
    """Planes through triples of returns: those LOWEST or more below the sensor tilted less than
    SEARCH_TILT_DEG, as (K, 3) normals and (K,) offsets."""
    triples = (_triples(check.hypotheses) * len(sample)).astype(np.int64)
    a = sample[triples[:, 0]]
    u, v = (sample[triples[:, 1]] - a).T, (sample[triples[:, 2]] - a).T
    normals = np.stack((u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]), axis=1)
    length = np.sqrt(np.einsum("ij,ij->i", normals, normals))
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = normals / length[:, None]  # three collinear returns: NaN, fails the test below
    normals *= np.where(normals[:, 2:] < 0, -1.0, 1.0)
    offsets = -np.einsum("ij,ij->i", normals, a)
    level = (normals[:, 2] >= math.cos(math.radians(SEARCH_TILT_DEG))) & (offsets > LOWEST)
    if not level.any():
        return None
    return normals[level], offsets[level]


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares plane n . p + d = 0 (n up) through `points`: the direction they spread least in."""
    centre = points.mean(axis=0)
    spread = points - centre
    _, vectors = np.linalg.eigh(spread.T @ spread)
    normal = vectors[:, 0]
    if normal[2] < 0:
        normal = -normal
    return normal, float(-normal @ centre)
