"""The plantation (SPEC.md "Field"): a pure function of (parameters, seed), generated on demand.

Row j (j = -n .. n-1) runs at y = (j + 0.5) row_spacing + A sin(f x); plant i of a row stands near
x = i * plant_spacing for 0 <= x <= row_length. Nothing is stored, so a 1 km row costs no more than
a 10 m one, and the scalar Numba functions and the batched PyTorch ones must give the same plants.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from croprl.sim import field as F
from croprl.world.field import FieldConfig


def params_of(*cfgs: FieldConfig, seed: int = 0) -> torch.Tensor:
    """One parameter row per config (environment e uses cfgs[e])."""
    return F.sample_params(list(cfgs), torch.arange(len(cfgs)), torch.Generator().manual_seed(seed))


def plants(cfg: FieldConfig, seed: int, rows, index) -> dict:
    """Plants `index` of rows `rows` of one field, as (1, R, K) tensors."""
    rows_t = torch.as_tensor(list(rows), dtype=torch.int64).view(1, -1)
    index_t = torch.as_tensor(list(index), dtype=torch.int64).view(1, 1, -1).expand(1, rows_t.shape[1], -1)
    return F.torch_plants(params_of(cfg), torch.tensor([seed]), rows_t, index_t)


# ---------------------------------------------------------------------------------------------
# Determinism
# ---------------------------------------------------------------------------------------------


def test_same_seed_gives_identical_plants():
    """Two independent generations of the same field (same parameters, same seed) agree exactly."""
    cfg = FieldConfig()
    a = F.plants_in_box(params_of(cfg), torch.tensor([1234]), 0.0, 20.0)
    b = F.plants_in_box(params_of(cfg), torch.tensor([1234]), 0.0, 20.0)
    for name in ("x", "y", "radius", "height", "leaf_corners"):
        assert torch.equal(a[name], b[name]), name
    assert a["x"].numel() == 6 * 81  # 6 rows, plants at 0, 0.25, ..., 20 m


def test_a_window_is_the_same_plants_as_part_of_a_larger_window():
    """Plants do not depend on which other plants were asked for: a sub-window is a subset."""
    cfg = FieldConfig()
    small = plants(cfg, 99, range(-3, 3), range(100, 110))
    large = plants(cfg, 99, range(-3, 3), range(90, 130))
    for name in ("x", "y", "radius", "height", "present"):
        assert torch.equal(small[name], large[name][..., 10:20]), name


def test_different_seeds_give_different_plants():
    """Changing the seed moves every plant (jitter) and changes radii and heights."""
    cfg = FieldConfig()
    a = F.plants_in_box(params_of(cfg), torch.tensor([1]), 0.0, 10.0)
    b = F.plants_in_box(params_of(cfg), torch.tensor([2]), 0.0, 10.0)
    assert a["x"].shape == b["x"].shape
    for name in ("x", "y", "radius", "height"):
        assert (a[name] != b[name]).float().mean() > 0.95, name


def test_numba_scalar_plants_equal_batched_torch_plants():
    """`plant_at` / `leaf_at` (compiled kernels) and `torch_plants` / `torch_leaves` (batched, CUDA) give the
    same plants for any (row, index), negative indices and 62-bit seeds included.

    Hash-derived numbers must be bit-identical. Positions that pass through sin/cos are compared to
    1e-15 m: libm and PyTorch's vectorized trig may differ by one ulp on some CPUs."""
    cfgs = [FieldConfig(), FieldConfig(amplitude=0.0, gap_prob=0.3, leaves_per_plant=3)]
    params = params_of(*cfgs, seed=5)
    seeds = torch.tensor([2**61 + 12345, 7])
    rows = torch.arange(-3, 3).view(1, -1).expand(2, -1)
    index = torch.arange(-30, 420, 3).view(1, 1, -1).expand(2, 6, -1)
    batch = F.torch_plants(params, seeds, rows, index)
    leaves = F.torch_leaves(params, batch, 4)
    checked = 0
    for e in range(2):
        p, fkey = params[e].numpy(), F.field_key(int(seeds[e]))
        for r in range(6):
            for k in range(index.shape[-1]):
                row, i = int(rows[e, r]), int(index[e, r, k])
                present, x, y, radius, height = F.plant_at(p, fkey, row, i)
                assert present == bool(batch["present"][e, r, k])
                assert (x, radius, height) == tuple(float(batch[n][e, r, k]) for n in ("x", "radius", "height"))
                assert abs(y - float(batch["y"][e, r, k])) <= 1e-15
                for leaf in range(4):
                    azimuth, base, reach, droop, width = F.leaf_at(p, fkey, row, i, leaf, radius, height)
                    got = tuple(float(leaves[n][e, r, k, leaf]) for n in ("base", "droop", "width"))
                    assert (base, droop, width) == got
                    assert bool(leaves["present"][e, r, k, leaf]) == (present and leaf < int(p[F.LEAVES]))
                    x1 = x + (radius + reach) * math.cos(azimuth)
                    y1 = y + (radius + reach) * math.sin(azimuth)
                    assert abs(x1 - float(leaves["x1"][e, r, k, leaf])) <= 1e-12
                    assert abs(y1 - float(leaves["y1"][e, r, k, leaf])) <= 1e-12
                checked += 1
    assert checked == 2 * 6 * 150


