"""The paper's downsampling phi: a LiDAR scan becomes a 30 x 30 row map.

psi(p) = (floor((x - x0)/delta), floor((y - y0)/delta), floor((z - z0)/delta)) on sensor-frame points;
o[i, j] = (number of occupied height levels k of column (i, j)) / H, i forward, j to the left.
Points outside the region of interest or the height band, and NaN points, are ignored.

Beyond the paper, a row map can be drawn in units of the field's row spacing (`spacing_reference`):
at row spacing s its lateral cells, and the region's y extent with them, are s / spacing_reference
times as wide, so the rows fall in the same cells of every field and one policy need not learn each
spacing's picture apart. Forward and height cells stay delta: the robot's speed, lag and the bends
ahead are in metres. Such a map needs the row spacing wherever it is made (the simulator's field,
the robot's farm setting).

This module is the one place phi is defined, for the simulator and the deployed robot alike:
`cell_coordinates` decides the cell of a point in float32, `accumulate_point` and `occupancy_from_bits`
are phi one point, then one scan, at a time for a caster's kernel, and `row_map` applies the same
arithmetic to NumPy arrays or PyTorch tensors. All of it is plain Python: the module imports without
PyTorch and without Numba (the robot runtime has NumPy and onnxruntime only), and the simulator
compiles the scalar functions into its kernels itself (`croprl.sim.lidar.kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from croprl.config_spec import check_fields, number, refuse, setting

# A row map's voxels: every scan allocates one occupancy flag per voxel (the paper's map has 3600),
# and a caster keeps a cell's levels as the bits of one 64-bit word
MAX_VOXELS = 2**20
MAX_LEVELS = 63


@dataclass(frozen=True)
class RowMapConfig:
    voxel_size: float = setting(0.1, number(above=0.0))  # m, delta (cubic voxels)
    x_min: float = setting(0.0, number())  # m, x0: the ROI starts at the sensor and looks 3 m ahead
    y_min: float = setting(-1.5, number())  # m, y0: 1.5 m to each side
    x_length: float = setting(3.0, number(above=0.0))  # m, ROI extent forward (a whole number of voxels)
    y_length: float = setting(3.0, number(above=0.0))  # m, ROI extent sideways (a whole number of voxels)
    z_min: float = setting(-0.2, number())  # m, height band relative to the sensor
    z_max: float = setting(0.2, number())  # m
    # m; None: the paper's fixed cells. A row spacing: the map in units of the field's (module docstring)
    spacing_reference: float | None = setting(None, number(above=0.0, optional=True))

    def __post_init__(self):
        check_fields(self)
        delta = self.voxel_size
        # in floats: a voxel too small for the region overflows any int, and is what this refuses
        grid = (self.x_length / delta, self.y_length / delta, (self.z_max - self.z_min) / delta)
        voxels = grid[0] * grid[1] * grid[2]
        if self.z_max > self.z_min and not voxels <= MAX_VOXELS:
            smallest = (self.x_length * self.y_length * (self.z_max - self.z_min) / MAX_VOXELS) ** (1 / 3)
            refuse(
                self,
                "voxel_size",
                f"{delta:g} m makes a {grid[0]:.0f} x {grid[1]:.0f} x {grid[2]:.0f} grid, {voxels:.3g} voxels "
                f"({voxels / 1e9:.3g} GB of occupancy per scan); at most {MAX_VOXELS} voxels: for this region "
                f"voxel_size >= {smallest:.3g} m",
            )
        for name, what, extent in (
            ("x_length", "", self.x_length),
            ("y_length", "", self.y_length),
            ("z_max", "- z_min ", self.z_max - self.z_min),
        ):
            cells = extent / delta
            if extent <= 0 or abs(cells - round(cells)) > 1e-6:
                problem = f"= {extent:g} m is not a whole number (> 0) of voxel_size = {delta:g} m cells"
                refuse(self, name, what + problem)
        if self.levels > MAX_LEVELS:
            refuse(self, "z_max", f"- z_min holds {self.levels} levels of voxel_size; at most {MAX_LEVELS}")

    @property
    def cells_x(self) -> int:
        return round(self.x_length / self.voxel_size)

    @property
    def cells_y(self) -> int:
        return round(self.y_length / self.voxel_size)

    @property
    def levels(self) -> int:
        """H, the number of height levels averaged into one cell."""
        return round((self.z_max - self.z_min) / self.voxel_size)

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells_x, self.cells_y

    @property
    def per_row_spacing(self) -> bool:
        """Whether the map is in units of the row spacing (and so needs it wherever it is made)."""
        return self.spacing_reference is not None

    def lateral_scale(self, row_spacing=None) -> np.ndarray:
        """s / spacing_reference (float64, the shape of `row_spacing`) for row spacings s, m; 1 for
        the paper's fixed cells, whatever is given. ValueError when a per-row-spacing map is not
        told its row spacing, or is told one that is not a finite spacing > 0."""
        if not self.per_row_spacing:
            return np.ones(np.shape(row_spacing) if row_spacing is not None else ())
        if row_spacing is None:
            raise ValueError(
                f"this row map is in units of the row spacing (spacing_reference {self.spacing_reference:g} m): "
                "give the field's row spacing"
            )
        spacing = np.asarray(row_spacing, dtype=np.float64)
        if not (np.isfinite(spacing).all() and (spacing > 0).all()):
            raise ValueError(f"row spacing must be a finite distance > 0 in m, got {row_spacing!r}")
        return spacing / self.spacing_reference

    def lateral_extent(self, row_spacing=None) -> tuple[float, float]:
        """(y_lo, y_hi), m: the region's sideways extent at row spacing `row_spacing` (for a batch, the
        widest of them)."""
        scale = float(np.max(self.lateral_scale(row_spacing)))
        return self.y_min * scale, (self.y_min + self.y_length) * scale

    def float32_constants(self, row_spacing=None) -> np.ndarray:
        """(x0, y0, z0, delta, lateral delta) as float32: the exact numbers every implementation
        computes with; (..., 5) for an array of row spacings (a map in units of the row spacing),
        (5,) otherwise."""
        scale = self.lateral_scale(row_spacing)
        constants = np.empty((*scale.shape, 5), dtype=np.float32)
        constants[..., 0], constants[..., 2], constants[..., 3] = self.x_min, self.z_min, self.voxel_size
        constants[..., 1], constants[..., 4] = self.y_min * scale, self.voxel_size * scale
        return constants


def cell_coordinates(x, y, z, x0, y0, z0, delta, lateral_delta):
    """Continuous voxel coordinates of a point; the voxel index is their floor (exact in any
    implementation). Every argument float32: scalars inside kernels, NumPy arrays or PyTorch tensors
    through `row_map`. Division, not multiplication by 1/delta, and float32 throughout: a point on a
    cell border lands in the same cell in every implementation."""
    return (x - x0) / delta, (y - y0) / lateral_delta, (z - z0) / delta


def accumulate_point(bits, x, y, z, constants, cells_x, cells_y, levels):
    """Set the occupancy bit of the voxel a float32 point falls in; NaN and out-of-ROI are no-ops.

    `bits` is an int64 array of cells_x * cells_y words, bit k for height level k; `constants` is
    one scan's `RowMapConfig.float32_constants()`. Scalar code, for a kernel that compiles it together
    with `cell_coordinates`."""
    u, v, w = cell_coordinates(x, y, z, constants[0], constants[1], constants[2], constants[3], constants[4])
    # floor(u) is in [0, n) exactly when u is, and then equals int(u); NaN fails every comparison
    if u >= 0 and u < cells_x and v >= 0 and v < cells_y and w >= 0 and w < levels:
        bits[int(u) * cells_y + int(v)] |= 1 << int(w)


def occupancy_from_bits(bits, levels, out):
    """The row map of a scan's `accumulate_point` words: out[i, j] (float32, (cells_x, cells_y)) =
    occupied levels of word i * cells_y + j / levels, divided in float32 as `row_map` divides."""
    cells_y = out.shape[1]
    for i in range(out.shape[0]):
        for j in range(cells_y):
            word = bits[i * cells_y + j]
            count = 0
            for level in range(levels):
                count += (word >> level) & 1
            out[i, j] = np.float32(count) / np.float32(levels)


def _is_torch(points) -> bool:
    return type(points).__module__.startswith("torch")


def row_map(points, config: RowMapConfig = RowMapConfig(), row_spacing=None):
    """Row maps of point clouds: (..., P, 3) float points (sensor frame) -> (..., cells_x, cells_y).

    NumPy in, NumPy float32 out; PyTorch in, PyTorch float32 out on the same device. `row_spacing`,
    m (a number, or one per cloud of the batch shape): the field's, for a map in units of it."""
    if _is_torch(points):
        return _row_map_torch(points, config, row_spacing)
    points = np.asarray(points)
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"row_map expects points of shape (..., P, 3), got {points.shape}")
    if not np.issubdtype(points.dtype, np.floating):
        raise ValueError(f"row_map expects floating-point points, got dtype {points.dtype}")
    batch_shape = points.shape[:-2]
    flat = points.reshape(-1, points.shape[-2], 3).astype(np.float32, copy=False)
    constants = batch_constants(config, row_spacing, batch_shape)
    x0, y0, z0, delta, lateral = (constants[:, c : c + 1] for c in range(5))
    with np.errstate(invalid="ignore"):
        coordinates = cell_coordinates(flat[..., 0], flat[..., 1], flat[..., 2], x0, y0, z0, delta, lateral)
        i, j, k = (np.floor(c) for c in coordinates)
        valid = (i >= 0) & (i < config.cells_x) & (j >= 0) & (j < config.cells_y) & (k >= 0) & (k < config.levels)
    batch = np.broadcast_to(np.arange(flat.shape[0])[:, None], valid.shape)
    voxel = ((batch * config.cells_x + i) * config.cells_y + j) * config.levels + k
    occupied = np.zeros(flat.shape[0] * config.cells_x * config.cells_y * config.levels, dtype=bool)
    occupied[voxel[valid].astype(np.int64)] = True
    occupied = occupied.reshape(flat.shape[0], config.cells_x, config.cells_y, config.levels)
    maps = occupied.sum(axis=-1, dtype=np.float32) / np.float32(config.levels)
    return maps.reshape(*batch_shape, config.cells_x, config.cells_y)


