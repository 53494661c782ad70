"""What the robot's per-scan checks see on simulated scans: the numbers their thresholds come from.

    PYTHONPATH=src .venv/bin/python scripts/measure_robot_checks.py [--envs 128] [--seeds 2]

Full 16-ring VLP-16 revolutions are cast (croprl.sim.lidar, all rings, as croprl.sim2robot.parity records
them) at the simulator's start poses, training (anywhere along the row) and evaluation (the row's
start), in both built-in worlds, on the field the worlds train on and on sparse, gappy fields
(gap_prob up to 0.25, plant_spacing up to 0.35 m, rows 0.55-0.9 m apart). Each scan goes through
`croprl.deploy`'s own checks, and the script prints, per group:

- occupied row-map cells (the middle rings' map, `croprl.rowmap.row_map`): what `min_occupied_cells` must stay under;
- points on the policy's channels (`min_points`), azimuth coverage (`coverage.min_coverage`),
  share of returns whose elevation fits no channel (`channel_check.max_unmatched`);
- the ground: returns on the plane, and the measured height's error against the mount (`ground.*`).

Then the same scans with the ground re-cast under a tilted robot (roll and pitch up to 6 deg) and over
undulating ground whose slope (up to 4 deg) changes along the row, the row map near the row's end,
and sensors mounted at other heights than the policy's, which must stop.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
import torch

from croprl.deploy.channels import assign_channels, policy_points
from croprl.deploy.coverage import sectors_filled
from croprl.deploy.ground import measure_ground
from croprl.deploy.watchdog import WatchdogConfig
from croprl.rowmap import row_map
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.sim.lidar import Lidar
from croprl.world import make_world

SPARSE = {"gap_prob": 0.25, "plant_spacing": 0.35}  # the sparsest field asked for; rows 0.55 and 0.9 m
FIELDS = {
    "training field": {},
    "sparse, rows 0.55 m": {**SPARSE, "row_spacing": 0.55},
    "sparse, rows 0.90 m": {**SPARSE, "row_spacing": 0.90},
    "mixed": {"gap_prob": (0.0, 0.25), "plant_spacing": (0.25, 0.35), "row_spacing": (0.55, 0.9)},
}


def full_scans(world, fields: dict, mode: str, envs: int, seed: int, poses=None):
    """Full revolutions (envs, P, 3) of `fields` from the env's start poses (or `poses`), and the env."""
    world = replace(world, field=replace(world.field, **fields))
    env = CropRowEnv(EnvConfig(num_envs=envs, world=world, mode=mode, seed=seed, expose_points=False))
    lidar = Lidar(replace(world.lidar, rings=tuple(range(len(world.lidar.elevations_deg)))))
    pose = env.pose if poses is None else poses
    with torch.inference_mode():
        points, _ = lidar.update(env.params, env.seeds, pose, torch.arange(envs) + 1000 * seed, points=True)
    return points.numpy(), env


def inspect(xyz: np.ndarray, world, dog: WatchdogConfig) -> dict:
    """The per-scan measurements `RowFollower.inspect` judges by, on one full scan (sensor frame)."""
    lidar = world.lidar
    channel, returns = assign_channels(xyz, None, lidar.elevations_deg, dog.channel_check)
    filled = sectors_filled(xyz, channel >= 0, dog.coverage.sectors)
    selected = policy_points(xyz, channel, len(lidar.elevations_deg), lidar.rings, lidar.min_range)
    ground = measure_ground(xyz, channel, lidar.elevations_deg, dog.ground)
    candidates = np.count_nonzero(dog.ground.rings(lidar.elevations_deg)[channel])
    return {
        "occupied": int(np.count_nonzero(row_map(selected, world.row_map))),
        "points": len(selected),
        "coverage": float(filled.mean()),
        "unmatched": float(np.count_nonzero((channel < 0) & returns) / np.count_nonzero(returns)),
        "ground_returns": ground.returns if ground else 0,
        "ground_share": (ground.returns / candidates) if ground else 0.0,
        "height_error": (ground.height - lidar.mount_height) if ground else math.nan,
        "tilt": ground.tilt_deg if ground else math.nan,
    }