# ---------------------------------------------------------------------------------------------
# Layout
# ---------------------------------------------------------------------------------------------


def test_rows_sit_on_parallel_copies_of_the_centre_line():
    """With jitter 0 a plant of row j is exactly at x = i * spacing, y = (j + 0.5) row_spacing + A sin(f x)."""
    cfg = FieldConfig(jitter=0.0, amplitude=0.2, frequency=1.8, row_spacing=0.76, plant_spacing=0.2)
    p = plants(cfg, 3, range(-3, 3), range(0, 200))
    x = p["x"][0]
    rows = torch.arange(-3, 3, dtype=torch.float64).view(-1, 1)
    np.testing.assert_allclose(x, (torch.arange(200, dtype=torch.float64) * 0.2).expand(6, -1), rtol=0, atol=1e-12)
    expected_y = (rows + 0.5) * 0.76 + 0.2 * torch.sin(1.8 * x)
    np.testing.assert_allclose(p["y"][0], expected_y, rtol=0, atol=1e-12)
    # the robot's corridor is centred on c(x): rows -1 and 0 sit symmetrically about it
    centre = 0.2 * torch.sin(1.8 * x[0])
    np.testing.assert_allclose(p["y"][0, 3] - centre, 0.38, atol=1e-12)
    np.testing.assert_allclose(p["y"][0, 2] - centre, -0.38, atol=1e-12)


def test_jitter_stays_within_bounds():
    """Plants are jittered by U(-jitter, jitter) in x and y around the nominal position."""
    cfg = FieldConfig(jitter=0.02)
    p = plants(cfg, 8, range(-3, 3), range(0, 400))
    dx = p["x"][0] - torch.arange(400) * 0.25
    c = 0.2 * torch.sin(1.8 * p["x"][0])
    dy = p["y"][0] - (torch.arange(-3, 3).view(-1, 1) + 0.5) * 0.7 - c
    assert dx.abs().max() <= 0.02 and dy.abs().max() <= 0.02
    assert dx.abs().max() > 0.018 and dy.abs().max() > 0.018  # the whole range is used


def test_plants_exist_only_along_the_row():
    """A plant is present iff 0 <= i * plant_spacing <= row_length (no plants before x = 0 or past the end)."""
    cfg = FieldConfig(row_length=10.0)
    index = list(range(-5, 46))
    p = plants(cfg, 4, range(-3, 3), index)
    x_nominal = torch.tensor(index) * 0.25
    expected = ((x_nominal >= 0) & (x_nominal <= 10.0)).expand(6, -1)
    assert torch.equal(p["present"][0], expected)
    assert p["present"][0, :, index.index(40)].all()  # the plant at exactly x = row_length stands
    box = F.plants_in_box(params_of(cfg), torch.tensor([4]), -3.0, 13.0)
    assert box["x"].numel() == 6 * 41


