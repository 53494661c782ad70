"""The revolution's coverage is measured on the scan's returns, whatever its non-returns look like.

A driver or a file may fill slots with NaN, +inf or the origin anywhere in the array (an organized
cloud's misses at every other index, an inf every 10th point). A whole revolution with such slots
drives with every sector filled; a revolution cut short still stops, with its code.
"""

from __future__ import annotations

import numpy as np
import pytest

from croprl.deploy import STOP, RowFollower
from croprl.deploy.coverage import sectors_filled
from deploy_support import azimuth_deg, recording


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return recording(tmp_path_factory)


def interleave(xyz: np.ndarray, ring: np.ndarray, period: int, fill: float, slots: int):
    """`slots` points: a non-return (x = y = z = `fill`) at every index divisible by `period`, the scan's
    returns in order between them (every k-th, so that they still go round)."""
    slot = np.arange(slots) % period == 0
    keep = np.linspace(0, len(xyz) - 1, np.count_nonzero(~slot)).astype(np.int64)
    out, rings = np.full((slots, 3), fill, dtype=xyz.dtype), np.zeros(slots, dtype=ring.dtype)
    out[~slot], rings[~slot] = xyz[keep], ring[keep]
    return out, rings


def half(xyz: np.ndarray, ring: np.ndarray):
    keep = azimuth_deg(xyz) >= 0
    return xyz[keep], ring[keep]


# The sizes are ones where a stride over the array's slots (every 10th of 20 480, every 14th of the
# organized VLP-16's 28 800, every 12th of 24 576) would land on nothing but the fills: the way coverage once read 0 %.
@pytest.mark.parametrize(
    ("period", "fill", "slots", "cut", "code"),
    [
        (10, np.inf, 20480, None, None),  # +inf every 10th point
        (2, np.nan, 28800, None, None),  # an organized cloud's 16 x 1800 slots, NaN at every other index
        (2, 0.0, 28800, None, None),  # the same with the origin for "no return"
        (3, -np.inf, 24576, None, None),  # -inf every third
        (2, np.nan, 28800, half, "partial_revolution"),  # half a revolution stays half, whatever fills its slots
        (10, np.inf, 20480, half, "partial_revolution"),
    ],
)
def test_coverage_counts_the_returns_not_the_slots(rec, period, fill, slots, cut, code):
    xyz, ring = rec.xyz_ring(5)
    if cut is not None:
        xyz, ring = cut(xyz, ring)
    faulty, faulty_ring = interleave(xyz, ring, period, fill, slots)
    follower = RowFollower(rec.onnx_path)
    command = follower.step(faulty, faulty_ring)
    assert follower.stop_code == code, follower.stop_reason
    assert (command == STOP) == (code is not None)
    returns = np.isfinite(faulty).all(axis=1) & (faulty != 0).any(axis=1)
    clean = sectors_filled(xyz, np.ones(len(xyz), dtype=bool), 36)
    assert (sectors_filled(faulty, returns, 36) == clean).all()  # the slots change no sector
    if code is None:
        assert follower.last_report.coverage == 1.0
