"""Uneven ground as numbers: the RMS roll and pitch it gives the robot, and its undulations.

The model and the attitude it computes are `croprl.sim.terrain`.
"""

from __future__ import annotations

from dataclasses import dataclass

from croprl.config_spec import check_fields, number, refuse, setting, whole
from croprl.ranges import Range, as_pair

MAX_RMS_DEG = 15.0  # deg RMS: beyond it a slope, not a row
MAX_WAVES = 64


@dataclass(frozen=True)
class TerrainConfig:
    # deg, RMS body roll over a field (0: level ground); a (min, max): drawn per field
    roll_deg: Range = setting(0.0, number(at_least=0.0, at_most=MAX_RMS_DEG, pair=True))
    pitch_deg: Range = setting(0.0, number(at_least=0.0, at_most=MAX_RMS_DEG, pair=True))  # deg, RMS body pitch
    # m, shortest undulation the body follows (its 0.54 m footprint smooths shorter ones)
    wavelength_min: float = setting(1.5, number(above=0.0))
    wavelength_max: float = setting(8.0, number(above=0.0))  # m, longest
    waves: int = setting(4, whole(at_least=1, at_most=MAX_WAVES))  # plane waves per angle

    def __post_init__(self):
        check_fields(self)
        if self.wavelength_min > self.wavelength_max:
            longest = self.wavelength_max
            refuse(self, "wavelength_min", f"{self.wavelength_min!r} must not exceed wavelength_max {longest!r}")

    @property
    def flat(self) -> bool:
        return as_pair(self.roll_deg)[1] == 0.0 and as_pair(self.pitch_deg)[1] == 0.0
