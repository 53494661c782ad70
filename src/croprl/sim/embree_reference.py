"""An independent reference caster: the same field as triangle meshes, cast by Intel Embree.

Used to check croprl's analytic caster (tests) and as the peer in the benchmark. Stalks become
prisms of `sides` faces with a top cap, leaves two triangles each, the ground one large quad.
Embree is a widely used, well-kept ray tracer (through `embreex`, the binding trimesh uses), so an
agreement with it says the analytic splatting is right, not just self-consistent.

Needs the `dev` extra (embreex, trimesh is not needed).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim.lidar.pattern import ray_directions, visible_points
from croprl.world.lidar import LidarConfig


def _embree():
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as error:  # pragma: no cover
        raise RuntimeError("the Embree reference needs `pip install embreex` (in croprl's dev extra)") from error
    return rtcore_scene, TriangleMesh


def stalk_triangles(x, y, radius, height, sides: int) -> np.ndarray:
    """(S * 3 * sides, 3, 3) triangles: prism sides and top cap of each stalk (the circumscribed
    polygon, so that grazing rays a cylinder catches are caught)."""
    x, y, radius, height = (np.asarray(v, dtype=np.float64)[:, None] for v in (x, y, radius, height))
    angle = 2 * math.pi * np.arange(sides + 1) / sides
    circumscribed = radius / math.cos(math.pi / sides)
    rx, ry = x + circumscribed * np.cos(angle), y + circumscribed * np.sin(angle)
    zero, top = np.zeros_like(rx), np.broadcast_to(height, rx.shape)
    bottom_ring = np.stack((rx, ry, zero), -1)
    top_ring = np.stack((rx, ry, top), -1)
    a, b = bottom_ring[:, :-1], bottom_ring[:, 1:]
    c, d = top_ring[:, :-1], top_ring[:, 1:]
    centre = np.broadcast_to(np.stack((x, y, height), -1), c.shape)
    tris = np.concatenate((np.stack((a, b, d), 2), np.stack((a, d, c), 2), np.stack((c, d, centre), 2)), axis=1)
    return tris.reshape(-1, 3, 3)


def leaf_triangles(corners) -> np.ndarray:
    """(2 L, 3, 3) triangles of leaf quads given as (L, 4, 3) corners (base-low, base-high, tip-high, tip-low)."""
    q = np.asarray(corners, dtype=np.float64)
    return np.concatenate((q[:, [0, 1, 2]], q[:, [0, 2, 3]]), axis=0)


def ground_triangles(x_lo, x_hi, y_lo, y_hi) -> np.ndarray:
    p = np.array([[x_lo, y_lo, 0], [x_hi, y_lo, 0], [x_hi, y_hi, 0], [x_lo, y_hi, 0]], dtype=np.float64)
    return np.stack((p[[0, 1, 2]], p[[0, 2, 3]]))


def field_triangles(
    params: torch.Tensor, seeds: torch.Tensor, x_lo: float, x_hi: float, sides: int, origin=(0.0, 0.0)
) -> np.ndarray:
    """Every stalk, leaf and the ground of environment 0's field with nominal x in [x_lo, x_hi],
    shifted by -origin (keep coordinates small: Embree works in float32)."""
    geometry = F.plants_in_box(params, seeds, x_lo, x_hi)
    ox, oy = origin
    stalks = stalk_triangles(
        geometry["x"].numpy() - ox,
        geometry["y"].numpy() - oy,
        geometry["radius"].numpy(),
        geometry["height"].numpy(),
        sides,
    )
    corners = geometry["leaf_corners"].numpy() - np.array([ox, oy, 0.0])
    parts = [stalks, ground_triangles(x_lo - ox - 200, x_hi - ox + 200, -500 - oy, 500 - oy)]
    if len(corners):
        parts.append(leaf_triangles(corners))
    return np.concatenate(parts)


class EmbreeScene:
    """A static triangle scene; `ranges` casts rays and returns the hit distance (NaN for a miss)."""

    def __init__(self, triangles: np.ndarray):
        rtcore_scene, TriangleMesh = _embree()
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, np.ascontiguousarray(triangles, dtype=np.float32))
        self.num_triangles = len(triangles)

    def ranges(self, origins: np.ndarray, directions: np.ndarray, threads: int = 2) -> np.ndarray:
        origins = np.ascontiguousarray(origins, dtype=np.float32)
        directions = np.ascontiguousarray(directions, dtype=np.float32)
        out = np.empty(len(origins), dtype=np.float64)
        bounds = np.linspace(0, len(origins), threads + 1).astype(int)

        def work(lo, hi):  # embreex releases the GIL while it traces
            result = self._scene.run(origins[lo:hi], directions[lo:hi], output=1)
            t = result["tfar"].astype(np.float64)
            out[lo:hi] = np.where(result["geomID"] >= 0, t, np.nan)

        workers = [threading.Thread(target=work, args=(lo, hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        return out

    def scan(self, cfg: LidarConfig, yaw: float = 0.0, tilt: np.ndarray | None = None) -> np.ndarray:
        """Ranges (P,) m of one scan of sensor `cfg` mount_height above the scene's origin, turned by
        `yaw` and tilted by `tilt` (3, 3), in point order: NaN where it returns nothing (a miss, a hit
        outside [min_range, max_range], a column the mount hides: not cast). Noise-free: no range
        noise nor dropout; the nominal mount height."""
        directions, visible = ray_directions(cfg, yaw, tilt), visible_points(cfg)
        out = np.full(len(directions), np.nan)
        origins = np.tile([0.0, 0.0, cfg.nominal().mount_height], (int(visible.sum()), 1))
        ranges = self.ranges(origins, directions[visible])
        out[visible] = np.where((ranges >= cfg.min_range) & (ranges <= cfg.max_range), ranges, np.nan)
        return out