def summary(rows: list[dict], keys=("occupied", "points", "coverage", "unmatched", "ground_returns", "ground_share")):
    out = []
    for key in keys:
        v = np.array([r[key] for r in rows], dtype=np.float64)
        out.append(f"{key} min {v.min():.4g} p1 {np.percentile(v, 1):.4g} median {np.median(v):.4g}")
    errors = np.array([r["height_error"] for r in rows])
    seen = np.isfinite(errors)
    out.append(f"ground measured on {seen.sum()} of {len(rows)} scans")
    if seen.any():
        e = np.abs(errors[seen])
        out.append(
            f"|height error| median {np.median(e) * 1e3:.1f} mm, p99 {np.percentile(e, 99) * 1e3:.1f} mm, "
            f"max {e.max() * 1e3:.1f} mm"
        )
    return "\n    ".join(out)


# -- the ground re-cast under a tilted robot and over undulating ground ------------------------


def ground_hits(xyz: np.ndarray, height: float) -> np.ndarray:
    """(P,) bool: the returns of a level scan over flat ground that are the ground (z = -height)."""
    with np.errstate(invalid="ignore"):
        return np.abs(xyz[:, 2] + height) < 0.005


def rotation(roll: float, pitch: float) -> np.ndarray:
    """Sensor frame -> a frame level with the ground plane, for a robot rolled and pitched (rad)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx


def recast(xyz: np.ndarray, height: float, surface, roll: float, pitch: float, reach: float = 12.0):
    """The level scan with its ground returns re-cast: the sensor `height` above the ground at the
    robot along the ground's normal there, rolled and pitched with it; `surface(x, y)` is the ground's
    height in the level frame (x forward), 0 at the robot. Plant returns stay where they were; ground
    returns farther than `reach` are dropped (the shallow rings: no check needs them), and a plant return
    the new ground hides (one now beneath it) is cast again as well."""
    out = xyz.copy()
    normal = rotation(roll, pitch)[:, 2]
    origin = height * normal
    world = xyz.astype(np.float64) @ rotation(roll, pitch).T + origin
    with np.errstate(invalid="ignore"):  # a plant return the new ground hides is cast again too
        hits = ground_hits(xyz, height) | (world[:, 2] < surface(world[:, 0], world[:, 1]))
    d = xyz[hits].astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = d @ rotation(roll, pitch).T
    t = np.linspace(0.0, reach, 601)[None, :]  # march in 2 cm steps, then bisect the first crossing
    gap = origin[2] + t * w[:, 2:3] - surface(origin[0] + t * w[:, 0:1], origin[1] + t * w[:, 1:2])
    below = gap < 0
    first = np.where(below.any(axis=1), below.argmax(axis=1), -1)
    lo, hi = t[0, np.maximum(first - 1, 0)], t[0, np.maximum(first, 0)]
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        under = origin[2] + mid * w[:, 2] - surface(origin[0] + mid * w[:, 0], origin[1] + mid * w[:, 1]) < 0
        hi, lo = np.where(under, mid, hi), np.where(under, lo, mid)
    points = np.where((first > 0)[:, None], d * hi[:, None], np.nan)
    out[hits] = points.astype(np.float32)
    return out


def undulating(slope_deg: float, wavelength: float, phase: float, roll_deg: float):
    """Ground along the row z = A sin(k x + phase) - A sin(phase) (max slope slope_deg), with a cross
    slope that turns with it (roll_deg at most); and the robot's roll and pitch on it at x = 0."""
    k = 2 * math.pi / wavelength
    amplitude = math.tan(math.radians(slope_deg)) / k
    cross = math.tan(math.radians(roll_deg))

    def surface(x, y):
        return amplitude * (np.sin(k * x + phase) - math.sin(phase)) + y * cross * np.cos(k * x + phase)

    pitch = -math.atan(amplitude * k * math.cos(phase))  # nose up on a rising slope: pitch negative about y
    roll = math.atan(cross * math.cos(phase))
    return surface, roll, pitch


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=128, help="scans per world, field and start mode")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--only", choices=("fields", "terrain", "row-end", "mounts"), help="one part of the report")
    args = parser.parse_args(argv)
    dog = WatchdogConfig()
    print(f"checks: {dog}\n")
    level: list[tuple] = []  # a few scans of every group, for the terrain part
    for world_name in ("default", "clean"):
        world = make_world(world_name)
        for name, fields in FIELDS.items():
            for mode in ("train", "eval"):
                rows = []
                for seed in range(args.seeds):
                    points, _ = full_scans(world, fields, mode, args.envs if args.only in (None, "fields") else 4, seed)
                    rows += [inspect(p, world, dog) for p in points] if args.only in (None, "fields") else []
                    level += [(world, p) for p in points[:4]]
                if rows:
                    print(f"{world_name} world, {name}, {mode} starts ({len(rows)} scans):", flush=True)
                    print(f"    {summary(rows)}", flush=True)
    for part, run in (
        ("terrain", lambda: tilted(level, dog)),
        ("row-end", lambda: row_end(dog)),
        ("mounts", lambda: other_mounts(dog, args.envs)),
    ):
        if args.only in (None, part):
            run()
    return 0


