"""`croprl.deploy.bench` on the simulator's scans: full VLP-16 revolutions of default-world fields.

    python -m croprl.sim2robot.bench runs/<run>/policy.onnx     # median and p99, pass/fail at 2 ms

16 rings x 1800 columns, misses dropped as the driver does, decoded from PointCloud2 in the
Velodyne layout like the node's: the scans the figure in docs/deployment.md was measured on, for a
machine that has no recording.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import torch

from croprl.deploy.bench import add_arguments, measure, pin_one_core, report
from croprl.deploy.pointcloud2 import decode, encode
from croprl.sim.env import CropRowEnv
from croprl.sim.lidar import Lidar
from croprl.world.lidar import LidarConfig


def sim_clouds(count: int = 16, seed: int = 0) -> list[np.ndarray]:
    """Full 16-ring scans of `count` default-world fields, as decoded Velodyne PointCloud2 clouds."""
    env = CropRowEnv(num_envs=count, mode="eval", seed=seed)
    full = Lidar(LidarConfig(rings=tuple(range(16))))
    points, _ = full.update(env.params, env.seeds, env.pose, torch.arange(count), points=True)
    ring = full.ring.numpy().astype(np.uint16)
    clouds = []
    for xyz in points.numpy():
        keep = np.isfinite(xyz).all(axis=1)
        clouds.append(decode(SimpleNamespace(**encode(xyz[keep], ring[keep]))))
    return clouds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m croprl.sim2robot.bench", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    clouds = sim_clouds()  # before pinning: the simulator casts them on every core
    pin_one_core()
    return report(measure(args.policy, clouds, repeats=args.repeats), args.json)


if __name__ == "__main__":
    raise SystemExit(main())
