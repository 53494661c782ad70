"""Is the corridor bounded on both sides? Plants left and right of the robot, in the near part of its row map.

Every policy here was trained between two rows. Where plants stand on one side only (a field's outer
lane, a row missing for metres) its row map is a picture it never saw: in the simulator the policies
hold a lane a few centimetres nearer the visible row and, in bends, drive into it
(`scripts/one_sided_corridor.py`, docs/deployment.md). So the robot stops, with
`one_sided_corridor`, where its own row map shows no plant on one side for `grace_scans` scans, unless
the policy was trained for such corridors (its policy.json says `one_sided_corridors: true`).

A side is judged in the policy's own row map: occupied cells from `margin` to `reach` beside the
robot's centre line, in the first `ahead` metres. Near the robot because rows bend across the centre
line farther ahead (at Table 3's f = 2.6 rad/m a row 0.35 m to one side is on the other within 1 m);
not nearer than `margin`, where the visible row's leaves reach over; not farther than `reach`, where
the row beyond a missing one stands (1.5 row spacings out). A sparse row leaves one window empty now
and then, so a side may go unseen for `grace_scans` scans: a gap of a few plants passes, an outer
lane does not. Lateral distances are in the row map's own units: metres on fixed cells, metres at its
`spacing_reference` on a map in units of the row spacing (so they scale with the field's rows).
The defaults are the measured ones (docs/deployment.md, "One-sided corridors"): between two rows no
stop in 65 566 simulated scans, and 9 in 36 575 more of the robust world's, all in one 2 m run of
missing plants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from croprl.deploy.config import Bounds, DeployConfigError
from croprl.rowmap import RowMapConfig

SIDES = ("right", "left")  # -y, +y in the sensor frame

BOUNDS = {
    "ahead": Bounds(0.1, 3.0, "m"),  # one forward cell at least, the paper's whole 3 m window at most
    "margin": Bounds(0.0, 0.3, "m"),  # wider: the neighbour row of a 0.6 m field (0.3 m out) would vanish in it
    "reach": Bounds(0.2, 1.5, "m"),  # the window's half-width at most
    "min_cells": Bounds(1, 100, whole=True),
    "grace_scans": Bounds(0, 30, whole=True),  # 3 s at 10 Hz (1.7 m driven), the ground check's longest grace
}


@dataclass(frozen=True)
class CorridorCheck:
    ahead: float = 0.8  # m of the row map ahead of the sensor that the sides are judged in
    margin: float = 0.1  # m beside the centre line that count for neither side
    reach: float = 0.7  # m beside the centre line: plants farther out do not bound this corridor
    min_cells: int = 1  # occupied cells that make a side bounded
    grace_scans: int = 10  # scans a side may go unseen (1 s at 10 Hz): a gap of a few plants

    def __post_init__(self):
        for name, bounds in BOUNDS.items():
            object.__setattr__(self, name, bounds.check(f"CorridorCheck.{name}", getattr(self, name)))


@dataclass(frozen=True)
class Window:
    """The cells a CorridorCheck reads in one row map layout: forward rows, and the columns of each side."""

    rows: slice
    right: slice
    left: slice

    @staticmethod
    def of(check: CorridorCheck, row_map: RowMapConfig) -> Window:
        """The window in `row_map`'s cells; DeployConfigError where the map does not hold it whole."""
        delta = row_map.voxel_size
        first = math.ceil(-row_map.x_min / delta - 1e-9)  # the first forward row at or ahead of the sensor
        last = first + round(check.ahead / delta)
        centre = -row_map.y_min / delta  # the robot's centre line, in columns (any lateral scale)
        inner, outer = round(check.margin / delta), round(check.reach / delta)
        right = slice(round(centre) - outer, round(centre) - inner)
        left = slice(round(centre) + inner, round(centre) + outer)
        if last <= first or outer <= inner:
            raise DeployConfigError(
                f"CorridorCheck(ahead={check.ahead:g}, margin={check.margin:g}, reach={check.reach:g}) leaves no whole "
                f"{delta:g} m cell of the policy's row map ahead, or between margin and reach: no side could be seen"
            )
        if first < 0 or last > row_map.cells_x or right.start < 0 or left.stop > row_map.cells_y:
            raise DeployConfigError(
                f"the policy's row map (x {row_map.x_min:g} to {row_map.x_min + row_map.x_length:g} m, y "
                f"{row_map.y_min:g} to {row_map.y_min + row_map.y_length:g} m) does not hold the corridor check's "
                f"window ({check.ahead:g} m ahead, {check.reach:g} m to each side): give a CorridorCheck that fits it "
                "(or export a policy trained for one-sided corridors)"
            )
        return Window(slice(first, last), right, left)

    def sides(self, frame: np.ndarray) -> tuple[int, int]:
        """Occupied cells (right, left) of one row map (cells_x, cells_y)."""
        near = frame[self.rows]
        return int(np.count_nonzero(near[:, self.right])), int(np.count_nonzero(near[:, self.left]))


class CorridorBounds:
    """One robot's memory of its corridor's sides: scans since plants were last seen on each."""

    def __init__(self, check: CorridorCheck, row_map: RowMapConfig):
        self.check = check
        self.window = Window.of(check, row_map)
        self.unseen = [0, 0]  # a start counts as seen: the grace lets a sparse row's first window pass

    def tick(self) -> None:
        """One scan arrived (usable or not): a side not seen since grows older."""
        self.unseen = [n + 1 for n in self.unseen]

    def judge(self, cells: tuple[int, int]) -> int | None:
        """Renew the sides this scan's cells (right, left) bound; the index of a side unseen for longer
        than the grace (0 right, 1 left), or None."""
        self.unseen = [0 if c >= self.check.min_cells else n for c, n in zip(cells, self.unseen, strict=True)]
        worst = int(np.argmax(self.unseen))
        return worst if self.unseen[worst] > self.check.grace_scans else None

    def reset(self) -> None:
        self.unseen = [0, 0]
