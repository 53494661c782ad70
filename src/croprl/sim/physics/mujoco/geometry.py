"""The field's plants as MuJoCo primitives: stalks as cylinders, leaves as thin boxes.

A stalk (croprl.sim.field) is a vertical cylinder from the ground to its height: a MuJoCo cylinder of the
same radius, centred at half its height, is the same solid. A leaf is a vertical parallelogram: its
lower edge falls linearly by `droop` over its horizontal `reach`, its vertical extent is `width`. The
box here is that leaf's centre plane tilted down by theta = atan(droop / reach), as long as the
centre line, `width * cos(theta)` tall (so a vertical line through it cuts exactly `width`, as
through the leaf) and 0.2 mm thick. The two differ only in end triangles of horizontal extent
`width * sin(theta) / 2` at most (a box's ends are square to its axis, the leaf's are vertical):
under 1.3 cm, at the leaf's two ends.

`field_world_xml` builds a static MuJoCo world of a stretch of a field (for ray-query checks and
inspection); evaluation instead moves a small pool of mocap geoms (`croprl.sim.physics.mujoco.pool`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from croprl.sim import field as F

LEAF_THICKNESS = 0.0002  # m, a leaf box's full thickness (a leaf quad has none)


def field_plants(params: torch.Tensor, seed: int, x_lo: float, x_hi: float) -> dict:
    """Every plant of one field (params: one row, NUM_PARAMS) with nominal x in [x_lo, x_hi].

    Returns NumPy float64 arrays: stalks x, y, radius, height (P,) and leaf fields (P, leaves) with
    `leaf_present` masking leaves past the field's count. The same generator as every croprl caster."""
    p = torch.as_tensor(params, dtype=torch.float64).reshape(1, F.NUM_PARAMS)
    if not x_hi >= x_lo:
        raise ValueError(f"field_plants: x_hi {x_hi} must be >= x_lo {x_lo}")
    spacing = float(p[0, F.PLANT_SPACING])
    n = int(p[0, F.ROWS_PER_SIDE])
    i0, i1 = math.floor(x_lo / spacing), math.ceil(x_hi / spacing)
    index = torch.arange(i0, i1 + 1, dtype=torch.int64).view(1, 1, -1).expand(1, 2 * n, -1)
    rows = torch.arange(-n, n, dtype=torch.int64).view(1, -1)
    seeds = torch.tensor([int(seed)], dtype=torch.int64)
    plants = F.torch_plants(p, seeds, rows, index)
    leaves = F.torch_leaves(p, plants, int(p[0, F.LEAVES]))
    keep = plants["present"][0]
    out = {name: plants[name][0][keep].numpy() for name in ("x", "y", "radius", "height")}
    for name in ("x0", "y0", "x1", "y1", "base", "droop", "width"):
        out["leaf_" + name] = leaves[name][0][keep].numpy()
    out["leaf_present"] = leaves["present"][0][keep].numpy()
    return out


def leaf_boxes(x0, y0, x1, y1, base, droop, width):
    """Thin boxes for leaves (NumPy arrays, any shape): centre (..., 3), half sizes (..., 3) and
    MuJoCo quaternion (..., 4) (w, x, y, z): yaw along the leaf, then pitch down along its droop."""
    x0, y0, x1, y1, base, droop, width = (np.asarray(v, dtype=np.float64) for v in (x0, y0, x1, y1, base, droop, width))
    reach = np.hypot(x1 - x0, y1 - y0)
    azimuth = np.arctan2(y1 - y0, x1 - x0)
    theta = np.arctan2(droop, reach)
    centre = np.stack(((x0 + x1) / 2, (y0 + y1) / 2, base - droop / 2 + width / 2), axis=-1)
    half = np.stack(
        (np.hypot(reach, droop) / 2, np.full_like(reach, LEAF_THICKNESS / 2), width * np.cos(theta) / 2), axis=-1
    )
    # q = q_z(azimuth) * q_y(theta); a positive turn about y takes the box's +x axis downward
    cz, sz, cy, sy = np.cos(azimuth / 2), np.sin(azimuth / 2), np.cos(theta / 2), np.sin(theta / 2)
    quat = np.stack((cz * cy, -sz * sy, cz * sy, sz * cy), axis=-1)
    return centre, half, quat


def field_world_xml(params: torch.Tensor, seed: int, x_lo: float, x_hi: float, ground_size: float = 200.0) -> str:
    """MJCF of a static stretch of field: ground plane, stalk cylinders, leaf boxes (geoms named
    stalk<i> and leaf<i>, in `field_plants` order)."""
    plants = field_plants(params, seed, x_lo, x_hi)
    geoms = [f'<geom name="ground" type="plane" size="{ground_size} {ground_size} 0.1"/>']
    for i, (x, y, r, h) in enumerate(zip(plants["x"], plants["y"], plants["radius"], plants["height"], strict=True)):
        size, pos = _numbers((r, h / 2)), _numbers((x, y, h / 2))
        geoms.append(f'<geom name="stalk{i}" type="cylinder" size="{size}" pos="{pos}"/>')
    mask = plants["leaf_present"]
    centre, half, quat = leaf_boxes(
        *(plants["leaf_" + k][mask] for k in ("x0", "y0", "x1", "y1", "base", "droop", "width"))
    )
    for i in range(len(centre)):
        c, s, q = (_numbers(a[i]) for a in (centre, half, quat))
        geoms.append(f'<geom name="leaf{i}" type="box" size="{s}" pos="{c}" quat="{q}"/>')
    body = "\n    ".join(geoms)
    return f'<mujoco model="croprl_field">\n  <worldbody>\n    {body}\n  </worldbody>\n</mujoco>'


def _numbers(values) -> str:
    """Exact decimal text of floats for MJCF (repr round-trips a float64)."""
    return " ".join(repr(float(v)) for v in values)
