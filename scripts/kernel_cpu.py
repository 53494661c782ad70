"""CPU time of the LiDAR kernel for the bench's 1024 scans, this tree against another checkout's.

    .venv/bin/python scripts/kernel_cpu.py                 # this tree only
    .venv/bin/python scripts/kernel_cpu.py --against DIR   # also DIR's croprl.sim.lidar, same scans
    .venv/bin/python scripts/kernel_cpu.py --tilt-deg 4 -3 # also this tree's scans, every sensor
                                                           # rolled 4 deg and pitched -3 deg

CPU time (summed over the kernel's threads, best of 10, interleaved) is steadier than wall time on
a shared machine. The row maps of both casts must be identical: the speed-ups are exact.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
import time
from dataclasses import asdict, fields
from pathlib import Path

import torch

from croprl.learn.bench import BENCH_FIELDS, row_following_actions
from croprl.sim import lidar
from croprl.sim.env import CropRowEnv
from croprl.sim.lidar.pattern import tilt_matrices


def load_lidar(checkout: Path):
    """DIR's croprl.sim.lidar (a module or a package) and its LidarConfig, on DIR's own croprl: its
    kernels compile against its own field, hashing and rowmap, whatever this tree has changed in them."""

    def ours(name: str) -> bool:
        return name == "croprl" or name.startswith("croprl.")

    this_tree = {name: module for name, module in sys.modules.items() if ours(name)}
    for name in this_tree:
        del sys.modules[name]
    sys.path.insert(0, str(checkout / "src"))
    try:
        module = importlib.import_module("croprl.sim.lidar")
        try:  # the world tree's configs left the simulator at 27a91ef
            config = importlib.import_module("croprl.world.lidar").LidarConfig
        except ModuleNotFoundError:
            config = module.LidarConfig
        return module, config
    finally:
        sys.path.remove(str(checkout / "src"))
        for name in [name for name in sys.modules if ours(name)]:
            del sys.modules[name]  # DIR's modules live on in the functions that imported them
        sys.modules.update(this_tree)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="another croprl checkout")
    parser.add_argument("--tilt-deg", type=float, nargs=2, metavar=("ROLL", "PITCH"), help="also cast tilted sensors")
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = CropRowEnv(num_envs=1024, fields=BENCH_FIELDS, seed=0)
    generator = torch.Generator().manual_seed(0)
    for _ in range(5):  # training-style poses
        env.step(row_following_actions(env, generator))
    casters = {"this tree": lidar.Lidar(env.lidar.cfg)}
    tilts = {"this tree": None}
    if args.against:
        other, other_config = load_lidar(args.against)
        known = {f.name for f in fields(other_config)}  # an older tree has fewer sensor numbers
        cfg = {name: value for name, value in asdict(env.lidar.cfg).items() if name in known}
        casters[str(args.against)] = other.Lidar(other_config(**cfg))
        tilts[str(args.against)] = None
    if args.tilt_deg:
        roll, pitch = (math.radians(a) for a in args.tilt_deg)
        name = f"this tree, tilted {args.tilt_deg[0]:g}/{args.tilt_deg[1]:g} deg"
        casters[name] = casters["this tree"]
        tilts[name] = torch.as_tensor(tilt_matrices(roll, pitch)).expand(env.num_envs, 3, 3)
    keys = torch.arange(env.num_envs)

    def cast(name):
        caster, tilt = casters[name], tilts[name]
        kwargs = {"tilt": tilt} if tilt is not None else {}  # an older tree takes no tilt
        _, maps = caster.update(env.params, env.seeds, env.pose, keys, row_map=env.world.row_map, points=False,
                                **kwargs)  # fmt: skip
        return maps

    maps = {name: cast(name) for name in casters}  # compiles, too
    best = dict.fromkeys(casters, float("inf"))
    for _ in range(10):
        for name in casters:
            start = time.process_time()
            cast(name)
            best[name] = min(best[name], time.process_time() - start)
    for name in casters:
        print(f"{name}: {1000 * best[name]:.1f} ms of kernel CPU per 1024 scans")
    if args.against:
        print("identical row maps:", torch.equal(maps["this tree"], maps[str(args.against)]))


if __name__ == "__main__":
    main()
