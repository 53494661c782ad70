"""The dense PyTorch caster (the CUDA path, and the reference the Numba kernel is tested against).

The same polar z-buffer as `kernels`, batched: every (column, channel, primitive) of a chunk of
environments is intersected at once and each (column, channel) keeps its nearest hit. It gives the
kernel's scans exactly: the same plants (croprl.sim.field), the same noise (`noise`), the same row map
(croprl.rowmap), the same tilted rays (`_beams` computes them in the kernel's order).

A scan's rays are "beams" (ux, uy, slope, h): each ray's horizontal direction, the height it gains
per metre of horizontal distance and the horizontal part of its unit direction, as tensors that
broadcast to (n, columns, channels). A level sensor's are its columns' (cos_az, sin_az) and its
channels' (tan_el, cos_el), shared by the chunk; a tilted one's are per environment and ray. Level
and tilted environments are cast in chunks of their own, so a level batch costs what it did.
"""

from __future__ import annotations

import torch

from croprl.rowmap import RowMapConfig, row_map
from croprl.sim import field as F
from croprl.sim.hashing import torch_combine, torch_uniform
from croprl.sim.lidar.noise import DROPOUT_STREAM, NORMAL_TABLE, dropped, truncated_normal
from croprl.sim.lidar.pattern import RayPattern
from croprl.world.lidar import DROPOUT_PROB, MOUNT_HEIGHT, RANGE_NOISE_STD, LidarConfig

CHUNK_BUDGET = {"cuda": 4e8, "cpu": 3e7}  # elements of the dense (columns x channels x primitives) tensors
# a tilted chunk holds every intermediate per channel, where a level one shares the 2-D intersection
# of a column's channels: its peak memory per environment measured 2.1x (full scan) to 2.2x (row map)
TILTED_COST = 2.5


