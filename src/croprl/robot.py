"""A TerraSentia-class skid-steer robot: constant forward speed, commanded yaw rate, exact collision.

Robot frame: x forward, y left, z up, origin at the footprint centre on the ground; pose (x, y, yaw).
The policy commands only the yaw rate. The platform's low-level controller tracks it as a first-order
lag; a skid-steer base then turns less than commanded (yaw_gain) and slips sideways, outward of the
turn, at slip * v * omega. A clean kinematic robot is lag 0, gain 1, slip 0.

Collision is the exact test of the footprint rectangle against every stalk circle near the robot
(and, with `leaves_collide`, against the leaves' segments). The plants are generated on demand from
the field (see `croprl.field`), as PyTorch tensors on the environment's device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from croprl import field as F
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

    Returns dicts from `field.torch_plants` / `field.torch_leaves`, shape (N, 4 rows, K)."""
    x, y = pose[:, 0], pose[:, 1]
    spacing = params[:, F.PLANT_SPACING]
    row_spacing = params[:, F.ROW_SPACING]
    extent = params[:, F.JITTER] + params[:, F.RADIUS_MAX] + (params[:, F.LEAF_REACH_MAX] if max_leaves > 0 else 0.0)
    span = reach + extent
    # K is fixed per batch: the widest window any environment needs
    count = int(torch.ceil((2 * span / spacing).max()).item()) + 2
    i_lo = torch.floor((x - span) / spacing).long()
    index = i_lo[:, None, None] + torch.arange(count, device=pose.device)
    lateral = y - params[:, F.AMPLITUDE] * torch.sin(params[:, F.FREQUENCY] * x)
    j_low = torch.floor(lateral / row_spacing - 0.5).long()
    rows = j_low[:, None] + torch.arange(-1, 3, device=pose.device)
    index = index.expand(-1, rows.shape[1], -1)
    plants = F.torch_plants(params, seeds, rows, index)
    n_rows = params[:, F.ROWS_PER_SIDE].long()[:, None]
    plants["present"] &= ((rows >= -n_rows) & (rows < n_rows))[..., None]
    leaves = F.torch_leaves(params, plants, max_leaves) if max_leaves > 0 else None
    return plants, leaves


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