def test_a_one_kilometre_row_is_generated_on_demand():
    """Plants near x = 1000 m (index 4000) exist without generating the 4000 before them; the row ends there."""
    cfg = FieldConfig(row_length=1000.0)
    p = plants(cfg, 5, range(-3, 3), range(3990, 4005))
    present = p["present"][0]
    assert present[:, :11].all() and not present[:, 11:].any()  # index 4000 is x = 1000 m exactly
    assert (p["x"][0, :, :11] - 997.5).abs().max() < 2.6
    box = F.plants_in_box(params_of(cfg), torch.tensor([5]), 995.0, 1005.0)
    assert box["x"].numel() == 6 * 21 and box["x"].min() > 994.9 and box["x"].max() < 1000.03
    # a 1 km field and a 100 m field share their plants where both have them
    short = plants(FieldConfig(row_length=100.0), 5, range(-3, 3), range(0, 50))
    long = plants(cfg, 5, range(-3, 3), range(0, 50))
    assert torch.equal(short["x"], long["x"]) and torch.equal(short["y"], long["y"])


def test_gap_prob_removes_about_that_fraction():
    """With gap_prob = 0.3 about 30 % of the plants are missing (12006 plants: 3 sigma is 1.3 %)."""
    cfg = FieldConfig(gap_prob=0.3, leaves_per_plant=0, row_length=500.0)
    p = plants(cfg, 6, range(-3, 3), range(0, 2001))
    missing = 1.0 - p["present"].double().mean().item()
    assert abs(missing - 0.3) < 0.02
    assert plants(FieldConfig(gap_prob=0.0), 6, range(-3, 3), range(0, 401))["present"].all()
    assert not plants(FieldConfig(gap_prob=1.0), 6, range(-3, 3), range(0, 401))["present"].any()


def test_stalk_radius_and_height_within_their_ranges():
    """Radius ~ U(r_min, r_max) and height ~ U(h_min, h_max), per plant."""
    p = plants(FieldConfig(), 7, range(-3, 3), range(0, 400))
    assert p["radius"].min() >= 0.010 and p["radius"].max() <= 0.020
    assert p["height"].min() >= 1.0 and p["height"].max() <= 2.0
    assert p["radius"].std() > 0.002 and p["height"].std() > 0.2


# ---------------------------------------------------------------------------------------------
# Leaves
# ---------------------------------------------------------------------------------------------


def test_leaves_count_reach_and_height():
    """Every present plant has leaves_per_plant leaves that start on its stalk surface, reach 0.10-0.35 m
    out, droop at most 0.15 m, are 2-5 cm tall, and start above 0.15 m and below the stalk top."""
    cfg = FieldConfig(leaves_per_plant=4, gap_prob=0.2)
    p = plants(cfg, 9, range(-3, 3), range(0, 200))
    lv = F.torch_leaves(params_of(cfg), p, 6)  # ask for more than the field has
    assert torch.equal(lv["present"].sum(-1), 4 * p["present"].long())
    ok = lv["present"]
    reach = torch.hypot(lv["x1"] - lv["x0"], lv["y1"] - lv["y0"])[ok]
    assert reach.min() >= 0.10 - 1e-12 and reach.max() <= 0.35 + 1e-12
    from_stalk = torch.hypot(lv["x0"] - p["x"][..., None], lv["y0"] - p["y"][..., None])
    np.testing.assert_allclose(from_stalk[ok], p["radius"][..., None].expand_as(from_stalk)[ok], atol=1e-12)
    base, droop, width = lv["base"][ok], lv["droop"][ok], lv["width"][ok]
    height = p["height"][..., None].expand_as(lv["base"])[ok]
    assert base.min() >= 0.15 and base.max() <= 1.2
    assert (base + width <= height).all()  # the leaf's upper edge stays below the stalk top
    assert droop.min() >= 0.0 and droop.max() <= 0.15
    assert width.min() >= 0.02 and width.max() <= 0.05
    # azimuths cover the circle
    azimuth = torch.atan2(lv["y1"] - lv["y0"], lv["x1"] - lv["x0"])[ok]
    assert azimuth.min() < -3.0 and azimuth.max() > 3.0


