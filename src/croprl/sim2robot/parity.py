"""Parity, end to end: the policy inside the simulator versus the same scans replayed as a recording.

The simulator drives one robot with the PyTorch actor (mean actions) and keeps, per control step,
the scan, the row map it computed and the omega it commanded. The scans are written as a rosbag2
in the Velodyne driver's layout, all 16 rings (the 12 the policy ignores cast by a second, full
VLP-16 so the channel selection has real points to reject), misses dropped as the driver does.
`croprl replay`'s code then reads the bag and must give the identical row maps and the same omega.

    python -m croprl.sim2robot.parity runs/<run> --scans 200     # prints max |delta omega| and map equality

Needs the simulator (the `sim` extra); the robot side it checks does not.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from croprl.deploy.follower import RowFollower
from croprl.deploy.recordings import write_bag
from croprl.deploy.replay import replay
from croprl.evaluate.protocol import rollout
from croprl.learn.export import export_policy
from croprl.policy.controller import load_policy
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.sim.lidar import Lidar


@dataclass
class SimRecord:
    stamps: list[float]  # s
    maps: list[np.ndarray]  # the simulator's row map of each scan
    omega: list[float]  # rad/s, what the policy commanded inside the simulator
    bag: Path
    row_spacing: float  # m, the recorded field's: the farm setting a robot would be given


def record_sim(
    policy: str | Path, bag: str | Path, scans: int = 100, seed: int = 0, storage: str = "mcap"
) -> SimRecord:
    """Drive the simulator with the trained actor (mean actions) and record its scans as a rosbag2.

    Stops early if the robot collides or reaches the row's end (the scans after would be empty)."""
    loaded = load_policy(policy)
    world = loaded.world
    env = CropRowEnv(
        EnvConfig(num_envs=1, world=world, inputs=loaded.inputs, mode="eval", expose_points=True, seed=seed)
    )
    full = Lidar(replace(world.lidar, rings=tuple(range(len(world.lidar.elevations_deg)))))
    middle = list(world.lidar.rings)
    columns, n_rings = world.lidar.columns, len(world.lidar.elevations_deg)
    stamps, maps, omegas, recorded = [], [], [], []
    ring = full.ring.numpy().astype(np.uint16)  # the vendor's ring numbers, as the robot's driver writes them
    # each step: the scan the policy read (all 16 rings, as a real VLP-16 sends them), its row map
    # and the command the simulator's policy gave for it
    for k, step in enumerate(rollout(env, loaded.controller(sampled=False), max_steps=scans)):
        with torch.inference_mode():
            rest, _ = full.update(env.params, env.seeds, step.pose, torch.tensor([k]), points=True)
        scan = rest[0].numpy().reshape(columns, n_rings, 3).copy()
        scan[:, middle] = step.observation.points[0].numpy().reshape(columns, len(middle), 3)
        stamp = 1000.0 + k * env.dt  # a plausible wall-clock-like stamp, 0.1 s apart
        recorded.append((stamp, scan.reshape(-1, 3), ring))
        stamps.append(stamp)
        maps.append(step.observation.row_maps[0, -1].numpy().copy())
        omegas.append(float(step.omega[0]))
    row_spacing = float(env.params[0, F.ROW_SPACING])
    return SimRecord(stamps, maps, omegas, write_bag(bag, recorded, storage=storage), row_spacing)


def compare(record: SimRecord, exported: str | Path) -> dict:
    """Replay the recorded bag through RowFollower; the figures of its agreement with the simulator."""
    steps = list(replay(record.bag, RowFollower(exported, row_spacing=record.row_spacing)))
    if len(steps) != len(record.omega):
        raise AssertionError(f"replay gave {len(steps)} commands for {len(record.omega)} recorded scans")
    delta = [abs(s.command.omega - w) for s, w in zip(steps, record.omega, strict=True)]
    same_maps = [
        s.row_map is not None and np.array_equal(s.row_map, m) for s, m in zip(steps, record.maps, strict=True)
    ]
    return {
        "scans": len(steps),
        "max_abs_delta_omega": max(delta),
        "identical_row_maps": int(sum(same_maps)),
        "stops": sum(s.stop_reason is not None for s in steps),
        "replay_omega": [s.command.omega for s in steps],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m croprl.sim2robot.parity", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="run directory or checkpoint")
    parser.add_argument("--scans", type=int, default=200)
    parser.add_argument("--out", default="parity", help="directory for the export and the bag")
    args = parser.parse_args(argv)
    out = Path(args.out)
    shutil.rmtree(out / "sim-scans", ignore_errors=True)  # a previous run's bag
    onnx_path, _ = export_policy(args.policy, out)
    record = record_sim(args.policy, out / "sim-scans", scans=args.scans)
    result = compare(record, onnx_path)
    result.pop("replay_omega")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
