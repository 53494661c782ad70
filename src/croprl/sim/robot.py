"""A TerraSentia-class skid-steer robot: constant forward speed, commanded yaw rate, exact collision.

Robot frame: x forward, y left, z up, origin at the footprint centre on the ground; pose (x, y, yaw).
The policy commands only the yaw rate. The platform's low-level controller tracks it as a first-order
lag; a skid-steer base then turns less than commanded (yaw_gain) and slips sideways, outward of the
turn, at slip * v * omega. A clean kinematic robot is lag 0, gain 1, slip 0.

Collision is the exact test of the footprint rectangle against every stalk circle near the robot
(and, with `leaves_collide`, against the leaves' segments). The plants are generated on demand from
the field (see `croprl.sim.field`), as PyTorch tensors on the environment's device.
"""

from __future__ import annotations

import torch

from croprl.sim import field as F
from croprl.world.robot import LAG, NUM_ROBOT_PARAMS, SLIP, SPEED, YAW_GAIN, RobotConfig


def sample_robots(cfg: RobotConfig, n: int, generator: torch.Generator) -> torch.Tensor:
    """(n, NUM_ROBOT_PARAMS) float64 per-environment robot numbers, uniform in each range (a fixed
    number is exactly itself)."""
    table = torch.tensor(cfg.ranges(), dtype=torch.float64)
    u = torch.rand(n, NUM_ROBOT_PARAMS, generator=generator, dtype=torch.float64)
    return table[:, 0] + u * (table[:, 1] - table[:, 0])


def robot_params(cfg: RobotConfig, n: int = 1) -> torch.Tensor:
    """(n, NUM_ROBOT_PARAMS) of the config's nominal robot."""
    nominal = [lo + 0.5 * (hi - lo) if lo != hi else lo for lo, hi in cfg.ranges()]
    return torch.tensor([nominal] * n, dtype=torch.float64)


def integrate(pose: torch.Tensor, omega_lagged: torch.Tensor, omega_cmd: torch.Tensor, robot, dt: float):
    """One substep of length dt: returns (new pose (N, 3), new lagged yaw rate (N,)).

    `robot` is a RobotConfig (its nominal robot for every environment) or an (N, NUM_ROBOT_PARAMS)
    tensor of per-environment numbers. The lag is integrated exactly (exponential), the pose with the
    midpoint heading."""
    if isinstance(robot, RobotConfig):
        robot = robot_params(robot).to(pose.device)
    speed, lag, gain, slip = robot[:, SPEED], robot[:, LAG], robot[:, YAW_GAIN], robot[:, SLIP]
    decay = torch.where(lag > 0, torch.exp(-dt / lag.clamp_min(1e-300)), 0.0)
    omega_lagged = omega_cmd + (omega_lagged - omega_cmd) * decay
    omega = gain * omega_lagged
    lateral = -slip * speed * omega
    x, y, yaw = pose.unbind(-1)
    heading = yaw + 0.5 * omega * dt
    c, s = torch.cos(heading), torch.sin(heading)
    new_pose = torch.stack(
        (x + (speed * c - lateral * s) * dt, y + (speed * s + lateral * c) * dt, yaw + omega * dt), dim=-1
    )
    return new_pose, omega_lagged


def nearby_plants(params: torch.Tensor, seeds: torch.Tensor, pose: torch.Tensor, reach: float, max_leaves: int):
    """Plants (and, if max_leaves > 0, leaves) whose geometry may come within `reach` m of each robot.

    Returns dicts from `field.torch_plants` / `field.torch_leaves`, shape (N, R rows, K): of the 4 rows
    around each robot, the R (the most any robot of the batch needs) that can come that near."""
    x, y = pose[:, 0], pose[:, 1]
    spacing = params[:, F.PLANT_SPACING]
    row_spacing = params[:, F.ROW_SPACING]
    extent = params[:, F.JITTER] + params[:, F.RADIUS_MAX] + (params[:, F.LEAF_REACH_MAX] if max_leaves > 0 else 0.0)
    span = reach + extent
    # K is fixed per batch: the widest window any environment needs
    count = int(torch.ceil((2 * span / spacing).max()).item()) + 2
    i_lo = torch.floor((x - span) / spacing).long()
    index = i_lo[:, None, None] + torch.arange(count, device=pose.device)
    lateral = F.lateral_offset(params, x, y)
    j_low = torch.floor(lateral / row_spacing - 0.5).long()
    rows, near = _rows_in_reach(j_low[:, None] + torch.arange(-1, 3, device=pose.device), lateral, params, span)
    index = index.expand(-1, rows.shape[1], -1)
    plants = F.torch_plants(params, seeds, rows, index)
    n_rows = params[:, F.ROWS_PER_SIDE].long()[:, None]
    plants["present"] &= (near & (rows >= -n_rows) & (rows < n_rows))[..., None]
    leaves = F.torch_leaves(params, plants, max_leaves) if max_leaves > 0 else None
    return plants, leaves