def tilted(level: list[tuple], dog: WatchdogConfig) -> None:
    rng = np.random.default_rng(0)
    print("\nthe ground re-cast (the same scans' plants):")
    for label, draw in (
        (
            "tilted plane, roll and pitch U(-5.5, 5.5) deg",
            lambda: (lambda x, y: 0 * x, *np.radians(rng.uniform(-5.5, 5.5, 2))),
        ),
        ("undulating, slope 4 deg, wavelength 4 m, roll 3 deg", lambda: undulating(4, 4, rng.uniform(0, 2 * np.pi), 3)),
        ("undulating, slope 4 deg, wavelength 8 m, roll 3 deg", lambda: undulating(4, 8, rng.uniform(0, 2 * np.pi), 3)),
        (
            "undulating, slope 3 deg, wavelength 12 m, roll 2 deg",
            lambda: undulating(3, 12, rng.uniform(0, 2 * np.pi), 2),
        ),
    ):
        rows = []
        for world, xyz in level:
            surface, roll, pitch = draw()
            rows.append(inspect(recast(xyz, world.lidar.mount_height, surface, roll, pitch), world, dog))
        print(f"  {label} ({len(rows)} scans):\n    {summary(rows, keys=('ground_returns', 'tilt'))}", flush=True)


def row_end(dog: WatchdogConfig) -> None:
    """Occupied cells as the row map's window runs past the last plant (evaluation's final metres)."""
    envs, fields = 32, {**SPARSE, "row_spacing": 0.9}
    print(f"\nnear the row's end (sparse, rows 0.9 m; occupied cells over {envs} fields; min / median):")
    for world_name in ("default", "clean"):
        world = make_world(world_name)
        _, env = full_scans(world, fields, "eval", envs, 0)
        length = env.params[:, F.ROW_LENGTH]
        line = []
        for ahead in (3.0, 2.5, 2.0, 1.5, 1.0, 0.5, 0.0):
            x = length - ahead
            poses = torch.stack((x, F.centre_y(env.params, x), torch.atan(F.centre_slope(env.params, x))), 1)
            points, _ = full_scans(world, fields, "eval", envs, 0, poses=poses)
            cells = [inspect(p, world, dog)["occupied"] for p in points]
            line.append(f"{ahead:.1f} m: {min(cells)} / {np.median(cells):.0f}")
        print(f"  {world_name} world, plants at most ... ahead: " + ", ".join(line), flush=True)


def other_mounts(dog: WatchdogConfig, envs: int) -> None:
    print("\nsensors mounted elsewhere than the policy's 0.40 m (default world, training field, train starts):")
    for height in (0.25, 0.35, 0.37, 0.43, 0.45, 0.60, 1.40):
        world = make_world("default")
        world.lidar = replace(world.lidar, mount_height=height)
        points, _ = full_scans(world, {}, "train", envs, 0)
        measured = []
        for xyz in points:
            channel, returns = assign_channels(xyz, None, world.lidar.elevations_deg, dog.channel_check)
            ground = measure_ground(xyz, channel, world.lidar.elevations_deg, dog.ground)
            measured.append(ground.height if ground else math.nan)
        m = np.array(measured)
        off = np.abs(m - 0.40) > dog.ground.tolerance
        print(
            f"  {height:.2f} m: measured {np.nanmin(m):.3f}-{np.nanmax(m):.3f} m, ground seen on "
            f"{np.isfinite(m).sum()} of {len(m)}, outside 0.40 +- {dog.ground.tolerance} m on {off.sum()}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
