"""Row map phi (SPEC.md "Row map"): hand-built point clouds in the sensor frame -> 30 x 30 maps.

Conventions checked here: i is the forward (x) index, j the left (y) index, H = 4 height levels in
z in [-0.2, 0.2) relative to the sensor, o[i, j] = occupied levels / H, and the cell of a point is
floor((x - x0) / delta) computed in float32 -- the same in NumPy, PyTorch and the Numba kernels.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from croprl.rowmap import RowMapConfig, row_map
from croprl.sim import field as F
from croprl.sim.lidar import Lidar
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig

CFG = RowMapConfig()


def cloud(*points) -> np.ndarray:
    return np.asarray(points, dtype=np.float32).reshape(-1, 3)


def reference_map(points: np.ndarray, cfg: RowMapConfig = CFG) -> np.ndarray:
    """An independent, loop-based phi: SPEC's float32 formula, one point at a time."""
    x0, y0, z0, delta = (np.float32(v) for v in (cfg.x_min, cfg.y_min, cfg.z_min, cfg.voxel_size))
    occupied = set()
    for x, y, z in np.asarray(points, dtype=np.float32):
        if np.isnan(x) or np.isnan(y) or np.isnan(z):
            continue
        i, j, k = (int(np.floor(np.float32(c - o) / delta)) for c, o in ((x, x0), (y, y0), (z, z0)))
        if 0 <= i < cfg.cells_x and 0 <= j < cfg.cells_y and 0 <= k < cfg.levels:
            occupied.add((i, j, k))
    out = np.zeros(cfg.shape, dtype=np.float32)
    for i, j, _ in occupied:
        out[i, j] += np.float32(1.0 / cfg.levels)
    return out


def border_cloud() -> np.ndarray:
    """Points exactly on cell borders: x = 0.1 i, y = -1.5 + 0.1 j, z on the level borders."""
    xs = np.float32(0.1) * np.arange(0, 31, dtype=np.float32)
    ys = (-1.5 + 0.1 * np.arange(0, 31)).astype(np.float32)
    zs = np.array([-0.2, -0.1, 0.0, 0.1, 0.2], dtype=np.float32)
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)
    return grid.reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# Occupancy values
# ---------------------------------------------------------------------------------------------


def test_all_four_levels_of_one_cell_give_one():
    """A point in each of the 4 height levels of cell (10, 15) fills it: o = 4/4; every other cell is 0."""
    pts = cloud([1.05, 0.05, -0.15], [1.05, 0.05, -0.05], [1.05, 0.05, 0.05], [1.05, 0.05, 0.15])
    o = row_map(pts)
    assert o.shape == (30, 30) and o.dtype == np.float32
    assert o[10, 15] == 1.0
    assert o.sum() == 1.0


def test_one_level_gives_a_quarter_and_repeats_do_not_count_twice():
    """Several points in the same voxel count once: one occupied level is 1/4, whatever the point count."""
    pts = cloud([2.55, -1.25, 0.01], [2.52, -1.21, 0.03], [2.59, -1.29, 0.09])
    o = row_map(pts)
    assert o[25, 2] == 0.25
    assert o.sum() == 0.25


def test_x_is_the_first_index_and_y_the_second():
    """i counts forward (x), j counts to the left (y): a point 0.25 m ahead and 1.45 m left is cell (2, 29)."""
    o = row_map(cloud([0.25, 1.45, 0.0]))
    assert o[2, 29] == 0.25 and o.sum() == 0.25


