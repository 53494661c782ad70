"""A dense sensor's channels found in the scan itself: its beams, matched to the policy's table by their order.

An Ouster is calibrated unit by unit: its own beam elevations (`beam_altitude_angles`) lie up to
0.8 deg from the datasheet's uniform table, more than two channel spacings of an OS1-128 (0.33 deg),
so the nearest table elevation names the wrong channel, and no tolerance both reads such a unit
and refuses an OS1-64 (whose channels are every other one of the 128's). What does not vary from
unit to unit is how many beams there are and in what order: a scan's beams, found as the narrow
peaks of its returns' elevations, are the table's channels in order, and a scan with beams closer
together than the table's, or every few channels only, is another sensor.

The peaks are narrow only where the elevation is measured from where the beams start. Ouster's
beams leave the spin axis `beam_origin` m out, and ouster-ros publishes the points either in the
lidar frame (origin on the spin axis at the beams' height) or in the sensor frame, `frame_height` m
below it: 38 mm there turn a point 2 m away 1.1 deg down. The scan is tried from each origin its
driver may use (none: the simulator's own scans) and read from the one where its beams are peaks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from croprl.deploy.reasons import SENSOR_MISMATCH, ScanError

BIN_DEG = 0.02  # deg, the elevation histogram's bins: a calibrated unit's beam spreads over a few thousandths
MIN_PER_BIN = 3  # returns in a bin for it to be part of a beam: a few stray points bridge no gap
PEAK_WIDTH = 0.25  # share of the table's narrowest spacing a beam may spread over; wider is no beam
MIN_SHARE = 0.1  # of an even share of the returns per channel: fewer on a peak and it is no beam, its points none
MAX_SKIPPED = 1 / 16  # share of the channels between the lowest and highest beam that may see nothing


@dataclass(frozen=True)
class BeamOrigin:
    """Where the beams start, in the frame of the published points."""

    radius: float = 0.0  # m, from the spin axis (Ouster's lidar_origin_to_beam_origin_mm)
    height: float = 0.0  # m, above the frame's origin (ouster-ros' sensor frame: the lidar frame's z in it)


SIMULATED = BeamOrigin()  # the simulator's scans (and every sensor whose beams start on the spin axis)


def cylindrical(xyz: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) float64 each: the returns' horizontal distance from the z axis and height (NaN for the non-returns)."""
    x, y, z = (np.where(returns, xyz[:, i], np.nan).astype(np.float64) for i in range(3))
    with np.errstate(over="ignore", invalid="ignore"):
        return np.sqrt(x * x + y * y), z


def elevations_from(horizontal: np.ndarray, z: np.ndarray, origin: BeamOrigin) -> np.ndarray:
    """(N,) float64 deg: each point's elevation seen from `origin` (`cylindrical`'s distances; NaN stays NaN)."""
    return np.degrees(np.arctan2(z - origin.height, horizontal - origin.radius))


def find_beams(elevation: np.ndarray, returns: np.ndarray, spacing_deg: float, channels: int):
    """The scan's beams: (B,) float64 centre elevations (deg, ascending) and (N,) int64 the beam of each
    point, -1 for none (non-returns, points between beams, a peak too wide or too thin to be a beam)."""
    count = int(np.count_nonzero(returns))
    edges = int(math.ceil(180.0 / BIN_DEG)) + 1
    index = np.full(len(elevation), edges, dtype=np.int64)  # the last bin: no return
    index[returns] = np.clip(((elevation[returns] + 90.0) / BIN_DEG).astype(np.int64), 0, edges - 1)
    counts = np.bincount(index, minlength=edges + 1)[:edges]
    dense = np.concatenate(([0], (counts >= MIN_PER_BIN).astype(np.int8), [0]))
    starts, ends = np.flatnonzero(np.diff(dense) == 1), np.flatnonzero(np.diff(dense) == -1)  # runs [start, end)
    total = np.concatenate(([0], np.cumsum(counts)))
    held = total[ends] - total[starts]
    narrow = (ends - starts) * BIN_DEG <= max(2 * BIN_DEG, PEAK_WIDTH * spacing_deg)
    beam = narrow & (held >= MIN_SHARE * count / channels)
    starts, ends, held = starts[beam], ends[beam], held[beam]
    label_of_bin = np.full(edges + 1, -1, dtype=np.int64)
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):  # a few hundred beams at most
        label_of_bin[a:b] = k
    labels = label_of_bin[index]
    on = labels >= 0
    centres = np.bincount(labels[on], weights=elevation[on], minlength=len(starts)) / np.maximum(held, 1)
    return centres, labels


def align_beams(centres: np.ndarray, table_deg, spread_deg: float) -> np.ndarray:
    """(B,) int64: the channel of each beam (centres ascending), or ScanError(SENSOR_MISMATCH) where the
    beams are not the table's channels in order (closer together, every few channels only, or further
    from them than a unit's calibration puts its beams: `spread_deg`)."""
    table = np.asarray(table_deg, dtype=np.float64)
    channels = len(table)
    if len(centres) == 0:
        raise ScanError(SENSOR_MISMATCH, "no beam in the scan's elevations: not a spinning LiDAR's scan")
    gaps = np.diff(table) if channels > 1 else np.array([np.inf])
    first = int(np.argmin(np.abs(table - centres[0])))
    offset = [0]  # each beam's channel counted from the lowest beam's, by the table's spacing where it lies
    for below, above in zip(centres[:-1], centres[1:], strict=True):
        gap = gaps[min(max(first + offset[-1], 0), len(gaps) - 1)]
        step = int(round((above - below) / gap))
        if step < 1:
            raise ScanError(
                SENSOR_MISMATCH,
                f"the scan's beams lie {above - below:.2f} deg apart at {below:+.2f} deg, where the policy's sensor "
                f"has its channels {gap:.2f} deg apart: another sensor, with more beams",
            )
        offset.append(offset[-1] + step)
    offset = np.asarray(offset, dtype=np.int64)
    span = int(offset[-1]) + 1
    skipped = span - len(centres)
    if span > channels or skipped > max(1, int(MAX_SKIPPED * span)):
        raise ScanError(
            SENSOR_MISMATCH,
            f"the scan's {len(centres)} beams ({centres[0]:+.2f} to {centres[-1]:+.2f} deg) would fill {span} of "
            f"the policy's sensor's {channels} channels with {skipped} between them empty: another sensor",
        )
    starts = np.arange(channels - span + 1)
    fits = ((centres[None, :] - table[starts[:, None] + offset[None, :]]) ** 2).sum(axis=1)
    channel = int(starts[np.argmin(fits)]) + offset
    off = centres - table[channel]
    worst = int(np.argmax(np.abs(off)))
    if abs(off[worst]) > spread_deg:
        raise ScanError(
            SENSOR_MISMATCH,
            f"the scan's beam at {centres[worst]:+.2f} deg lies {off[worst]:+.2f} deg from the policy's channel "
            f"{int(channel[worst])} ({table[channel[worst]]:+.2f} deg), more than a unit's calibration puts it "
            f"({spread_deg:g} deg): another sensor, or another revision's field of view",
        )
    return channel
