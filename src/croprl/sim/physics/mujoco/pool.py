"""Which plants are live in MuJoCo: the few that the robot can touch within the next control period.

A 100 m field has about 2 400 stalks and 10 000 leaves; MuJoCo steps a world with a handful of them
several times faster (its collision culling scales with the geoms in the scene). Before every control
period each robot's pool of mocap geoms is moved onto the plants within `reach` of it: further than
`reach` nothing can be touched before the next refill (the robot covers 0.056 m, its corners swing
0.037 m at the largest yaw rate, in 0.1 s).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim import robot as R
from croprl.world.field import FieldConfig
from croprl.world.robot import RobotConfig


def pool_reach(robot: RobotConfig) -> float:
    """m from the robot's centre to the farthest plant surface it can touch in one control period,
    with margin: the same reach croprl's simulator culls its collision tests with."""
    return robot.half_diagonal + robot.max_value("speed") * robot.control_dt * 1.5 + 0.05


def stalk_slots(fields: list[FieldConfig], reach: float) -> int:
    """A pool size no field can overflow: plants per row within a disc of radius `reach` (plus the
    jitter and largest radius), times the rows such a disc can cross."""
    most = 0
    for c in fields:
        span = 2 * (reach + c.max_value("jitter") + c.max_value("radius_max"))
        spacing = min(c.ranges()[F.PLANT_SPACING])
        row_spacing = min(c.ranges()[F.ROW_SPACING])
        per_row = math.floor(span / spacing) + 2
        rows = min(math.ceil(span / row_spacing) + 1, 2 * c.rows_per_side)
        most = max(most, per_row * rows)
    return most


def nearest_stalks(params: torch.Tensor, seeds: torch.Tensor, poses: torch.Tensor, reach: float, slots: int):
    """Stalks whose surface lies within `reach` of each robot's centre: x, y, radius, height as NumPy
    arrays (N, slots) and a count (N,); entries past the count are unused."""
    plants, _ = R.nearby_plants(params, seeds, poses, reach, 0)
    dist = torch.hypot(plants["x"] - poses[:, 0, None, None], plants["y"] - poses[:, 1, None, None]) - plants["radius"]
    dist = torch.where(plants["present"] & (dist <= reach), dist, torch.inf).flatten(1)
    count = torch.isfinite(dist).sum(1)
    if count.numel() and int(count.max()) > slots:
        raise ValueError(f"{int(count.max())} stalks within {reach:.2f} m of a robot, more than the pool's {slots}")
    k = min(slots, dist.shape[1])
    order = torch.topk(dist, k, dim=1, largest=False).indices
    out = {name: torch.gather(plants[name].flatten(1), 1, order).numpy() for name in ("x", "y", "radius", "height")}
    return out, count.numpy()


def nearest_leaves(
    params: torch.Tensor, seeds: torch.Tensor, poses: torch.Tensor, reach: float, slots: int, body_height: float
):
    """Leaves that can touch the chassis before the next refill: plan-view segment within `reach` of
    the robot's centre and lower tip below the body's top. Leaf fields as NumPy arrays (N, slots)
    (x0, y0, x1, y1, base, droop, width) and a count (N,)."""
    max_leaves = int(params[:, F.LEAVES].max())
    _, leaves = R.nearby_plants(params, seeds, poses, reach, max_leaves)
    px, py = poses[:, 0].view(-1, 1, 1, 1), poses[:, 1].view(-1, 1, 1, 1)
    dx, dy = leaves["x1"] - leaves["x0"], leaves["y1"] - leaves["y0"]
    s = (((px - leaves["x0"]) * dx + (py - leaves["y0"]) * dy) / (dx * dx + dy * dy).clamp_min(1e-12)).clamp(0, 1)
    dist = torch.hypot(leaves["x0"] + s * dx - px, leaves["y0"] + s * dy - py)
    ok = leaves["present"] & (dist <= reach) & (leaves["base"] - leaves["droop"] <= body_height)
    dist = torch.where(ok, dist, torch.inf).flatten(1)
    count = torch.isfinite(dist).sum(1)
    if count.numel() and int(count.max()) > slots:
        raise ValueError(f"{int(count.max())} leaves within {reach:.2f} m of a robot, more than the pool's {slots}")
    k = min(slots, dist.shape[1])
    order = torch.topk(dist, k, dim=1, largest=False).indices
    names = ("x0", "y0", "x1", "y1", "base", "droop", "width")
    return {name: torch.gather(leaves[name].flatten(1), 1, order).numpy() for name in names}, count.numpy()


def as_arrays(values: dict, row: int, count: int) -> dict:
    return {name: np.ascontiguousarray(v[row, :count]) for name, v in values.items()}
