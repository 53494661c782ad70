"""The deployment benchmark: one scan through `RowFollower` (row map + policy) on one CPU core.

    python -m croprl.deploy.bench runs/<run>/policy.onnx          # median and p99, pass/fail at 2 ms

The scans are full VLP-16 revolutions from the simulator (16 rings x 1800 columns, misses dropped
as the driver does), decoded from PointCloud2 in the Velodyne layout like the node's, so the timing
covers what the robot does per scan: channel selection and its elevation check, the row map, the
history and the ONNX policy. The process is pinned to one core and onnxruntime to one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from types import SimpleNamespace

import numpy as np

from croprl.deploy.follower import RowFollower
from croprl.deploy.pointcloud2 import decode, encode

TARGET_MS = 2.0  # median per scan; a VLP-16 delivers a scan every 100 ms


def sim_clouds(count: int = 16, seed: int = 0) -> list[np.ndarray]:
    """Full 16-ring scans of `count` default-world fields, as decoded Velodyne PointCloud2 clouds."""
    import torch

    from croprl.env import CropRowEnv
    from croprl.lidar import Lidar, LidarConfig

    env = CropRowEnv(num_envs=count, mode="eval", seed=seed)
    full = Lidar(LidarConfig(rings=tuple(range(16))))
    points, _ = full.update(env.params, env.seeds, env.pose, torch.arange(count), points=True)
    ring = full.ring.numpy().astype(np.uint16)
    clouds = []
    for xyz in points.numpy():
        keep = np.isfinite(xyz).all(axis=1)
        clouds.append(decode(SimpleNamespace(**encode(xyz[keep], ring[keep]))))
    return clouds


def measure(policy, clouds: list[np.ndarray], repeats: int = 2000, warmup: int = 50) -> dict:
    follower = RowFollower(policy, threads=1)
    for k in range(warmup):
        follower.step(clouds[k % len(clouds)])
    times = np.empty(repeats)
    for k in range(repeats):
        cloud = clouds[k % len(clouds)]
        start = time.perf_counter()
        follower.step(cloud)
        times[k] = time.perf_counter() - start
    if follower.stop_reason is not None:
        raise RuntimeError(f"the benchmark scans were refused: {follower.stop_reason}")
    decode_times = []
    raw = [SimpleNamespace(**encode(np.stack([c["x"], c["y"], c["z"]], 1), c["ring"])) for c in clouds]
    for k in range(min(repeats, 500)):
        start = time.perf_counter()
        decode(raw[k % len(raw)])
        decode_times.append(time.perf_counter() - start)
    ms = times * 1e3
    return {
        "points_per_scan": int(np.mean([len(c) for c in clouds])),
        "repeats": repeats,
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "decode_median_ms": float(np.median(decode_times) * 1e3),
        "target_ms": TARGET_MS,
        "pass": bool(np.median(ms) < TARGET_MS),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m croprl.deploy.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="policy.onnx (its policy.json beside it) or their directory")
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    result = measure(args.policy, sim_clouds(), repeats=args.repeats)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"RowFollower.step, one core, {result['points_per_scan']} points a scan, {result['repeats']} scans: "
            f"median {result['median_ms']:.3f} ms, p99 {result['p99_ms']:.3f} ms "
            f"(target < {TARGET_MS} ms median: {'PASS' if result['pass'] else 'FAIL'}); "
            f"PointCloud2 decode {result['decode_median_ms']:.3f} ms"
        )
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
