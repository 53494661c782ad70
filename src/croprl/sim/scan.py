"""`croprl scan`: one LiDAR scan of a field from a pose, saved with the geometry it could have hit.

A user's debugging tool, and the contract independent checks of the simulator rely on: the .npz
holds the points, their rings, the row map, every plant and leaf any ray of the scan could hit, the
pose and the sensor height.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from croprl.config_spec import SEED, check_value, number
from croprl.deploy.atomic import atomic_write
from croprl.sim import field as F
from croprl.sim.lidar import Lidar
from croprl.world import make_world


def take_scan(
    world_name: str = "default",
    noise_free: bool = False,
    x: float = 0.0,
    y: float = 0.0,
    yaw: float = 0.0,
    seed: int = 0,
    **field_params,
) -> dict:
    """Scan the field (parameters at SPEC.md's defaults unless given) from a world-frame robot pose."""
    check_value("scan: seed", seed, SEED)
    world = make_world(world_name, seed=seed, **field_params)
    lidar_cfg = world.lidar.nominal()  # one scan: one sensor
    # a pose beyond the sensor's reach of every plant sees nothing, and far enough out its float
    # coordinates cannot place a plant: both are a typo, refused with the bounds
    reach, length = lidar_cfg.max_range, world.field.max_value("row_length")
    side = world.field.rows_per_side * world.field.max_value("row_spacing") + world.field.max_value("amplitude")
    where = f"(the rows run over x 0..{length:g} m and |y| <= {side:g} m, the LiDAR reaches {reach:g} m)"
    check_value(f"scan pose x {where}", x, number(at_least=-reach, at_most=length + reach))
    check_value(f"scan pose y {where}", y, number(at_least=-side - reach, at_most=side + reach))
    check_value("scan pose yaw", yaw, number())
    if noise_free:
        lidar_cfg = replace(lidar_cfg, range_noise_std=0.0, dropout_prob=0.0)
    params = F.sample_params([world.field], torch.arange(1), torch.Generator().manual_seed(seed))
    seeds = torch.tensor([seed], dtype=torch.int64)
    lidar = Lidar(lidar_cfg)
    pose = torch.tensor([[x, y, yaw]], dtype=torch.float64)
    points, maps = lidar.update(params, seeds, pose, torch.tensor([seed]), row_map=world.row_map, points=True)
    # every plant and leaf within range of the sensor
    reach = lidar_cfg.max_range + F.max_plant_extent([world.field])
    sx = x + math.cos(yaw) * lidar_cfg.mount_x - math.sin(yaw) * lidar_cfg.mount_y
    sy = y + math.sin(yaw) * lidar_cfg.mount_x + math.cos(yaw) * lidar_cfg.mount_y
    geometry = F.plants_in_box(params, seeds, sx - reach, sx + reach)
    near = torch.hypot(geometry["x"] - sx, geometry["y"] - sy) <= lidar_cfg.max_range + geometry["radius"]
    plants = torch.stack([geometry[k] for k in ("x", "y", "radius", "height")], 1)[near]
    corners = geometry["leaf_corners"]
    if len(corners):
        d = torch.hypot(corners[..., 0] - sx, corners[..., 1] - sy).min(dim=1).values
        corners = corners[d <= lidar_cfg.max_range]
    return {
        "points": points[0].numpy(),
        "ring": lidar.ring.numpy().astype(np.uint16),
        "row_map": maps[0].numpy(),
        "plants": plants.numpy(),
        "leaves": corners.numpy().reshape(-1, 4, 3),
        "pose": np.array([x, y, yaw]),
        "sensor_height": np.array(lidar_cfg.mount_height),
        "world": np.array(world.name),
        "row_map_config": np.array(
            [
                world.row_map.x_min,
                world.row_map.y_min,
                world.row_map.x_length,
                world.row_map.y_length,
                world.row_map.voxel_size,
            ]
        ),
    }


def draw_scan(scan: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y, yaw = scan["pose"]
    c, s = math.cos(yaw), math.sin(yaw)
    fig, (top, right) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.4, 1]})
    # top view, sensor frame
    plants = scan["plants"]
    px = c * (plants[:, 0] - x) + s * (plants[:, 1] - y)
    py = -s * (plants[:, 0] - x) + c * (plants[:, 1] - y)
    keep = (np.abs(px) < 6) & (np.abs(py) < 4)
    top.scatter(px[keep], py[keep], s=12, c="tab:green", label="stalks", zorder=1)
    for leaf in scan["leaves"]:
        lx = c * (leaf[[0, 3], 0] - x) + s * (leaf[[0, 3], 1] - y)
        ly = -s * (leaf[[0, 3], 0] - x) + c * (leaf[[0, 3], 1] - y)
        if np.abs(lx).max() < 6 and np.abs(ly).max() < 4:
            top.plot(lx, ly, color="yellowgreen", lw=0.8, zorder=1)
    pts = scan["points"]
    hit = np.isfinite(pts[:, 0]) & (np.abs(pts[:, 0]) < 6) & (np.abs(pts[:, 1]) < 4)
    sc = top.scatter(pts[hit, 0], pts[hit, 1], s=1.5, c=scan["ring"][hit], cmap="plasma", zorder=2)
    fig.colorbar(sc, ax=top, label="ring")
    rm = scan["row_map_config"]
    top.add_patch(plt.Rectangle((rm[0], rm[1]), rm[2], rm[3], fill=False, ls="--", color="k", label="row-map region"))
    top.set(
        xlim=(-6, 6),
        ylim=(-4, 4),
        aspect="equal",
        xlabel="x forward (m)",
        ylabel="y left (m)",
        title=f"scan at x={x:.2f} y={y:.2f} yaw={yaw:.2f} rad ({scan['world']} world)",
    )
    top.legend(loc="upper left", fontsize=7)
    # the row map in the same orientation as the top view: x forward to the right, y left up
    rm = scan["row_map_config"]
    extent = (rm[0], rm[0] + rm[2], rm[1], rm[1] + rm[3])
    image = right.imshow(scan["row_map"].T, origin="lower", cmap="viridis", vmin=0, vmax=1, extent=extent)
    fig.colorbar(image, ax=right, label="occupancy o[i, j]")
    right.set(title="row map (i: x forward, j: y left)", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_write(path) as handle:
            fig.savefig(handle, format=path.suffix[1:].lower(), dpi=110)
    finally:
        plt.close(fig)


def check_image_path(path: str | Path, what: str = "--png") -> Path:
    """`path` if matplotlib can write an image in the format its suffix names (before the scan is cast)."""
    from matplotlib.figure import Figure

    path = Path(path)
    formats = Figure().canvas.get_supported_filetypes()
    if path.suffix[1:].lower() not in formats:
        raise ValueError(f"{what} {path}: no image format for {path.suffix or 'no suffix'!r}; "
                         f"use one of {', '.join('.' + f for f in sorted(formats))}")
    return path
