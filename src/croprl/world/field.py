"""A plantation as numbers: rows, plants and leaves, and the bounds of each (NumPy-free).

The field itself (plants generated from these numbers and a seed, the centre line, the batched
tensors) is `croprl.sim.field`; this is what a world file says of it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from croprl.config_spec import SEED, Spec, check_fields, number, refuse, setting, whole

Range = float | tuple[float, float]

# Bounds beyond which a value is a slip of units or a typo, not a plantation, and which would cost
# the caster without limit: every plant within the LiDAR's range is generated for each scan (1 cm
# plant spacing over 200 m of 2 x 50 rows is 2 million stalks), leaves and rows multiply it
MIN_PLANT_SPACING = 0.01  # m
MAX_ROWS_PER_SIDE = 50
MAX_LEAVES_PER_PLANT = 32
MAX_ROW_LENGTH = 10_000.0  # m (SPEC.md: rows of 100 m and of 1 km alike)


def _length(at_most: float, positive: bool = False) -> Spec:
    """A length in m, at most `at_most`, that may be drawn per environment."""
    low = {"above": 0.0} if positive else {"at_least": 0.0}
    return number(**low, at_most=at_most, pair=True)


@dataclass
class FieldConfig:
    """A plantation. Any numeric field may be a (min, max) pair: each environment then draws its own
    value uniformly at every reset, so one batch can hold straight and curved fields at once."""

    # m, A of c(x) = A sin(f x); 0 is the straight field
    amplitude: Range = setting(0.20, number(at_least=0.0, pair=True))
    frequency: Range = setting(1.8, number(at_least=0.0, pair=True))  # rad/m, f of c(x)
    row_spacing: Range = setting(0.70, number(above=0.0, pair=True))  # m
    plant_spacing: Range = setting(0.25, number(at_least=MIN_PLANT_SPACING, pair=True))  # m
    jitter: Range = setting(0.02, _length(1.0))  # m, plants jittered by U(-jitter, jitter) in x and y
    gap_prob: Range = setting(0.0, number(at_least=0.0, at_most=1.0, pair=True))  # probability a plant is missing
    radius_min: float = setting(0.010, _length(0.5, positive=True))  # m, stalk radius ~ U(radius_min, radius_max)
    radius_max: float = setting(0.020, _length(0.5, positive=True))  # m
    height_min: Range = setting(1.0, _length(10.0, positive=True))  # m, stalk height ~ U(height_min, height_max)
    height_max: Range = setting(2.0, _length(10.0, positive=True))  # m
    # 0 gives bare stalks; a (min, max) pair: a growth stage per field
    leaves_per_plant: int | tuple[int, int] = setting(4, whole(at_least=0, at_most=MAX_LEAVES_PER_PLANT, pair=True))
    leaf_height_min: Range = setting(0.15, _length(10.0))  # m
    leaf_height_max: Range = setting(1.2, _length(10.0))  # m
    leaf_reach_min: Range = setting(0.10, _length(2.0))  # m
    leaf_reach_max: Range = setting(0.35, _length(2.0))  # m
    leaf_droop_max: Range = setting(0.15, _length(2.0))  # m
    leaf_width_min: Range = setting(0.02, _length(1.0))  # m
    leaf_width_max: Range = setting(0.05, _length(1.0))  # m
    rows_per_side: int = setting(3, whole(at_least=1, at_most=MAX_ROWS_PER_SIDE))  # n: rows -n .. n-1
    # m, plants stand for 0 <= x <= row_length
    row_length: Range = setting(100.0, _length(MAX_ROW_LENGTH, positive=True))
    # fixed field seed; None draws a new one per environment and reset
    seed: int | None = setting(None, replace(SEED, optional=True))
    # 1/m, a bound on the centre line's peak curvature A f^2: a drawn (f, A) beyond it gets the
    # largest A within it. Bounds the distribution by what a robot can turn, not f and A apart
    max_curvature: float | None = setting(None, number(above=0.0, optional=True))

    def __post_init__(self):
        check_fields(self)
        for lo, hi in (
            ("radius_min", "radius_max"),
            ("height_min", "height_max"),
            ("leaf_height_min", "leaf_height_max"),
            ("leaf_reach_min", "leaf_reach_max"),
            ("leaf_width_min", "leaf_width_max"),
        ):
            # each may be a range (a growth stage per field): every draw of the one must stay below the other's
            if _range_of(getattr(self, lo))[1] > _range_of(getattr(self, hi))[0]:
                refuse(self, lo, f"{getattr(self, lo)} must not exceed {hi} {getattr(self, hi)}")

    def ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) per parameter column, in column order."""
        order = [
            self.amplitude,
            self.frequency,
            self.row_spacing,
            self.plant_spacing,
            self.jitter,
            self.gap_prob,
            self.radius_min,
            self.radius_max,
            self.height_min,
            self.height_max,
            self.leaves_per_plant,
            self.leaf_height_min,
            self.leaf_height_max,
            self.leaf_reach_min,
            self.leaf_reach_max,
            self.leaf_droop_max,
            self.leaf_width_min,
            self.leaf_width_max,
            float(self.rows_per_side),
            self.row_length,
        ]
        return [(float(v[0]), float(v[1])) if isinstance(v, tuple | list) else (float(v), float(v)) for v in order]

    def max_value(self, name: str) -> float:
        v = getattr(self, name)
        return float(max(v)) if isinstance(v, tuple | list) else float(v)


def _range_of(value) -> tuple[float, float]:
    return (float(value[0]), float(value[1])) if isinstance(value, tuple | list) else (float(value), float(value))