def test_values_are_multiples_of_a_quarter():
    """o takes values in {0, 0.25, 0.5, 0.75, 1} only (SPEC.md)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.5, -2.0, -0.3], [3.5, 2.0, 0.3], size=(5000, 3)).astype(np.float32)
    o = row_map(pts)
    assert set(np.unique(o).tolist()) <= {0.0, 0.25, 0.5, 0.75, 1.0}
    np.testing.assert_array_equal(o, reference_map(pts))


# ---------------------------------------------------------------------------------------------
# Borders, NaN, region of interest
# ---------------------------------------------------------------------------------------------


def test_points_on_cell_borders_land_where_the_float32_formula_says():
    """Border points go to floor((x - x0)/delta) evaluated in float32 (not to the 'decimal' cell).

    Computing in float64, or multiplying by 1/delta, would put some of these points in the
    neighbouring cell: the simulator and the robot must agree to the last bit."""
    pts = border_cloud()
    x0, y0, z0, delta = np.float32(0.0), np.float32(-1.5), np.float32(-0.2), np.float32(0.1)
    i = np.floor((pts[:, 0] - x0) / delta).astype(int)
    j = np.floor((pts[:, 1] - y0) / delta).astype(int)
    k = np.floor((pts[:, 2] - z0) / delta).astype(int)
    inside = (i >= 0) & (i < 30) & (j >= 0) & (j < 30) & (k >= 0) & (k < 4)
    expected = np.zeros((30, 30, 4), dtype=bool)
    expected[i[inside], j[inside], k[inside]] = True
    o = row_map(pts)
    np.testing.assert_array_equal(o, expected.sum(-1).astype(np.float32) / 4)
    # the test is not vacuous: in float64 many of these points would land in the neighbouring cell,
    # and some (e.g. y = -1.2) are not even in the cell decimal arithmetic suggests
    j64 = np.floor((pts[:, 1].astype(np.float64) + 1.5) / 0.1)
    assert (j != j64).any()
    assert (j != np.round((pts[:, 1].astype(np.float64) + 1.5) / 0.1)).any()
    # z = 0.2 is the band's open upper end: a point there is dropped, not put in a 5th level
    assert row_map(cloud([1.05, 0.05, 0.2])).sum() == 0.0


def test_nan_points_are_ignored():
    """Misses are NaN rows (and a NaN in any coordinate voids the point); they occupy nothing."""
    pts = cloud([np.nan, np.nan, np.nan], [1.05, np.nan, 0.0], [1.05, 0.05, np.nan], [0.55, 0.05, 0.0])
    o = row_map(pts)
    assert o[5, 15] == 0.25 and o.sum() == 0.25
    assert row_map(torch.from_numpy(pts)).sum().item() == 0.25


@pytest.mark.parametrize(
    "point",
    [
        (-0.01, 0.0, 0.0),  # behind the sensor
        (3.0, 0.0, 0.0),  # x0 + 3.0 is excluded
        (3.05, 0.0, 0.0),
        (1.0, 1.5, 0.0),  # y0 + 3.0 is excluded
        (1.0, 1.55, 0.0),
        (1.0, -1.51, 0.0),
        (1.0, 0.0, -0.21),  # below the band
        (1.0, 0.0, 0.2),  # the band is [-0.2, 0.2)
        (1.0, 0.0, 0.25),
        (1e30, 0.0, 0.0),  # absurd values do not wrap around into the map
        (-np.inf, 0.0, 0.0),
    ],
)
def test_points_outside_the_roi_or_band_are_dropped(point):
    """Points outside x in [0, 3), y in [-1.5, 1.5), z in [-0.2, 0.2) leave the map empty."""
    assert row_map(cloud(point)).sum() == 0.0
    assert row_map(torch.tensor([point], dtype=torch.float32)).sum().item() == 0.0


def test_the_roi_edges_that_are_inside():
    """The ROI's lower edges are closed: (0, -1.5, -0.2) is in cell (0, 0), level 0."""
    o = row_map(cloud([0.0, -1.5, -0.2]))
    assert o[0, 0] == 0.25 and o.sum() == 0.25


def test_a_centred_roi_config():
    """x_min = -1.5 centres the window on the sensor: a point just behind the sensor is then cell 14."""
    cfg = RowMapConfig(x_min=-1.5)
    o = row_map(cloud([-0.05, 0.05, 0.0]), cfg)
    assert o[14, 15] == 0.25 and o.sum() == 0.25


# ---------------------------------------------------------------------------------------------
# NumPy, PyTorch and Numba agree; shapes
# ---------------------------------------------------------------------------------------------


def test_numpy_and_torch_give_identical_maps():
    """The same cloud (random points, border points, NaN) gives the same map as NumPy or PyTorch input,
    including float64 input (converted to float32 first in both)."""
    rng = np.random.default_rng(1)
    random_pts = rng.uniform([-0.5, -2.0, -0.3], [3.5, 2.0, 0.3], size=(3, 7200, 3))
    border = border_cloud()[:7200]
    pts = random_pts.copy()
    pts[0, : len(border)] = border
    pts[1, ::17] = np.nan
    for dtype in (np.float32, np.float64):
        batch = pts.astype(dtype)
        o_np = row_map(batch)
        o_t = row_map(torch.from_numpy(batch))
        assert isinstance(o_t, torch.Tensor) and o_t.dtype == torch.float32
        np.testing.assert_array_equal(o_np, o_t.numpy())
    np.testing.assert_array_equal(row_map(pts[0].astype(np.float32)), reference_map(pts[0]))


def test_shapes_single_and_batched():
    """A (7200, 3) scan gives (30, 30); a batch (B, 7200, 3) gives (B, 30, 30), in NumPy and PyTorch."""
    assert row_map(np.zeros((7200, 3), np.float32)).shape == (30, 30)
    assert row_map(np.zeros((5, 7200, 3), np.float32)).shape == (5, 30, 30)
    assert row_map(np.zeros((2, 3, 7200, 3), np.float32)).shape == (2, 3, 30, 30)
    assert tuple(row_map(torch.zeros(7200, 3)).shape) == (30, 30)
    assert tuple(row_map(torch.zeros(5, 7200, 3)).shape) == (5, 30, 30)