def _rows_in_reach(rows: torch.Tensor, lateral: torch.Tensor, params: torch.Tensor, span: torch.Tensor):
    """(rows (N, R), near (N, R) bool): of `rows` (N, 4), those whose plants can come within `span`
    (N,) m of a robot `lateral` (N,) m off its centre line, first; R the most any robot has. A plant
    of row j stands (j + 0.5) row_spacing + c(x_p) + jitter from the line, and within span along the
    row c(x_p) moves at most |A| f span from c(x): a row farther than span (1 + |A| f) from the robot
    (plus a float margin) has none within reach, and leaving it out changes no contact. In a corridor
    that leaves the 2 rows beside the robot of the 4, halving the plants each contact test reads."""
    bend = params[:, F.AMPLITUDE].abs() * params[:, F.FREQUENCY].abs()
    offset = ((rows + 0.5) * params[:, F.ROW_SPACING, None] - lateral[:, None]).abs()
    near = offset <= (span * (1.0 + bend) + 1e-6)[:, None]
    keep = max(int(near.sum(dim=1).max()), 1)
    if keep == rows.shape[1]:
        return rows, near
    # the near rows are consecutive (the offset falls, then rises, along j): `keep` of them from the
    # first, moved back to stay among the 4 (the window then still holds them all)
    first = near.to(torch.uint8).argmax(dim=1).clamp(max=rows.shape[1] - keep)
    window = first[:, None] + torch.arange(keep, device=rows.device)
    return rows.gather(1, window), near.gather(1, window)


def _to_robot_frame(pose: torch.Tensor, x: torch.Tensor, y: torch.Tensor):
    shape = (-1,) + (1,) * (x.dim() - 1)
    dx, dy = x - pose[:, 0].view(shape), y - pose[:, 1].view(shape)
    c, s = torch.cos(pose[:, 2]).view(shape), torch.sin(pose[:, 2]).view(shape)
    return c * dx + s * dy, -s * dx + c * dy


def footprint_hits_stalks(pose: torch.Tensor, plants: dict, cfg: RobotConfig) -> torch.Tensor:
    """(N,) bool: the footprint rectangle touches a stalk circle (closest-point test, exact)."""
    qx, qy = _to_robot_frame(pose, plants["x"], plants["y"])
    hx, hy = 0.5 * cfg.length, 0.5 * cfg.width
    ex = qx - qx.clamp(-hx, hx)
    ey = qy - qy.clamp(-hy, hy)
    touching = (ex * ex + ey * ey <= plants["radius"] ** 2) & plants["present"]
    return touching.flatten(1).any(dim=1)


def footprint_hits_leaves(pose: torch.Tensor, leaves: dict, cfg: RobotConfig) -> torch.Tensor:
    """(N,) bool: a leaf low enough to reach the body crosses the footprint rectangle.

    Separating-axis test of each leaf's 2-D segment against the rectangle (exact in plan view); a
    leaf counts when its height span meets [0, body_height]."""
    ax, ay = _to_robot_frame(pose, leaves["x0"], leaves["y0"])
    bx, by = _to_robot_frame(pose, leaves["x1"], leaves["y1"])
    hx, hy = 0.5 * cfg.length, 0.5 * cfg.width
    overlap_x = (torch.minimum(ax, bx) <= hx) & (torch.maximum(ax, bx) >= -hx)
    overlap_y = (torch.minimum(ay, by) <= hy) & (torch.maximum(ay, by) >= -hy)
    # the segment's normal axis: the rectangle's projection must straddle the segment's line
    nx, ny = -(by - ay), bx - ax
    offset = nx * ax + ny * ay
    extent = hx * nx.abs() + hy * ny.abs()
    straddles = offset.abs() <= extent
    low = leaves["base"] - leaves["droop"]
    reaches_body = low <= cfg.body_height
    hit = overlap_x & overlap_y & straddles & reaches_body & leaves["present"]
    return hit.flatten(1).any(dim=1)


def touching(pose: torch.Tensor, plants: dict, leaves: dict | None, cfg: RobotConfig) -> torch.Tensor:
    """(N,) bool: the footprint at `pose` overlaps a stalk of `plants` (or a leaf, where `leaves` are
    given: `nearby_plants` gives them only with `leaves_collide`). The one contact test of the
    kinematic physics and of the env's start draws."""
    hit = footprint_hits_stalks(pose, plants, cfg)
    if leaves is not None:
        hit |= footprint_hits_leaves(pose, leaves, cfg)
    return hit
