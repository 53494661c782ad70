"""The analytic caster against Embree on 36 poses (4 fields x 3 positions x 3 offsets/headings).

    .venv/bin/python scripts/caster_agreement.py

Prints the fraction of rays that hit in either caster and agree within 1 mm (noise off, all 16
rings, 30 m range, 128-sided prisms with caps, leaf quads and ground). The test suite checks a subset.
"""

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim.embree_reference import EmbreeScene, field_triangles
from croprl.sim.lidar import Lidar, ray_directions
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig

cfg = LidarConfig(max_range=30.0, rings=tuple(range(16)), range_noise_std=0.0, dropout_prob=0.0)
lidar = Lidar(cfg)
hits = agree = 0
fields = (FieldConfig(amplitude=0.0), FieldConfig(), FieldConfig(frequency=2.6, gap_prob=0.1),
          FieldConfig(height_min=0.3, height_max=0.6, row_spacing=0.76))  # fmt: skip
for field_cfg in fields:
    g = torch.Generator().manual_seed(3)
    params = F.sample_params([field_cfg], torch.arange(1), g)
    seeds = F.sample_seeds([field_cfg], torch.arange(1), g)
    for x in (0.3, 12.7, 40.1):
        for dy, yaw in ((0.0, 0.0), (0.08, 0.15), (-0.1, -0.3)):
            y = F.sinusoid_centre(field_cfg.amplitude, field_cfg.frequency, x) + dy
            points, _ = lidar.update(params, seeds, torch.tensor([[x, y, yaw]], dtype=torch.float64),
                                     torch.zeros(1, dtype=torch.int64))  # fmt: skip
            ours = np.linalg.norm(points[0].numpy().astype(np.float64), axis=1)
            scene = EmbreeScene(field_triangles(params, seeds, x - 31, x + 31, 128, origin=(x, y)))
            directions = ray_directions(cfg, yaw)
            theirs = scene.ranges(np.tile([0.0, 0.0, cfg.mount_height], (len(directions), 1)), directions)
            theirs[theirs > cfg.max_range] = np.nan
            either = np.isfinite(ours) | np.isfinite(theirs)
            close = np.isfinite(ours) & np.isfinite(theirs) & (np.abs(ours - theirs) < 1e-3)
            hits += int(either.sum())
            agree += int(close.sum())
print(f"{agree / hits:.5%} of {hits} rays that hit in either caster agree within 1 mm")