def test_leaves_below_a_short_stalk_top():
    """With stalks shorter than leaf_height_max, the leaf base is still kept below the stalk top."""
    cfg = FieldConfig(height_min=0.5, height_max=0.6, leaf_height_max=1.2)
    p = plants(cfg, 10, range(-3, 3), range(0, 200))
    lv = F.torch_leaves(params_of(cfg), p, 4)
    ok = lv["present"]
    top = p["height"][..., None].expand_as(lv["base"])[ok]
    assert (lv["base"][ok] + lv["width"][ok] <= top).all()


def test_bare_stalks_have_no_leaves():
    """leaves_per_plant = 0 is the bare-stalk field: plants_in_box returns no leaf corners."""
    box = F.plants_in_box(params_of(FieldConfig(leaves_per_plant=0)), torch.tensor([3]), 0.0, 5.0)
    assert box["leaf_corners"].shape == (0, 4, 3)
    box = F.plants_in_box(params_of(FieldConfig(leaves_per_plant=2)), torch.tensor([3]), 0.0, 5.0)
    assert box["leaf_corners"].shape == (2 * box["x"].numel(), 4, 3)


# ---------------------------------------------------------------------------------------------
# Per-environment parameters
# ---------------------------------------------------------------------------------------------


def test_sample_params_draws_ranges_per_environment():
    """A (min, max) parameter is drawn per environment inside its range; fixed ones are copied."""
    cfg = FieldConfig(amplitude=(0.0, 0.3), frequency=(1.5, 2.6), row_length=(10.0, 100.0))
    n = 16
    p = F.sample_params([cfg], torch.arange(n), torch.Generator().manual_seed(0))
    assert p.shape == (n, F.NUM_PARAMS) and p.dtype == torch.float64
    for col, lo, hi in ((F.AMPLITUDE, 0.0, 0.3), (F.FREQUENCY, 1.5, 2.6), (F.ROW_LENGTH, 10.0, 100.0)):
        assert (p[:, col] >= lo).all() and (p[:, col] <= hi).all()
        assert p[:, col].unique().numel() == n  # every environment its own value
    assert (p[:, F.ROW_SPACING] == 0.70).all() and (p[:, F.LEAVES] == 4).all()


def test_environments_cycle_through_field_configs():
    """Environment e uses cfgs[e % len(cfgs)]: one batch holds straight and curved fields at once."""
    straight, curved = FieldConfig(amplitude=0.0), FieldConfig(amplitude=0.2, frequency=2.4)
    p = F.sample_params([straight, curved], torch.arange(6), torch.Generator().manual_seed(0))
    assert p[:, F.AMPLITUDE].tolist() == [0.0, 0.2] * 3
    assert p[1::2, F.FREQUENCY].eq(2.4).all()


