"""`croprl scan`: one LiDAR scan of a field from a pose, saved with the geometry it could have hit.

A user's debugging tool, and the contract independent checks of the simulator rely on: the .npz
holds the points, their rings, the row map, every plant and leaf any ray of the scan could hit, the
pose and the sensor height.

By default the scan is what the robot's sensor sends: every channel of the world's LiDAR, a whole
revolution (`rings="all"`), so that written as a .pcd (`write_pcd`) `croprl replay` drives on it; the
robot's ground check reads the downward rings, which the row map's band alone lacks. `rings="band"`
casts the row map's channels only. Either way the row map is computed from the band, as the policy
sees it: the band's points of a whole revolution are the band cast's own.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from croprl.config_spec import SEED, check_value, number
from croprl.deploy.atomic import atomic_write
from croprl.deploy.recordings import simulated_intensity
from croprl.sim import field as F
from croprl.sim.lidar import Lidar, ring_of_points
from croprl.world import make_world

RINGS = ("all", "band")  # every channel of the sensor (what a robot sends), or the row map's only
PCD_FIELDS = ("x", "y", "z", "intensity", "ring")  # the ROS Velodyne driver's, ring 0 the lowest beam
PCD_TYPES = (np.float32, np.float32, np.float32, np.float32, np.uint16)


def check_rings(rings: str) -> str:
    """`rings` if it is one of RINGS: checked before anything is cast or created."""
    if rings not in RINGS:
        raise ValueError(
            f"--rings {rings!r}: choose all (every channel of the world's LiDAR, a whole revolution, "
            "as a robot's sensor sends it) or band (the row map's channels only)"
        )
    return rings


def take_scan(
    world_name: str = "default",
    noise_free: bool = False,
    x: float = 0.0,
    y: float = 0.0,
    yaw: float = 0.0,
    seed: int = 0,
    rings: str = "all",
    **field_params,
) -> dict:
    """Scan the field (parameters at SPEC.md's defaults unless given) from a world-frame robot pose;
    `rings`: "all" (every channel, a whole revolution) or "band" (the row map's channels)."""
    check_rings(rings)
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
    points, ring = points[0].numpy(), lidar.ring.numpy().astype(np.uint16)
    if rings == "all":
        points, ring = _whole_revolution(lidar_cfg, params, seeds, pose, seed, points)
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
        "points": points,
        "ring": ring,
        "rings": np.unique(ring),  # the rings the scan holds
        # the rings the row map is computed from, numbered as `ring` is (the vendor's numbers)
        "row_map_rings": np.unique(ring_of_points(replace(lidar_cfg, columns=1))),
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


def _whole_revolution(band_cfg, params, seeds, pose, seed: int, band_points: np.ndarray):
    """(points (columns * channels, 3), ring) of every channel, the band's points replaced by the band
    cast's: a ray's noise is keyed by its index in the cast, so the full cast's own band points would
    differ in their noise from those the row map was computed from (as `sim2robot.parity` does)."""
    channels = len(band_cfg.elevations_deg)
    full = Lidar(replace(band_cfg, rings=tuple(range(channels))))
    points, _ = full.update(params, seeds, pose, torch.tensor([seed]), points=True)
    points = points[0].numpy().reshape(band_cfg.columns, channels, 3).copy()
    points[:, list(band_cfg.rings)] = band_points.reshape(band_cfg.columns, len(band_cfg.rings), 3)
    return points.reshape(-1, 3), full.ring.numpy().astype(np.uint16)


def write_pcd(scan: dict, path: str | Path) -> Path:
    """The scan as the ROS Velodyne driver's cloud in a .pcd: returns only, in the sensor frame, float32
    x y z and intensity, uint16 ring; what `croprl replay` and `read_scans` read. A comment line names
    the world, pose and rings (PCL and pypcd4 skip it)."""
    import pypcd4

    xyz, ring = scan["points"], scan["ring"]
    keep = np.isfinite(xyz).all(axis=1)  # the driver publishes returns only
    xyz, ring = xyz[keep], ring[keep]
    intensity = simulated_intensity(xyz)  # as `recordings.write_bag` gives it
    columns = [xyz[:, 0], xyz[:, 1], xyz[:, 2], intensity.astype(np.float32), ring]
    cloud = pypcd4.PointCloud.from_points(columns, PCD_FIELDS, PCD_TYPES)
    x, y, yaw = scan["pose"]
    held = ",".join(str(r) for r in scan["rings"])
    note = f"# croprl scan: {scan['world']} world, robot pose x={x:g} y={y:g} yaw={yaw:g}, rings {held}\n"
    path = Path(path)
    with atomic_write(path) as handle:
        handle.write(note.encode())
        cloud.save(handle)
    return path


def check_pcd_path(path: str | Path) -> Path:
    """`path` if it names a .pcd: `croprl replay` and `read_scans` know a .pcd by its suffix."""
    path = Path(path)
    if path.suffix != ".pcd":
        raise ValueError(f"--pcd {path}: must end in .pcd (croprl replay reads a .pcd file by its suffix)")
    return path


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