def test_batch_members_are_independent():
    """Each cloud of a batch gets its own map: no occupancy leaks between batch members."""
    a = cloud([1.05, 0.05, 0.0])
    b = cloud([2.05, -0.05, 0.0])
    both = row_map(np.stack([a, b]))
    np.testing.assert_array_equal(both[0], row_map(a))
    np.testing.assert_array_equal(both[1], row_map(b))


def test_bad_point_arrays_raise():
    """Wrong trailing dimension or integer points are errors, not silent garbage."""
    with pytest.raises(ValueError, match="shape"):
        row_map(np.zeros((10, 2), np.float32))
    with pytest.raises(ValueError, match="floating"):
        row_map(np.zeros((10, 3), np.int32))
    with pytest.raises(ValueError, match="shape"):
        row_map(torch.zeros(10, 4))


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "plain"])
def test_per_point_phi_matches_row_map_on_border_points(compiled):
    """The per-point path a caster's kernel uses (accumulate_point, then occupancy_from_bits) puts each
    border point in the same voxel as row_map and gives the same map: compiled as the simulator
    compiles it, and as the plain Python rowmap.py holds."""
    if compiled:
        from croprl.sim.lidar.kernels import accumulate_point, occupancy_from_bits
    else:
        from croprl.rowmap import accumulate_point, occupancy_from_bits
    pts = border_cloud()
    bits = np.zeros(CFG.cells_x * CFG.cells_y, dtype=np.int64)
    constants = CFG.float32_constants()
    for x, y, z in pts:
        accumulate_point(
            bits, np.float32(x), np.float32(y), np.float32(z), constants, CFG.cells_x, CFG.cells_y, CFG.levels
        )
    accumulate_point(bits, np.float32(np.nan), np.float32(0), np.float32(0), constants, 30, 30, 4)
    maps = np.empty(CFG.shape, dtype=np.float32)
    occupancy_from_bits(bits, CFG.levels, maps)
    np.testing.assert_array_equal(maps, row_map(pts))


def test_lidar_maps_equal_row_map_of_its_points():
    """Lidar.update(points=True, row_map=cfg) bins inside the Numba kernel; phi of the returned points
    must give exactly the same maps (noise, dropout and leaves on: the default world)."""
    lidar = Lidar(LidarConfig())
    n = 4
    params = F.sample_params([FieldConfig()], torch.arange(n), torch.Generator().manual_seed(3))
    seeds = torch.tensor([11, 22, 33, 44])
    poses = torch.tensor(
        [[5.0, 0.0, 0.0], [12.3, 0.05, 0.1], [40.0, -0.08, -0.15], [0.2, 0.0, 0.05]], dtype=torch.float64
    )
    keys = torch.tensor([1, 2, 3, 4])
    for cfg in (CFG, RowMapConfig(x_min=-1.5)):
        points, maps = lidar.update(params, seeds, poses, keys, row_map=cfg, points=True)
        assert points.shape == (n, 7200, 3) and maps.shape == (n, 30, 30)
        assert maps.sum() > 0
        np.testing.assert_array_equal(row_map(points.numpy(), cfg), maps.numpy())
        torch.testing.assert_close(row_map(points, cfg), maps, rtol=0, atol=0)


# ---------------------------------------------------------------------------------------------
# A row map in units of the row spacing
# ---------------------------------------------------------------------------------------------

PER_SPACING = RowMapConfig(spacing_reference=0.70)


def row_cloud(row_spacing: float) -> np.ndarray:
    """Straight rows 0.5 and 1.5 row spacings to each side of the sensor, a point every 5 cm of them,
    at four heights."""
    xs = np.arange(0.025, 3.0, 0.05)
    ys = row_spacing * np.array([-1.5, -0.5, 0.5, 1.5])
    zs = np.array([-0.15, -0.05, 0.05, 0.15])
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


def test_at_its_reference_spacing_the_map_is_the_papers():
    """At spacing_reference the lateral cells are delta wide: the very map of the paper's fixed
    cells, border points included, in NumPy and PyTorch."""
    pts = border_cloud()
    np.testing.assert_array_equal(row_map(pts, PER_SPACING, 0.70), row_map(pts))
    assert torch.equal(row_map(torch.from_numpy(pts), PER_SPACING, torch.tensor(0.70)), row_map(torch.from_numpy(pts)))