def test_sample_seeds_fixed_and_drawn():
    """seed=None draws a different field per environment; a fixed seed gives every environment that field."""
    g = torch.Generator().manual_seed(0)
    drawn = F.sample_seeds([FieldConfig()], torch.arange(8), g)
    assert drawn.unique().numel() == 8
    fixed = F.sample_seeds([FieldConfig(seed=42), FieldConfig()], torch.arange(8), g)
    assert (fixed[0::2] == 42).all() and (fixed[1::2] != 42).all()


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"row_spacing": -0.7}, "row_spacing"),
        ({"row_spacing": 0.0}, "row_spacing"),
        ({"plant_spacing": 0.0}, "plant_spacing"),
        ({"plant_spacing": (0.0, 0.3)}, "plant_spacing"),
        ({"radius_min": 0.0}, "radius_min"),
        ({"radius_min": 0.03}, "radius_min"),  # > radius_max
        ({"height_min": 2.5}, "height_min"),  # > height_max
        ({"amplitude": (0.3, 0.1)}, "amplitude"),
        ({"amplitude": -0.1}, "amplitude"),
        ({"frequency": (2.0, 1.0)}, "frequency"),
        ({"jitter": -0.01}, "jitter"),
        ({"gap_prob": 1.5}, "gap_prob"),
        ({"gap_prob": -0.1}, "gap_prob"),
        ({"leaves_per_plant": -1}, "leaves_per_plant"),
        ({"leaves_per_plant": 2.5}, "leaves_per_plant"),
        ({"leaf_reach_min": 0.5}, "leaf_reach_min"),  # > leaf_reach_max
        ({"rows_per_side": 0}, "rows_per_side"),
        ({"row_length": 0.0}, "row_length"),
        ({"row_length": float("nan")}, "row_length"),
        ({"amplitude": (0.1, 0.2, 0.3)}, "amplitude"),
    ],
)
def test_invalid_field_config_raises_naming_the_field(kwargs, name):
    """An impossible field is refused at construction, and the message says which parameter is wrong."""
    with pytest.raises(ValueError, match=name):
        FieldConfig(**kwargs)


def test_a_curvature_bound_lowers_the_amplitude_of_draws_beyond_it():
    """f and A drawn apart, A f^2 bounded: the draws above the bound keep their f and get the largest A
    within it, the others are untouched (the distribution is bounded by what a robot can turn)."""
    cfg = FieldConfig(frequency=(0.0, 3.0), amplitude=(0.0, 0.3), max_curvature=1.5)
    free = FieldConfig(frequency=(0.0, 3.0), amplitude=(0.0, 0.3))
    ids = torch.arange(4000)
    bounded = F.sample_params([cfg], ids, torch.Generator().manual_seed(0))
    unbounded = F.sample_params([free], ids, torch.Generator().manual_seed(0))
    curvature = bounded[:, F.AMPLITUDE] * bounded[:, F.FREQUENCY] ** 2
    assert curvature.max() <= 1.5 + 1e-9
    over = unbounded[:, F.AMPLITUDE] * unbounded[:, F.FREQUENCY] ** 2 > 1.5
    assert over.float().mean() > 0.05  # the bound matters for this range
    assert torch.equal(bounded[~over], unbounded[~over])
    torch.testing.assert_close(curvature[over], torch.full_like(curvature[over], 1.5))


def test_leaves_per_plant_may_be_a_range_of_growth_stages():
    cfg = FieldConfig(leaves_per_plant=(0, 6))
    leaves = F.sample_params([cfg], torch.arange(7000), torch.Generator().manual_seed(1))[:, F.LEAVES]
    counts = torch.bincount(leaves.long(), minlength=7)
    assert len(counts) == 7 and counts.min() > 800  # every count from 0 to 6, about equally often
    with pytest.raises(ValueError, match="leaves_per_plant"):
        FieldConfig(leaves_per_plant=(3, 1))


# ---------------------------------------------------------------------------------------------
# The row's shape: centre line, slope and lateral offset, one definition for every caller
# ---------------------------------------------------------------------------------------------


def curved_fields() -> torch.Tensor:
    """Eight fields: straight, the training field, a tight one and drawn ranges of f and A."""
    cfgs = [FieldConfig(amplitude=0.0), FieldConfig(), FieldConfig(amplitude=0.35, frequency=2.6),
            FieldConfig(amplitude=(0.1, 0.3), frequency=(1.0, 3.0))]  # fmt: skip
    return F.sample_params(cfgs, torch.arange(8), torch.Generator().manual_seed(1))