def scan(
    cfg: LidarConfig,
    rays: RayPattern,
    params,
    seeds,
    poses,
    noise_keys,
    box,
    row_map_cfg: RowMapConfig | None,
    sensors,
    tilts=None,
):
    """Points (N, P, 3) float32 of sensor poses (N, 3), casting geometry in `box` only; and their row
    maps (N, X, Y) when row_map_cfg is given. `sensors` (N, NUM_SENSOR_PARAMS) float64: each
    environment's mount height, range noise and dropout; `tilts` (N, 3, 3) float64 or None: each
    sensor's tilt (an identity is a level sensor)."""
    n, dev = params.shape[0], params.device
    # the dense path holds columns x channels x primitives per environment: size chunks by memory
    span = max(box[1] - box[0], box[3] - box[2]) + 2.0
    per_env = cfg.columns * len(cfg.rings) * 6 * 5 * span / 0.25 * float(params[:, F.ROWS_PER_SIDE].max())
    budget = CHUNK_BUDGET["cuda" if dev.type == "cuda" else "cpu"]
    tilted = torch.zeros(n, dtype=torch.bool, device=dev)
    if tilts is not None:
        tilted = ~(tilts == torch.eye(3, dtype=tilts.dtype, device=dev)).all(dim=2).all(dim=1)
    points = torch.empty((n, cfg.num_points, 3), dtype=torch.float32, device=dev)
    for group, is_tilted in ((~tilted, False), (tilted, True)):
        ids = group.nonzero().squeeze(1)
        if ids.numel() == 0:
            continue
        for part in ids.split(max(1, int(budget // (per_env * (TILTED_COST if is_tilted else 1.0))))):
            tilt = tilts[part] if is_tilted else None
            points[part] = _cast_chunk(
                cfg, rays, params[part], seeds[part], poses[part], noise_keys[part], box, sensors[part], tilt
            )
    maps = row_map(points, row_map_cfg, params[:, F.ROW_SPACING]) if row_map_cfg is not None else None
    return points, maps


def _cast_chunk(cfg: LidarConfig, rays: RayPattern, params, seeds, poses, noise_keys, box, sensors, tilts):
    dev = params.device
    mount_z = sensors[:, MOUNT_HEIGHT]
    tan_el, cos_el, sin_el, cos_az, sin_az, hidden = (torch.as_tensor(a, device=dev) for a in rays)
    beams = _beams(tan_el, cos_el, sin_el, cos_az, sin_az, tilts)
    sx, sy, yaw = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
    sensor = (sx, sy, torch.cos(yaw), torch.sin(yaw))
    plants, present, px, py = _plants_near(params, seeds, sensor, box)
    depth = _stalk_depth(plants, present, px, py, mount_z, beams)
    leaves_max = int(params[:, F.LEAVES].max().item())
    if leaves_max > 0:
        leaf = _leaf_depth(params, plants, present, sensor, leaves_max, mount_z, beams)
        depth = torch.minimum(depth, leaf)
    slope = beams[2]
    ground = torch.where(slope < 0, mount_z.view(-1, 1, 1) / -slope, torch.inf)  # the plane z = 0
    depth = torch.minimum(depth, ground)
    if hidden.numel():  # the columns the mount hides return nothing (none for the full circle)
        depth[:, hidden] = torch.inf
    return _returns(cfg, depth, noise_keys, box, beams, cos_el, sin_el, cos_az, sin_az, sensors)


def _beams(tan_el, cos_el, sin_el, cos_az, sin_az, tilts):
    """(ux, uy, slope, h), each broadcasting to (n, columns, channels): a level sensor's (tilts None)
    or, for tilts (n, 3, 3), each ray's d = tilt @ d0 as `kernels.tilted_ray` computes it."""
    if tilts is None:
        return cos_az.view(1, -1, 1), sin_az.view(1, -1, 1), tan_el.view(1, 1, -1), cos_el.view(1, 1, -1)
    x0, y0, z0 = cos_el * cos_az[:, None], cos_el * sin_az[:, None], sin_el  # the kernel's d0
    r = tilts.view(-1, 9, 1, 1).unbind(1)
    dx = r[0] * x0 + r[1] * y0 + r[2] * z0
    dy = r[3] * x0 + r[4] * y0 + r[5] * z0
    dz = r[6] * x0 + r[7] * y0 + r[8] * z0
    h = torch.sqrt(dx * dx + dy * dy)
    return dx / h, dy / h, dz / h, h


def _plants_near(params, seeds, sensor, box):
    """Every plant whose reach can overlap the box's world bounds, on a (env, row, index) grid as
    wide as the widest environment needs: (plants, present, px, py), p* in the level frame."""
    sx, sy, c, s = sensor
    n, dev = params.shape[0], params.device
    corners_x = torch.tensor([box[0], box[0], box[1], box[1]], dtype=torch.float64, device=dev)
    corners_y = torch.tensor([box[2], box[3], box[2], box[3]], dtype=torch.float64, device=dev)
    wx = sx + c * corners_x - s * corners_y
    reach = params[:, F.RADIUS_MAX] + torch.where(params[:, F.LEAVES] > 0, params[:, F.LEAF_REACH_MAX], 0.0)
    extent = params[:, F.JITTER] + reach
    spacing = params[:, F.PLANT_SPACING]
    i_lo = torch.floor((wx.min(1).values - extent) / spacing).clamp_min(0).long()
    count = int(((wx.max(1).values - wx.min(1).values + 2 * extent) / spacing).max().item()) + 3
    index = i_lo[:, None, None] + torch.arange(count, device=dev)
    n_rows = int(params[:, F.ROWS_PER_SIDE].max().item())
    rows = torch.arange(-n_rows, n_rows, device=dev).expand(n, -1)
    index = index.expand(n, 2 * n_rows, count)
    plants = F.torch_plants(params, seeds, rows, index)
    present = plants["present"] & (rows.abs() + (rows >= 0) <= params[:, F.ROWS_PER_SIDE, None].long())[..., None]
    px = c[..., None] * (plants["x"] - sx[..., None]) + s[..., None] * (plants["y"] - sy[..., None])
    py = -s[..., None] * (plants["x"] - sx[..., None]) + c[..., None] * (plants["y"] - sy[..., None])
    return plants, present, px, py


def _stalk_depth(plants, present, px, py, mount_z, beams):
    """Nearest stalk hit (n, columns, channels): the cylinder's side, or its cap from above."""
    n = px.shape[0]
    ux, uy, slope = (b.unsqueeze(-1) for b in beams[:3])  # (.., columns, channels, 1) against primitives
    px_f, py_f = px.reshape(n, 1, 1, -1), py.reshape(n, 1, 1, -1)
    radius = plants["radius"].reshape(n, 1, 1, -1)
    top = (plants["height"] - mount_z[:, None, None]).reshape(n, 1, 1, -1)
    ok = present.reshape(n, 1, 1, -1)
    b = px_f * ux + py_f * uy
    d2 = px_f * px_f + py_f * py_f
    disc = (radius * radius - d2) + b * b
    ok = ok & (disc >= 0) & (b > 0) & (d2 > radius * radius)
    root = torch.sqrt(disc.clamp_min(0))
    t_in = b - root
    z = t_in * slope
    t_cap = top / slope
    side = z <= top
    cap = (~side) & (slope < 0) & (t_cap <= b + root)
    t_stalk = torch.where(side, t_in, torch.where(cap, t_cap, torch.inf))
    t_stalk = torch.where(ok, t_stalk, torch.inf)
    return t_stalk.min(dim=-1).values


def _leaf_depth(params, plants, present, sensor, leaves_max, mount_z, beams):
    """Nearest leaf hit (n, columns, channels): the vertical quad between the drooping lower edge
    and `width` above it."""
    sx, sy, c, s = sensor
    n = params.shape[0]
    lv = F.torch_leaves(params, plants, leaves_max)
    lv_ok = lv["present"] & present[..., None]

    def to_sensor(xw, yw):
        dx, dy = xw - sx[..., None, None], yw - sy[..., None, None]
        return c[..., None, None] * dx + s[..., None, None] * dy, -s[..., None, None] * dx + c[..., None, None] * dy

    ax, ay = to_sensor(lv["x0"], lv["y0"])
    bx, by = to_sensor(lv["x1"], lv["y1"])
    ax, ay, bx, by = (v.reshape(n, 1, 1, -1) for v in (ax, ay, bx, by))
    z = mount_z.view((n,) + (1,) * (lv["base"].dim() - 1))
    z_a = (lv["base"] - z).reshape(n, 1, 1, -1)
    z_b = (lv["base"] - lv["droop"] - z).reshape(n, 1, 1, -1)
    width = lv["width"].reshape(n, 1, 1, -1)
    dx, dy = bx - ax, by - ay
    ux, uy, slope = (b.unsqueeze(-1) for b in beams[:3])
    denom = ux * dy - uy * dx
    inv = 1.0 / torch.where(denom == 0, 1.0, denom)
    t = (ax * dy - ay * dx) * inv
    sp = (ax * uy - ay * ux) * inv
    hit = (denom != 0) & (t > 0) & (sp >= 0) & (sp <= 1) & lv_ok.reshape(n, 1, 1, -1)
    z_low = z_a + sp * (z_b - z_a)
    zz = t * slope
    hit = hit & (zz >= z_low) & (zz <= z_low + width)
    return torch.where(hit, t, torch.inf).min(dim=-1).values


def _returns(cfg: LidarConfig, depth, noise_keys, box, beams, cos_el, sin_el, cos_az, sin_az, sensors):
    """Sensor-frame float32 points (n, P, 3) of the nearest hits `depth`, with range noise, dropout
    and the minimum range; NaN where there is no return (or the hit lies outside the cast box)."""
    n, dev = depth.shape[0], depth.device
    ux, uy, _, horizontal = beams
    box_t = torch.as_tensor(box, dtype=torch.float64, device=dev)
    hx = depth * ux
    hy = depth * uy
    hit = (depth <= cfg.max_range * horizontal) & (hx >= box_t[0]) & (hx <= box_t[1]) & (hy >= box_t[2])
    hit = hit & (hy <= box_t[3])
    ray = torch.arange(cfg.num_points, device=dev).view(1, cfg.columns, -1)
    key = torch_combine(noise_keys.view(n, 1, 1), ray)
    noise_std = sensors[:, RANGE_NOISE_STD].view(n, 1, 1)
    rng = depth / horizontal + noise_std * truncated_normal(key, torch.as_tensor(NORMAL_TABLE, device=dev))
    kept = ~dropped(torch_uniform(key, DROPOUT_STREAM), sensors[:, DROPOUT_PROB].view(n, 1, 1))
    hit = hit & kept & (rng >= cfg.min_range) & (rng > 0)
    # the point along the ray's sensor-frame direction, tilted or not
    pts = torch.stack(
        (rng * cos_el * cos_az[None, :, None], rng * cos_el * sin_az[None, :, None], rng * sin_el.expand_as(rng)),
        dim=-1,
    ).to(torch.float32)
    pts = torch.where(hit[..., None], pts, torch.nan)
    return pts.reshape(n, cfg.num_points, 3)
