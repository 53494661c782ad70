"""The plantation: parallel rows of stalks with leaves, straight or sinusoidal, generated on demand.

World frame: x along the rows, y to the left, z up, ground at z = 0. Rows are parallel copies of the
centre line c(x) = A sin(f x); row j (j = -n .. n-1) runs at y = (j + 0.5) row_spacing + c(x), so the
robot's corridor is centred on y = c(x) between rows -1 and 0. Plant i of row j stands near
x = i * plant_spacing for 0 <= x <= row_length.

No plant is ever stored. A plant is a pure function of (field parameters, seed, row, index) through
the counter-based hash in `croprl.sim.hashing`, so the same seed gives the same plants on any device and
for any row length, and a caster or a collision test generates just the plants near the robot.

A batch of fields is a float64 tensor `params` (envs x NUM_PARAMS, columns named below) and an int64
tensor `seeds` (envs): every environment has its own field.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from croprl._jit import njit
from croprl.sim.hashing import combine, lowbias32, torch_combine, torch_lowbias32, torch_uniform, uniform
from croprl.world.field import FieldConfig

# Columns of a field-parameter row (compile-time constants inside Numba kernels).
AMPLITUDE = 0  # m
FREQUENCY = 1  # rad/m
ROW_SPACING = 2  # m
PLANT_SPACING = 3  # m
JITTER = 4  # m, half-width of the uniform jitter in x and y
GAP_PROB = 5  # probability a plant is missing
RADIUS_MIN = 6  # m
RADIUS_MAX = 7  # m
HEIGHT_MIN = 8  # m
HEIGHT_MAX = 9  # m
LEAVES = 10  # leaves per plant (integer-valued)
LEAF_HEIGHT_MIN = 11  # m, height of the leaf's lower edge where it leaves the stalk
LEAF_HEIGHT_MAX = 12  # m
LEAF_REACH_MIN = 13  # m, horizontal length from the stalk surface to the tip
LEAF_REACH_MAX = 14  # m
LEAF_DROOP_MAX = 15  # m, how far the tip hangs below the base (uniform from 0)
LEAF_WIDTH_MIN = 16  # m, vertical extent of the strip
LEAF_WIDTH_MAX = 17  # m
ROWS_PER_SIDE = 18  # n (integer-valued)
ROW_LENGTH = 19  # m
NUM_PARAMS = 20

# Hash streams of one plant.
_S_GAP, _S_JX, _S_JY, _S_RADIUS, _S_HEIGHT = 0, 1, 2, 3, 4
_S_LEAF_AZIMUTH, _S_LEAF_HEIGHT, _S_LEAF_REACH, _S_LEAF_DROOP, _S_LEAF_WIDTH = 0, 1, 2, 3, 4
_LEAF_KEY_OFFSET = 1000

def sample_params(cfgs: list[FieldConfig], env_ids: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Draw one parameter row per environment; environment e uses cfgs[e % len(cfgs)]."""
    n = env_ids.numel()
    lo = torch.empty(n, NUM_PARAMS, dtype=torch.float64)
    hi = torch.empty(n, NUM_PARAMS, dtype=torch.float64)
    table = torch.tensor([c.ranges() for c in cfgs], dtype=torch.float64)  # (C, P, 2)
    which = (env_ids.cpu() % len(cfgs)).long()
    lo[:] = table[which, :, 0]
    hi[:] = table[which, :, 1]
    u = torch.rand(n, NUM_PARAMS, generator=generator, dtype=torch.float64)
    params = lo + u * (hi - lo)
    bound = torch.tensor([c.max_curvature or math.inf for c in cfgs], dtype=torch.float64)[which]
    frequency_sq = params[:, FREQUENCY] ** 2
    params[:, AMPLITUDE] = torch.where(
        params[:, AMPLITUDE] * frequency_sq > bound, bound / frequency_sq.clamp_min(1e-12), params[:, AMPLITUDE]
    )
    # a whole number of leaves, each count equally likely
    params[:, LEAVES] = (lo[:, LEAVES] + u[:, LEAVES] * (hi[:, LEAVES] - lo[:, LEAVES] + 1)).floor().clamp(
        max=hi[:, LEAVES]
    )
    params[:, ROWS_PER_SIDE] = params[:, ROWS_PER_SIDE].round()
    return params