def test_rows_fall_in_the_same_cells_at_every_row_spacing():
    """Corn at 0.90 m and vegetables at 0.55 m: in the paper's fixed cells their rows are in other
    columns; in units of the row spacing the same ones (those of the 0.70 m rows)."""
    columns = {}
    for spacing in (0.55, 0.70, 0.90):
        fixed = row_map(row_cloud(spacing)).sum(axis=0) > 0
        scaled = row_map(row_cloud(spacing), PER_SPACING, spacing).sum(axis=0) > 0
        columns[spacing] = (np.flatnonzero(fixed).tolist(), np.flatnonzero(scaled).tolist())
    assert columns[0.70][1] == columns[0.70][0] == [4, 11, 18, 25]
    assert columns[0.55][1] == columns[0.90][1] == [4, 11, 18, 25]
    assert columns[0.55][0] != columns[0.70][0] and columns[0.90][0] != columns[0.70][0]


def test_a_batch_reads_one_row_spacing_per_cloud():
    """Each cloud of a batch is mapped at its own field's spacing, and the kernel's per-point path
    (one row of float32_constants per scan) gives the same maps."""
    from croprl.sim.lidar.kernels import accumulate_point, occupancy_from_bits

    spacings = np.array([0.55, 0.70, 0.90])
    clouds = np.stack([row_cloud(s) for s in spacings])
    maps = row_map(clouds, PER_SPACING, spacings)
    for cloud_, spacing, mapped in zip(clouds, spacings, maps, strict=True):
        np.testing.assert_array_equal(mapped, row_map(cloud_, PER_SPACING, spacing))
    torch_maps = row_map(torch.from_numpy(clouds), PER_SPACING, torch.from_numpy(spacings))
    np.testing.assert_array_equal(torch_maps.numpy(), maps)
    constants = PER_SPACING.float32_constants(spacings)
    assert constants.shape == (3, 5) and constants.dtype == np.float32
    for cloud_, row, mapped in zip(clouds, constants, maps, strict=True):
        bits = np.zeros(900, dtype=np.int64)
        for x, y, z in cloud_:
            accumulate_point(bits, x, y, z, row, 30, 30, 4)
        out = np.empty((30, 30), dtype=np.float32)
        occupancy_from_bits(bits, 4, out)
        np.testing.assert_array_equal(out, mapped)


def test_the_papers_cells_read_no_row_spacing():
    """A fixed-cell map is the same whatever row spacing it is handed."""
    pts = row_cloud(0.9)
    np.testing.assert_array_equal(row_map(pts, CFG, 0.9), row_map(pts))


@pytest.mark.parametrize("spacing, message", [(None, "give the field's row spacing"), (0.0, "> 0"),
                                              (float("nan"), "> 0"), (np.array([0.7, 0.8]), "one per cloud")])
def test_a_map_in_units_of_the_row_spacing_needs_a_row_spacing(spacing, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        row_map(row_cloud(0.7), PER_SPACING, spacing)


@pytest.mark.parametrize("reference", [0.0, -0.7, float("nan"), True, "0.7"])
def test_a_spacing_reference_must_be_a_row_spacing(reference):
    with pytest.raises(ValueError, match="spacing_reference"):
        RowMapConfig(spacing_reference=reference)


# ---------------------------------------------------------------------------------------------
# Deployment and configuration
# ---------------------------------------------------------------------------------------------


def test_rowmap_imports_without_torch_or_numba():
    """The robot runtime has NumPy only: croprl.rowmap must import and work with torch and numba absent,
    and is plain Python (not even croprl's Numba fallback is imported)."""
    code = (
        "import sys; sys.modules['torch'] = None; sys.modules['numba'] = None; "
        "import croprl.rowmap as r, numpy as np; print(r.row_map(np.zeros((5, 3), np.float32)).shape); "
        "print('croprl._jit' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["(30,", "30)", "False"]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"voxel_size": 0.0}, "voxel_size"),
        ({"voxel_size": -0.1}, "voxel_size"),
        ({"x_length": 3.05}, "x_length"),
        ({"x_length": 0.0}, "x_length"),
        ({"y_length": 2.95}, "y_length"),
        ({"z_min": 0.2, "z_max": -0.2}, "z_max - z_min"),
        ({"z_max": 0.25}, "z_max - z_min"),
        ({"x_min": float("nan")}, "x_min"),
        ({"y_min": float("inf")}, "y_min"),
    ],
)
def test_invalid_row_map_config_raises_naming_the_field(kwargs, name):
    """A config that cannot describe a whole grid of cubic voxels is refused, and the error says which field."""
    with pytest.raises(ValueError, match=re.escape(name)):
        RowMapConfig(**kwargs)


def test_config_shape_and_levels():
    """The default config is SPEC's 30 x 30 x 4 grid; a 0.2 m voxel halves it."""
    assert CFG.shape == (30, 30) and CFG.levels == 4
    coarse = RowMapConfig(voxel_size=0.2)
    assert coarse.shape == (15, 15) and coarse.levels == 2
