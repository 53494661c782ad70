"""A curriculum over worlds: training starts in one narrow world and widens to the full distribution.

Every per-environment number of the field, robot, LiDAR and terrain that the run's world gives as
a (min, max) range is narrowed around the start world's value and widened with the curriculum's
level in [0, 1]: at level 0 every environment drives the start world (the `default` world: the
paper's training field on our robot), at level 1 the run's full world. A policy that first learns
to drive one row well then learns the rest; dropped straight into the full distribution, 250
iterations of PPO plateaued at 24-26 of 30 m on its own validation fields (docs/training.md).

The run's config says how: {"start": a world name or file, "widen_until": the fraction of the
iterations at which the level reaches 1, and optionally "hold": ranges, as "part.name" (e.g.
"field.row_spacing"), drawn over their whole width from the first iteration}. The level rises
linearly with completed iterations.

Why hold a range: an MLP on row maps learns the cells where its rows lie. A policy trained on 0.90 m
rows alone collided within 1 m in 0.70 m rows, and one whose spacing widened from 0.70 m late in its
run drove 0.90 m rows 0/15 (docs/training.md). A range the policy must read, not just endure, is
better seen whole from the start, while the task is still easy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

from croprl.config_spec import SPEC_KEY
from croprl.ranges import as_pair
from croprl.world import WorldConfig

# the parts of a world whose ranges the curriculum widens (the row map, reward and episodes are fixed)
PARTS = ("field", "robot", "lidar", "terrain")


def level_at(curriculum: dict | None, done: int, total: int) -> float:
    """The curriculum's level after `done` of `total` iterations (1.0: none, or fully widened)."""
    if not curriculum:
        return 1.0
    until = float(curriculum["widen_until"]) * total
    return 1.0 if until <= 0 else min(1.0, done / until)


def blend(start: WorldConfig, full: WorldConfig, level: float, hold: tuple[str, ...] = ()) -> WorldConfig:
    """`full` with each of its ranges narrowed around `start`'s value: level 0 is start's value
    (clipped into the range), level 1 the whole range. Fixed numbers are full's, and so are the
    ranges named in `hold` ("part.name")."""
    parts = {}
    for part in PARTS:
        target, origin = getattr(full, part), getattr(start, part)
        changes = {}
        for f in dataclasses.fields(target):
            value = getattr(target, f.name)
            if not _is_range(f) or not isinstance(value, tuple | list) or len(value) != 2 or as_pair(value) is None:
                continue
            if f"{part}.{f.name}" in hold:
                continue
            lo, hi = as_pair(value)
            centre_pair = as_pair(getattr(origin, f.name))
            centre = min(max(0.5 * sum(centre_pair), lo), hi) if centre_pair else 0.5 * (lo + hi)
            new_lo, new_hi = centre + level * (lo - centre), centre + level * (hi - centre)
            if isinstance(value[0], int) and isinstance(value[1], int):  # a whole-number range (leaves)
                new_lo, new_hi = round(new_lo), round(new_hi)
            changes[f.name] = (new_lo, new_hi)
        parts[part] = replace(target, **changes)
    return replace(full, **parts)


def _is_range(f: dataclasses.Field) -> bool:
    """Whether the field may be a (min, max) range (its spec says so): a pair that is one value, a
    sensor's band or sector, is no range to widen."""
    spec = f.metadata.get(SPEC_KEY)
    return spec is None or getattr(spec, "pair", False)


def check_hold(hold, world: WorldConfig) -> None:
    """A curriculum's `hold` names ranges of `world`'s widened parts; anything else is an error here,
    not a range silently widened after all."""
    if not isinstance(hold, list | tuple) or not all(isinstance(name, str) for name in hold):
        raise ValueError(f"config: curriculum.hold must be a list of names like field.row_spacing, got {hold!r}")
    for name in hold:
        part, _, key = name.partition(".")
        if part not in PARTS or key not in {f.name for f in dataclasses.fields(getattr(world, part))}:
            raise ValueError(f"config: curriculum.hold names {name!r}, not a number of the world's {', '.join(PARTS)}")