def sample_seeds(cfgs: list[FieldConfig], env_ids: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    seeds = torch.randint(0, 2**62, (env_ids.numel(),), generator=generator, dtype=torch.int64)
    for k, c in enumerate(cfgs):
        if c.seed is not None:
            seeds[(env_ids.cpu() % len(cfgs)) == k] = int(c.seed)
    return seeds


# ----------------------------------------------------------------------------------------------
# The row's shape: the corridor's centre line c(x), its slope, and a robot's offset from it
# ----------------------------------------------------------------------------------------------
# Every row is a copy of c(x) (module docstring), and this is its one definition: everything that
# needs the centre line, its tangent or an offset from it calls these (the compiled kernels call
# `centre_line` below, the same expression). A field that is not one sinusoid (the whole-field
# issue) adds its shape here: a params column naming it, and centre_y / centre_slope and
# `centre_line` choosing by it. Each function keeps today's operation order, so results stay
# bit-identical, and computes in the library its input comes from (PyTorch, NumPy or math).


def _library(phase):
    """torch for tensors, NumPy for arrays and NumPy scalars, math for plain numbers."""
    if isinstance(phase, torch.Tensor):
        return torch
    return np if isinstance(phase, np.ndarray | np.generic) else math


def sinusoid_centre(amplitude, frequency, x):
    """m, c(x) = A sin(f x) of a field given by its numbers (a FieldConfig's, one params row's)."""
    phase = frequency * x
    return amplitude * _library(phase).sin(phase)


def sinusoid_slope(amplitude, frequency, x):
    """dc/dx of `sinusoid_centre` at x: tan of the row's heading there."""
    phase = frequency * x
    return amplitude * frequency * _library(phase).cos(phase)


def sinusoid_curvature(amplitude, frequency, x):
    """1/m, signed curvature of `sinusoid_centre` at x (> 0: the row turns left)."""
    phase = frequency * x
    slope = sinusoid_slope(amplitude, frequency, x)
    return -amplitude * frequency**2 * _library(phase).sin(phase) / (1 + slope**2) ** 1.5


def _per_field(params, column: int, x):
    """Column `column` of params (N, NUM_PARAMS), shaped to broadcast against x (N, ...): field n's
    value for every x[n, ...]."""
    value = params[:, column]
    return value.reshape(value.shape + (1,) * (np.ndim(x) - 1))


def centre_y(params, x):
    """(N, ...) m, each field's centre line c(x) at x (N, ...); tensors or NumPy arrays."""
    return sinusoid_centre(_per_field(params, AMPLITUDE, x), _per_field(params, FREQUENCY, x), x)


def centre_slope(params, x):
    """(N, ...) dc/dx of each field's rows (every row is its centre line, shifted) at x (N, ...)."""
    return sinusoid_slope(_per_field(params, AMPLITUDE, x), _per_field(params, FREQUENCY, x), x)


def lateral_offset(params, x, y):
    """(N, ...) m, how far left of its field's centre line a point (x, y) lies, in world y."""
    return y - centre_y(params, x)


# ----------------------------------------------------------------------------------------------
# One plant, as a scalar function for compiled kernels
# ----------------------------------------------------------------------------------------------


@njit
def field_key(seed):
    return combine(lowbias32(seed & 0xFFFFFFFF), seed >> 32)


@njit
def plant_key(fkey, row, index):
    return combine(combine(fkey, row), index)


@njit
def centre_line(amplitude, frequency, x):
    """`sinusoid_centre` for compiled kernels (one number): keep the two the same expression."""
    return amplitude * math.sin(frequency * x)


@njit
def plant_at(p, fkey, row, index):
    """(present, x, y, radius, height) of plant `index` of row `row`; p is one parameter row."""
    key = plant_key(fkey, row, index)
    x_nominal = index * p[PLANT_SPACING]
    present = (x_nominal >= 0.0) and (x_nominal <= p[ROW_LENGTH]) and (uniform(key, _S_GAP) >= p[GAP_PROB])
    x = x_nominal + (2.0 * uniform(key, _S_JX) - 1.0) * p[JITTER]
    y = (
        (row + 0.5) * p[ROW_SPACING]
        + centre_line(p[AMPLITUDE], p[FREQUENCY], x)
        + (2.0 * uniform(key, _S_JY) - 1.0) * p[JITTER]
    )
    radius = p[RADIUS_MIN] + uniform(key, _S_RADIUS) * (p[RADIUS_MAX] - p[RADIUS_MIN])
    height = p[HEIGHT_MIN] + uniform(key, _S_HEIGHT) * (p[HEIGHT_MAX] - p[HEIGHT_MIN])
    return present, x, y, radius, height


@njit
def leaf_at(p, fkey, row, index, leaf, radius, height):
    """(azimuth, base height, reach, droop, width) of one leaf of a plant.

    The leaf is a vertical planar quad over the 2-D segment from the stalk surface at `azimuth` to
    `reach` beyond it; its lower edge falls linearly from `base` to `base - droop`, its upper edge
    lies `width` above that. The base is kept below the stalk top."""
    key = combine(plant_key(fkey, row, index), _LEAF_KEY_OFFSET + leaf)
    azimuth = 2.0 * math.pi * uniform(key, _S_LEAF_AZIMUTH)
    width = p[LEAF_WIDTH_MIN] + uniform(key, _S_LEAF_WIDTH) * (p[LEAF_WIDTH_MAX] - p[LEAF_WIDTH_MIN])
    top = min(p[LEAF_HEIGHT_MAX], height - width)
    base = p[LEAF_HEIGHT_MIN] + uniform(key, _S_LEAF_HEIGHT) * max(top - p[LEAF_HEIGHT_MIN], 0.0)
    reach = p[LEAF_REACH_MIN] + uniform(key, _S_LEAF_REACH) * (p[LEAF_REACH_MAX] - p[LEAF_REACH_MIN])
    droop = uniform(key, _S_LEAF_DROOP) * p[LEAF_DROOP_MAX]
    return azimuth, base, reach, droop, width


def max_plant_extent(cfgs: list[FieldConfig]) -> float:
    """Largest horizontal distance from a plant's nominal position to any of its geometry (m)."""
    return max(
        c.max_value("jitter")
        + c.max_value("radius_max")
        + (c.max_value("leaf_reach_max") if c.max_value("leaves_per_plant") > 0 else 0.0)
        for c in cfgs
    )


# ----------------------------------------------------------------------------------------------
# Batched plants, as PyTorch tensors (any device): the CUDA caster and collision tests use these
# ----------------------------------------------------------------------------------------------


def torch_field_key(seeds: torch.Tensor) -> torch.Tensor:
    return torch_combine(torch_lowbias32(seeds & 0xFFFFFFFF), seeds >> 32)


def torch_plants(params: torch.Tensor, seeds: torch.Tensor, rows: torch.Tensor, index: torch.Tensor) -> dict:
    """Plants `index` (N, R, K) of rows `rows` (N, R) of each environment's field (N = envs).

    Returns float64 tensors x, y, radius, height (N, R, K), a bool `present`, and the int64 plant
    keys for `torch_leaves`. Bit-identical to `plant_at`."""
    p = params.view(params.shape[0], NUM_PARAMS, 1, 1)
    rows_b = rows.unsqueeze(-1)
    fkey = torch_field_key(seeds).view(-1, 1, 1)
    key = torch_combine(torch_combine(fkey, rows_b), index)
    x_nominal = index.double() * p[:, PLANT_SPACING]
    present = (x_nominal >= 0) & (x_nominal <= p[:, ROW_LENGTH]) & (torch_uniform(key, _S_GAP) >= p[:, GAP_PROB])
    x = x_nominal + (2.0 * torch_uniform(key, _S_JX) - 1.0) * p[:, JITTER]
    y = (
        (rows_b.double() + 0.5) * p[:, ROW_SPACING]
        + centre_y(params, x)
        + (2.0 * torch_uniform(key, _S_JY) - 1.0) * p[:, JITTER]
    )
    radius = p[:, RADIUS_MIN] + torch_uniform(key, _S_RADIUS) * (p[:, RADIUS_MAX] - p[:, RADIUS_MIN])
    height = p[:, HEIGHT_MIN] + torch_uniform(key, _S_HEIGHT) * (p[:, HEIGHT_MAX] - p[:, HEIGHT_MIN])
    return {"present": present, "x": x, "y": y, "radius": radius, "height": height, "key": key}


def torch_leaves(params: torch.Tensor, plants: dict, max_leaves: int) -> dict:
    """Leaves of `plants` (from `torch_plants`), shape (..., max_leaves); `present` masks leaves past
    each field's leaf count. Bit-identical to `leaf_at`."""
    shape = plants["x"].shape
    p = params.view(shape[0], NUM_PARAMS, *([1] * len(shape)))
    leaf = torch.arange(max_leaves, device=params.device)
    key = torch_combine(plants["key"].unsqueeze(-1), _LEAF_KEY_OFFSET + leaf)
    height = plants["height"].unsqueeze(-1)
    radius = plants["radius"].unsqueeze(-1)
    azimuth = 2.0 * math.pi * torch_uniform(key, _S_LEAF_AZIMUTH)
    width = p[:, LEAF_WIDTH_MIN] + torch_uniform(key, _S_LEAF_WIDTH) * (p[:, LEAF_WIDTH_MAX] - p[:, LEAF_WIDTH_MIN])
    top = torch.minimum(p[:, LEAF_HEIGHT_MAX].expand_as(width), height - width)
    base = p[:, LEAF_HEIGHT_MIN] + torch_uniform(key, _S_LEAF_HEIGHT) * (top - p[:, LEAF_HEIGHT_MIN]).clamp_min(0.0)
    reach = p[:, LEAF_REACH_MIN] + torch_uniform(key, _S_LEAF_REACH) * (p[:, LEAF_REACH_MAX] - p[:, LEAF_REACH_MIN])
    droop = torch_uniform(key, _S_LEAF_DROOP) * p[:, LEAF_DROOP_MAX]
    present = plants["present"].unsqueeze(-1) & (leaf < p[:, LEAVES])
    cos_a, sin_a = torch.cos(azimuth), torch.sin(azimuth)
    x0 = plants["x"].unsqueeze(-1) + radius * cos_a
    y0 = plants["y"].unsqueeze(-1) + radius * sin_a
    return {
        "present": present,
        "x0": x0,
        "y0": y0,
        "x1": x0 + reach * cos_a,
        "y1": y0 + reach * sin_a,
        "base": base,
        "droop": droop,
        "width": width,
    }


def leaf_corners(leaves: dict) -> torch.Tensor:
    """World-frame corners (..., 4, 3) of leaf quads: base-low, base-high, tip-high, tip-low."""
    z_base, z_tip = leaves["base"], leaves["base"] - leaves["droop"]
    w = leaves["width"]
    corners = [
        (leaves["x0"], leaves["y0"], z_base),
        (leaves["x0"], leaves["y0"], z_base + w),
        (leaves["x1"], leaves["y1"], z_tip + w),
        (leaves["x1"], leaves["y1"], z_tip),
    ]
    return torch.stack([torch.stack(c, dim=-1) for c in corners], dim=-2)


def plants_in_box(params: torch.Tensor, seeds: torch.Tensor, x_lo: float, x_hi: float) -> dict:
    """Every plant (and leaf) of environment 0's field with nominal x in [x_lo, x_hi]: for tools
    and tests that want the geometry itself. Returns flat tensors for present plants only."""
    p = params[:1]
    spacing = float(p[0, PLANT_SPACING])
    n = int(p[0, ROWS_PER_SIDE])
    i0, i1 = math.floor(x_lo / spacing), math.ceil(x_hi / spacing)
    index = torch.arange(i0, i1 + 1, dtype=torch.int64).view(1, 1, -1).expand(1, 2 * n, -1)
    rows = torch.arange(-n, n, dtype=torch.int64).view(1, -1)
    plants = torch_plants(p, seeds[:1], rows, index)
    leaves = torch_leaves(p, plants, int(p[0, LEAVES]))
    mask = plants["present"][0]
    return {
        "x": plants["x"][0][mask],
        "y": plants["y"][0][mask],
        "radius": plants["radius"][0][mask],
        "height": plants["height"][0][mask],
        "leaf_corners": leaf_corners(leaves)[0][leaves["present"][0]],
    }
