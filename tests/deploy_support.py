"""One recording for the robot-side tests: a small random policy, exported, and the simulator's scans of it.

Making it takes the simulator half a minute, so every robot-side test module shares one per session
(`recording(tmp_path_factory)`), read-only: a test that damages a recording copies it first.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCANS = 40  # asked for
MIN_SCANS = 20  # needed
_made: dict = {}


@dataclass(frozen=True)
class Recording:
    record: object  # croprl.sim2robot.parity.SimRecord: stamps, maps, omega, bag
    onnx_path: Path
    json_path: Path
    scans: list  # croprl.deploy.recordings.Scan, decoded from the bag
    checkpoint: Path  # the policy's checkpoint, to export it otherwise

    def xyz_ring(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        from croprl.deploy.pointcloud2 import xyz_ring

        return xyz_ring(self.scans[k].cloud)

    def copy_bag(self, to: Path) -> Path:
        return Path(shutil.copytree(self.record.bag, to))


def recording(tmp_path_factory) -> Recording:
    if "recording" not in _made:
        from croprl.deploy.recordings import read_scans
        from croprl.learn.export import export_policy
        from croprl.learn.random_policy import small_checkpoint
        from croprl.sim2robot.parity import record_sim

        root = tmp_path_factory.mktemp("deploy")
        checkpoint = small_checkpoint(root / "policy.pt", seed=3, field={"amplitude": 0.0, "frequency": 1.8})
        onnx_path, json_path = export_policy(checkpoint, root / "export")
        record = record_sim(checkpoint, root / "bag", scans=SCANS)
        # a random policy drives until it touches a plant: 28 scans here; the tests need a couple of dozen
        assert len(record.omega) >= MIN_SCANS, f"the random policy collided after {len(record.omega)} scans"
        _made["recording"] = Recording(record, onnx_path, json_path, list(read_scans(record.bag)), checkpoint)
    return _made["recording"]


# -- scans the simulator does not make: other mounts, tilts, other sensors -------------------------

MOUNT = 0.40  # m, the sensor height the recording's policy was trained at


def azimuth_deg(xyz: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))


def ground_hits(xyz: np.ndarray, height: float = MOUNT) -> np.ndarray:
    """(N,) bool: the returns of a level scan over the simulator's flat ground that are the ground."""
    with np.errstate(invalid="ignore"):
        return np.abs(xyz[:, 2] + height) < 0.005


def tilt(roll_deg: float, pitch_deg: float) -> np.ndarray:
    """Sensor frame -> a frame level with the ground, for a sensor rolled about x and pitched about y."""
    r, p = np.radians(roll_deg), np.radians(pitch_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    return ry @ rx


def recast_ground(xyz: np.ndarray, height: float = MOUNT, roll_deg: float = 0.0, pitch_deg: float = 0.0):
    """A level scan at MOUNT cast again for a sensor `height` above flat ground, rolled and pitched: each
    ray keeps its direction in the sensor frame; a ground return moves to where the ray meets the new
    plane (none where the ray no longer points down), and so does a plant return the new plane would
    hide (one now beneath it). The other plant returns stay as they were."""
    out = xyz.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        rng = np.linalg.norm(xyz.astype(np.float64), axis=1)
        d = xyz / rng[:, None]
        down = -(d @ tilt(roll_deg, pitch_deg).T)[:, 2]
        t = np.where(down > 1e-3, height / down, np.inf)  # where each ray meets the new ground
        moved = ground_hits(xyz) | (rng > t)
    t = np.where(t[moved] < 100, t[moved], np.nan)
    out[moved] = (d[moved] * t[:, None]).astype(out.dtype)
    return out


def synthetic_scan(elevations_deg, columns: int = 1800, height: float = MOUNT, wall: float = 4.0):
    """A revolution of a sensor with these beam elevations over flat ground inside a round wall (`wall` m
    away): ground where a beam reaches it first, the wall elsewhere. (N, 3) float32 and ring (N,)."""
    el = np.radians(np.asarray(elevations_deg, dtype=np.float64))
    az = np.arange(columns) * (2 * np.pi / columns)
    e, a = np.meshgrid(el, az)
    d = np.stack((np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)), -1).reshape(-1, 3)
    to_wall = wall / np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore"):
        to_ground = np.where(d[:, 2] < 0, height / -d[:, 2], np.inf)
    ring = np.tile(np.arange(len(el)), columns)
    return (d * np.minimum(to_wall, to_ground)[:, None]).astype(np.float32), ring


def simulated_scans(mount_height: float = MOUNT, count: int = 4, seed: int = 0, world: str = "default", **field):
    """Full 16-ring revolutions the simulator casts for a sensor at `mount_height` ((count, P, 3), misses NaN)
    from evaluation starts of straight training fields, and their ring (P,)."""
    from dataclasses import replace

    import torch

    from croprl.sim.env import CropRowEnv, EnvConfig
    from croprl.sim.lidar import Lidar
    from croprl.world import make_world

    base = make_world(world, amplitude=0.0, **field)
    base.lidar = replace(base.lidar, mount_height=mount_height)
    env = CropRowEnv(EnvConfig(num_envs=count, world=base, mode="eval", seed=seed, expose_points=False))
    lidar = Lidar(replace(base.lidar, rings=tuple(range(16))))
    with torch.inference_mode():
        points, _ = lidar.update(env.params, env.seeds, env.pose, torch.arange(count), points=True)
    return points.numpy(), lidar.ring.numpy()


# -- policies for other sensors and mounts: the recording's model, another sensor section ---------


def policy_for(rec: Recording, out: Path, model: str = "vlp-16", **sensor) -> Path:
    """A directory holding the recording's ONNX model and a policy.json whose sensor is the built-in `model`
    (its table, the channels in the row map's band) with `sensor`'s entries (sector_deg, ring_numbering,
    mount_height...) on top: a policy for another robot without training one (the ONNX reads row maps only)."""
    from dataclasses import replace

    from croprl.deploy.config import DeployConfig
    from croprl.world.lidar import BAND_DEG
    from croprl.world.sensors import channels_in_band, sensor_model

    config = DeployConfig.read(rec.json_path)
    table = sensor_model(model).elevations_deg
    entries = {"elevations_deg": table, "rings": channels_in_band(table, BAND_DEG), "model": model,
               "ring_numbering": None, **sensor}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(rec.onnx_path, out / config.model_file)
    replace(config, sensor=replace(config.sensor, **entries)).write(out / "policy.json")
    return out