def test_the_centre_line_is_the_kernels_centre_line_for_numbers_arrays_and_tensors():
    """Plain numbers give exactly the compiled kernels' `centre_line` (both are libm's sin); NumPy
    arrays and tensors agree with it to two ulps (PyTorch's vectorized sin may round the last bit of
    sin, and the product with A rounds once more)."""
    params = curved_fields()
    x = torch.linspace(-5.0, 120.0, 501, dtype=torch.float64).expand(8, -1).contiguous()
    kernel = np.array([[F.centre_line(float(p[F.AMPLITUDE]), float(p[F.FREQUENCY]), float(v)) for v in row]
                       for p, row in zip(params, x, strict=True)])  # fmt: skip
    numbers = np.array([[F.sinusoid_centre(float(p[F.AMPLITUDE]), float(p[F.FREQUENCY]), float(v)) for v in row]
                        for p, row in zip(params, x, strict=True)])  # fmt: skip
    assert np.array_equal(numbers, kernel)
    arrays = F.centre_y(params.numpy(), x.numpy())
    tensors = F.centre_y(params, x)
    assert isinstance(arrays, np.ndarray) and isinstance(tensors, torch.Tensor) and tensors.shape == (8, 501)
    np.testing.assert_array_max_ulp(arrays, kernel, maxulp=2)
    np.testing.assert_array_max_ulp(tensors.numpy(), arrays, maxulp=2)
    assert (tensors[0] == 0).all()  # the straight field


def test_each_field_owns_its_leading_index_whatever_the_shape_of_x():
    """x (N, ...) is read per field: field n's centre line at every x[n, ...], as `torch_plants` asks."""
    params = curved_fields()
    x = torch.rand(8, 3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 50
    batched = F.centre_y(params, x)
    for n in range(8):
        assert torch.equal(batched[n], F.sinusoid_centre(params[n, F.AMPLITUDE], params[n, F.FREQUENCY], x[n]))
    assert torch.equal(F.centre_y(params, x[:, 0, 0]), batched[:, 0, 0])


def test_the_slope_is_the_centre_lines_derivative():
    """centre_slope matches a central finite difference of centre_y, in PyTorch and in NumPy."""
    params = curved_fields()
    x = torch.linspace(0.0, 30.0, 301, dtype=torch.float64).expand(8, -1)
    h = 1e-6
    for p, at in ((params, x), (params.numpy(), x.numpy())):
        difference = (F.centre_y(p, at + h) - F.centre_y(p, at - h)) / (2 * h)
        np.testing.assert_allclose(F.centre_slope(p, at), difference, rtol=0, atol=1e-8)
    assert F.centre_slope(params, x).abs().max() > 0.9  # the tight field's rows lean by 42 deg


def test_lateral_offset_puts_every_row_at_its_half_spacing():
    """Without jitter a plant of row j lies (j + 0.5) row_spacing left of its field's centre line."""
    cfg = FieldConfig(jitter=0.0, amplitude=0.2, frequency=1.8, row_spacing=0.76, plant_spacing=0.2)
    p = plants(cfg, 3, range(-3, 3), range(0, 200))
    offset = F.lateral_offset(params_of(cfg), p["x"], p["y"])
    expected = ((torch.arange(-3, 3, dtype=torch.float64) + 0.5) * 0.76).view(1, -1, 1).expand_as(offset)
    np.testing.assert_allclose(offset, expected, rtol=0, atol=1e-12)
    pose = torch.tensor([[2.0, 0.1], [7.5, -0.3]], dtype=torch.float64)
    two = params_of(cfg, FieldConfig(amplitude=0.0))
    left = F.lateral_offset(two, pose[:, 0], pose[:, 1])
    assert torch.equal(left, torch.stack((0.1 - 0.2 * torch.sin(torch.tensor(3.6, dtype=torch.float64)),
                                          torch.tensor(-0.3, dtype=torch.float64))))  # fmt: skip


def test_the_curvature_peaks_at_a_f_squared_turning_right_then_left():
    """At phase 90 deg the row bends right (curvature -A f^2, the slope 0), at 270 deg left."""
    a, f = 0.2, 1.8
    apexes = np.array([0.5, 1.5]) * math.pi / f
    np.testing.assert_allclose(F.sinusoid_curvature(a, f, apexes), [-a * f**2, a * f**2], rtol=1e-12)
    np.testing.assert_allclose(F.sinusoid_slope(a, f, apexes), 0.0, atol=1e-15)
    assert F.sinusoid_curvature(0.0, f, 1.0) == 0.0
