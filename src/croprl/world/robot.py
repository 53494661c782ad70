"""A TerraSentia-class skid-steer robot as numbers: footprint, speed, yaw-rate loop, control period.

How it drives and collides is `croprl.sim.robot`; this is what a world file says of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from croprl.config_spec import check_fields, number, setting, whole
from croprl.ranges import Range, as_pair

# The numbers that differ between real robots and days: any may be a (min, max) range, drawn per
# environment at every reset and held as columns of a (N, NUM_ROBOT_PARAMS) float64 tensor.
PER_ENV = ("speed", "omega_max", "lag", "yaw_gain", "slip")
SPEED, OMEGA_MAX, LAG, YAW_GAIN, SLIP = range(len(PER_ENV))
NUM_ROBOT_PARAMS = len(PER_ENV)


MAX_SUBSTEPS = 1000  # a step's cost grows with them: more is a typo, not a finer integration


@dataclass(frozen=True)
class RobotConfig:
    length: float = setting(0.54, number(above=0.0))  # m, footprint along x
    width: float = setting(0.32, number(above=0.0))  # m, footprint along y
    body_height: float = setting(0.35, number(above=0.0))  # m, leaves below this can touch the body (leaves_collide)
    # m/s, constant forward speed (the paper's 100 m row in 177.49 s)
    speed: Range = setting(0.563, number(above=0.0, pair=True))
    # rad/s, |omega_cmd| limit; omega_cmd = clip(a, -1, 1) * omega_max
    omega_max: Range = setting(1.2, number(above=0.0, pair=True))
    lag: Range = setting(0.15, number(at_least=0.0, pair=True))  # s, time constant of the yaw-rate loop (0: none)
    # actual yaw rate / lagged command (skid-steer turns less than asked)
    yaw_gain: Range = setting(0.9, number(at_least=0.0, pair=True))
    slip: Range = setting(0.05, number(at_least=0.0, pair=True))  # s, sideways slip velocity = slip * v * omega
    control_dt: float = setting(0.1, number(above=0.0))  # s, one control step = one LiDAR revolution (10 Hz)
    substeps: int = setting(5, whole(at_least=5, at_most=MAX_SUBSTEPS))  # integration substeps per control step

    def __post_init__(self):
        check_fields(self)

    @property
    def half_diagonal(self) -> float:
        return 0.5 * math.hypot(self.length, self.width)

    def ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) of each per-environment number, in PER_ENV order."""
        return [as_pair(getattr(self, name)) for name in PER_ENV]

    def max_value(self, name: str) -> float:
        return as_pair(getattr(self, name))[1]

    def nominal(self) -> RobotConfig:
        """The one robot in the middle of every range: for what needs a single robot (a controller's
        model of it, the deployed robot's policy.json)."""
        return replace(self, **{name: 0.5 * (lo + hi) for name, (lo, hi) in zip(PER_ENV, self.ranges(), strict=True)})