def batch_constants(config: RowMapConfig, row_spacing, batch_shape) -> np.ndarray:
    """(clouds, 5) float32 constants, one row per cloud of a batch of `batch_shape`."""
    if row_spacing is not None and not config.per_row_spacing:
        row_spacing = None  # the paper's fixed cells read no row spacing
    if row_spacing is not None:
        row_spacing = np.asarray(row_spacing.detach().cpu() if _is_torch(row_spacing) else row_spacing, np.float64)
        if row_spacing.shape not in ((), tuple(batch_shape)):
            raise ValueError(
                f"row_spacing must be one number or one per cloud {tuple(batch_shape)}, got {row_spacing.shape}"
            )
        row_spacing = np.broadcast_to(row_spacing, tuple(batch_shape))
    constants = config.float32_constants(row_spacing)
    return np.broadcast_to(constants, (*batch_shape, 5)).reshape(-1, 5).copy()


def _row_map_torch(points, config: RowMapConfig, row_spacing):
    import torch

    if points.dim() < 2 or points.shape[-1] != 3:
        raise ValueError(f"row_map expects points of shape (..., P, 3), got {tuple(points.shape)}")
    if not points.is_floating_point():
        raise ValueError(f"row_map expects floating-point points, got dtype {points.dtype}")
    batch_shape = points.shape[:-2]
    flat = points.reshape(-1, points.shape[-2], 3).to(torch.float32)
    table = torch.as_tensor(batch_constants(config, row_spacing, batch_shape), device=points.device)
    x0, y0, z0, delta, lateral = (table[:, c : c + 1] for c in range(5))
    coordinates = cell_coordinates(flat[..., 0], flat[..., 1], flat[..., 2], x0, y0, z0, delta, lateral)
    i, j, k = (torch.floor(c) for c in coordinates)
    valid = (i >= 0) & (i < config.cells_x) & (j >= 0) & (j < config.cells_y) & (k >= 0) & (k < config.levels)
    batch = torch.arange(flat.shape[0], device=points.device)[:, None].expand_as(i)
    voxel = (
        (batch * config.cells_x + i.long().clamp(0, config.cells_x - 1)) * config.cells_y
        + j.long().clamp(0, config.cells_y - 1)
    ) * config.levels + k.long().clamp(0, config.levels - 1)
    occupied = torch.zeros(
        flat.shape[0] * config.cells_x * config.cells_y * config.levels, dtype=torch.bool, device=points.device
    )
    occupied[voxel[valid]] = True
    occupied = occupied.view(flat.shape[0], config.cells_x, config.cells_y, config.levels)
    maps = occupied.sum(dim=-1, dtype=torch.float32) / config.levels
    return maps.reshape(*batch_shape, config.cells_x, config.cells_y)
