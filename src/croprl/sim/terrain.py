"""Uneven ground: how far the robot's body rolls and pitches where it stands.

Real rows are not flat: wheel ruts, clods, furrow ridges and the soil's own waviness roll and pitch
a small robot by a few degrees, and the LiDAR with it. What the sensor sees of that is its own tilt:
the ground it ranges 2 to 20 m away is, at that scale, a plane, and a tilted scan sees that plane
tilted, the stalks leaning and the row map's height band cutting them higher on one side.

The model, stated so a result can say what it was measured in:
- the field's ground is the plane z = 0 and the plants stand on it (croprl.sim.field);
- the body's roll and pitch (rad, ROS REP-103: roll about the robot's x, pitch about its y, positive
  pitch = nose down) are a smooth random function of where the robot stands: per angle, a sum of
  `waves` plane waves with wavelengths in [wavelength_min, wavelength_max] and directions within
  30 deg of the row, scaled to the field's RMS angle. The same place tilts the same way every time it
  is driven over; neighbouring corridors differ;
- the sensor stays at its mount height above the ground (the few centimetres a tilt moves it are
  left out), and its rays are turned by the body's attitude and then by the mount's own roll and
  pitch (croprl.world.lidar), so the ground is hit where a tilted sensor meets the plane z = 0;
- the wheels keep their grip: the attitude changes what the robot sees, not how it drives.

Like a field, the terrain is a pure function of the field's seed (counter-based hashing), so it
costs nothing to store and is the same on every device. The attitude's RMS may be a (min, max)
range: each field then draws its own, flat to rough, in one batch.
"""

from __future__ import annotations

import math

import torch

from croprl.ranges import as_pair
from croprl.sim import field as F
from croprl.sim.hashing import torch_combine, torch_uniform
from croprl.world.terrain import TerrainConfig

TERRAIN_STREAM = 0x7E22A1  # keys the terrain's draws apart from the plants'
DIRECTION_SPREAD = math.radians(30.0)  # rad, waves run within this of the row axis


def attitude(cfg: TerrainConfig, seeds: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
    """(N, 2) float64 body (roll, pitch), rad, of robots at `poses` (N, 3) in fields `seeds` (N,)."""
    fkey = F.torch_field_key(seeds.to(torch.int64))[:, None]  # (N, 1)
    x, y = poses[:, 0:1].double(), poses[:, 1:2].double()
    wave = torch.arange(cfg.waves, device=seeds.device)
    angles = []
    for angle, rms in enumerate((cfg.roll_deg, cfg.pitch_deg)):
        lo, hi = as_pair(rms)
        if hi == 0.0:
            angles.append(torch.zeros_like(x[:, 0]))
            continue
        scale_key = torch_combine(fkey[:, 0], TERRAIN_STREAM + angle)
        amplitude = math.radians(1.0) * (lo + torch_uniform(scale_key, 0) * (hi - lo))
        key = torch_combine(fkey, TERRAIN_STREAM + 16 * (angle + 1) + wave)  # (N, waves)
        wavelength = cfg.wavelength_min + torch_uniform(key, 0) * (cfg.wavelength_max - cfg.wavelength_min)
        direction = (2.0 * torch_uniform(key, 1) - 1.0) * DIRECTION_SPREAD
        phase = 2.0 * math.pi * torch_uniform(key, 2)
        k = 2.0 * math.pi / wavelength
        along = x * torch.cos(direction) + y * torch.sin(direction)
        # K unit sines with independent phases have an RMS of sqrt(K / 2)
        total = torch.sin(k * along + phase).sum(dim=1) * math.sqrt(2.0 / cfg.waves)
        angles.append(amplitude * total)
    return torch.stack(angles, dim=1)
