"""The LiDAR caster: agreement with Embree, backend parity, exact culling, sensor model, tilt, every
built-in sensor, a mount's sector."""

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from croprl.rowmap import RowMapConfig, row_map
from croprl.sim import field as F
from croprl.sim.lidar import NOISE_CLIP, Lidar, cull_box
from croprl.sim.lidar.pattern import rotation_angles, tilt_matrices, visible_points
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig
from croprl.world.sensors import SENSOR_MODELS


def make_fields(cfg: FieldConfig, n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    ids = torch.arange(n)
    return F.sample_params([cfg], ids, g), F.sample_seeds([cfg], ids, g)


def corridor_poses(n: int, amplitude: float, frequency: float, seed: int = 0, yaw_spread: float = 0.3):
    g = torch.Generator().manual_seed(seed)
    x = 2.0 + 60.0 * torch.rand(n, generator=g, dtype=torch.float64)
    y = amplitude * torch.sin(frequency * x) + 0.1 * (2 * torch.rand(n, generator=g, dtype=torch.float64) - 1)
    yaw = yaw_spread * (2 * torch.rand(n, generator=g, dtype=torch.float64) - 1)
    return torch.stack((x, y, yaw), 1)


NOISE_FREE = dict(range_noise_std=0.0, dropout_prob=0.0)


def tilt_deg(roll, pitch):
    """(N, 3, 3) tilts of sensors rolled and pitched by `roll`, `pitch` (deg, numbers or lists)."""
    return torch.as_tensor(tilt_matrices(np.radians(roll), np.radians(pitch)))


def random_tilts(n: int, degrees: float, seed: int = 0):
    """n sensors rolled and pitched by up to +-degrees each."""
    g = np.random.default_rng(seed)
    return tilt_deg(g.uniform(-degrees, degrees, n), g.uniform(-degrees, degrees, n))


# a tilted mount on tilted ground: the body rolled 4 deg and pitched -3 deg, the mount -1.5 and 2 deg
BODY_ON_MOUNT = tilt_deg(4.0, -3.0) @ tilt_deg(-1.5, 2.0)
TILTS = {"level": None, "roll": tilt_deg(4.0, 0.0), "pitch": tilt_deg(0.0, -3.0), "body-on-mount": BODY_ON_MOUNT}


@pytest.mark.parametrize(
    "field_cfg",
    [
        FieldConfig(amplitude=0.0),
        FieldConfig(frequency=2.6, gap_prob=0.1),
        FieldConfig(height_min=0.3, height_max=0.6, row_spacing=0.76),  # short plants: the caps are hit
    ],
    ids=["straight", "curved-gaps", "short-stalks"],
)
@pytest.mark.parametrize("tilt", TILTS.values(), ids=TILTS.keys())
def test_analytic_cast_agrees_with_embree(field_cfg, tilt):
    """At least 99.9 % of the rays that hit in either caster agree within 1 mm, against Embree on
    the same field built as 128-sided prisms with caps, leaf quads and a ground plane; for a level
    sensor and tilted ones, Embree casting each ray along its world direction (yaw @ tilt @ d0)
    from the sensor mount_height above the ground."""
    pytest.importorskip("embreex")
    cfg = LidarConfig(max_range=30.0, rings=tuple(range(16)), **NOISE_FREE)
    params, seeds = make_fields(field_cfg, 1, seed=3)
    poses = corridor_poses(3, field_cfg.amplitude, field_cfg.frequency, seed=1)
    hits, agree = embree_agreement(cfg, params, seeds, poses, [tilt])
    assert hits > 40000
    assert agree / hits >= 0.999, f"only {agree / hits:.5f} of {hits} rays agree within 1 mm"


def embree_agreement(cfg: LidarConfig, params, seeds, poses, tilts) -> tuple[int, int]:
    """(rays that hit in either caster, rays that hit in both within 1 mm) of noise-free scans from
    each pose, each tilt in `tilts` (None: level), against Embree on environment 0's field built as
    128-sided prisms with caps, leaf quads and a ground plane (one scene per pose); and every ray the
    mount hides returns nothing in both."""
    from croprl.sim.embree_reference import EmbreeScene, field_triangles

    lidar, hidden = Lidar(cfg), ~visible_points(cfg)
    hits = agree = 0
    for pose in poses:
        x, y, yaw = pose.tolist()
        scene = EmbreeScene(field_triangles(params, seeds, x - 31, x + 31, sides=128, origin=(x, y)))
        for tilt in tilts:
            points, _ = lidar.update(params, seeds, pose[None], torch.zeros(1, dtype=torch.int64), tilt=tilt)
            ours = np.linalg.norm(points[0].numpy().astype(np.float64), axis=1)
            theirs = scene.scan(cfg, yaw, tilt[0].numpy() if tilt is not None else None)
            assert np.isnan(ours[hidden]).all() and np.isnan(theirs[hidden]).all()
            either = np.isfinite(ours) | np.isfinite(theirs)
            close = np.isfinite(ours) & np.isfinite(theirs) & (np.abs(ours - theirs) < 1e-3)
            hits += int(either.sum())
            agree += int(close.sum())
    return hits, agree


@pytest.mark.parametrize("model", SENSOR_MODELS)
def test_every_built_in_sensor_agrees_with_embree(model):
    """Every channel of each built-in sensor (its own elevations, from -25 to +15 deg for the VLP-32C
    and down to -30.67 deg for the HDL-32E), at a third of its columns, level and on a tilted mount:
    >= 99.9 % of the rays that hit agree within 1 mm, as the VLP-16's do above."""
    pytest.importorskip("embreex")
    table = SENSOR_MODELS[model]
    cfg = LidarConfig(
        model=model, max_range=30.0, rings=tuple(range(table.channels)), columns=table.columns // 3, **NOISE_FREE
    )
    field_cfg = FieldConfig(frequency=2.6, gap_prob=0.1)
    params, seeds = make_fields(field_cfg, 1, seed=3)
    poses = corridor_poses(1, field_cfg.amplitude, field_cfg.frequency, seed=1)
    hits, agree = embree_agreement(cfg, params, seeds, poses, [None, BODY_ON_MOUNT])
    assert hits > 0.3 * 2 * cfg.num_points
    assert agree / hits >= 0.999, f"{model}: only {agree / hits:.5f} of {hits} rays agree within 1 mm"


def test_caps_are_hit_from_above():
    """A sensor above short stalks sees their tops: some returns lie on a cap plane."""
    cfg = LidarConfig(rings=tuple(range(16)), **NOISE_FREE)
    params, seeds = make_fields(FieldConfig(amplitude=0.0, height_min=0.3, height_max=0.3, leaves_per_plant=0), 1)
    points, _ = Lidar(cfg).update(params, seeds, torch.tensor([[10.0, 0.0, 0.0]]), torch.zeros(1, dtype=torch.long))
    z = points[0, :, 2].numpy()
    on_cap = np.isclose(z, 0.3 - cfg.mount_height, atol=1e-5)
    assert on_cap.sum() > 10


# a batch of six sensors, level and tilted: two level, a roll, a pitch, a mount on tilted ground, 10 deg both
MIXED_TILTS = torch.cat(
    (torch.eye(3)[None].double(), TILTS["roll"], TILTS["pitch"], BODY_ON_MOUNT, torch.eye(3)[None].double(),
     tilt_deg(10.0, -10.0))
)  # fmt: skip


@pytest.mark.parametrize("tilted", [False, True], ids=["level", "mixed-tilts"])
@pytest.mark.parametrize("world_noise", [True, False])
def test_numba_and_torch_backends_are_identical(world_noise, tilted):
    """The CPU kernel and the batched PyTorch path (the CUDA path) give the same points, to the
    last bit, and the same maps: for level sensors, and for a batch of level and tilted ones.

    A 10 m range keeps the dense PyTorch full scan cheap on a CPU."""
    cfg = LidarConfig(max_range=10.0) if world_noise else LidarConfig(max_range=10.0, **NOISE_FREE)
    lidar = Lidar(cfg)
    params, seeds = make_fields(FieldConfig(), 6)
    poses = corridor_poses(6, 0.2, 1.8)
    keys = torch.arange(6) * 11 + 3
    scan = dict(row_map=RowMapConfig(), tilt=MIXED_TILTS if tilted else None)
    p_numba, m_numba = lidar.update(params, seeds, poses, keys, backend="numba", **scan)
    p_torch, m_torch = lidar.update(params, seeds, poses, keys, backend="torch", **scan)
    assert torch.equal(torch.isnan(p_numba), torch.isnan(p_torch))
    finite = ~torch.isnan(p_numba)
    assert torch.equal(p_numba[finite], p_torch[finite])
    assert torch.equal(m_numba, m_torch)
    for backend in ("numba", "torch"):
        _, m_culled = lidar.update(params, seeds, poses, keys, points=False, backend=backend, **scan)
        assert torch.equal(m_numba, m_culled)
    if tilted:  # and the tilt shows: the tilted sensors' scans differ from a level sensor's
        p_level, _ = lidar.update(params, seeds, poses, keys, row_map=RowMapConfig(), backend="numba")
        differs = [not torch.equal(p_numba[e].nan_to_num(), p_level[e].nan_to_num()) for e in range(6)]
        assert differs == [False, True, True, True, False, True]


# four sensors: level, rolled, a mount on tilted ground, 10 deg both
FOUR_TILTS = MIXED_TILTS[[0, 1, 3, 5]]


def assert_backends_identical(cfg: LidarConfig, roi: RowMapConfig, tilt=FOUR_TILTS):
    """Both casters on one batch of noisy scans, a sensor for each tilt (level ones among them): the
    same points to the last bit, the same row maps, whole and culled. Returns the kernel's points and maps."""
    lidar, n = Lidar(cfg), len(tilt)
    params, seeds = make_fields(FieldConfig(), n)
    poses = corridor_poses(n, 0.2, 1.8)
    keys = torch.arange(n) * 11 + 3
    p_numba, m_numba = lidar.update(params, seeds, poses, keys, row_map=roi, backend="numba", tilt=tilt)
    p_torch, m_torch = lidar.update(params, seeds, poses, keys, row_map=roi, backend="torch", tilt=tilt)
    assert torch.equal(torch.isnan(p_numba), torch.isnan(p_torch))
    finite = ~torch.isnan(p_numba)
    assert torch.equal(p_numba[finite], p_torch[finite])
    assert torch.equal(m_numba, m_torch)
    for backend in ("numba", "torch"):
        _, m_culled = lidar.update(params, seeds, poses, keys, row_map=roi, points=False, backend=backend, tilt=tilt)
        assert torch.equal(m_numba, m_culled)
    return p_numba, m_numba


@pytest.mark.parametrize("model", SENSOR_MODELS)
def test_every_built_in_sensor_casts_the_same_on_both_backends(model):
    """Each built-in, reading its channels in the band (24 of the OS1-128's: no fixed channel count
    anywhere), on a batch of level and tilted sensors: both casters bit for bit, and its row map
    stays the 30 x 30 of the paper's. A quarter of its columns and a 10 m range keep the dense
    PyTorch cast cheap on a CPU (the channels are what differs between sensors)."""
    cfg = LidarConfig(model=model, max_range=10.0, columns=SENSOR_MODELS[model].columns // 4)
    points, maps = assert_backends_identical(cfg, RowMapConfig())
    assert points.shape == (4, cfg.columns * len(cfg.rings), 3)
    assert maps.shape[1:] == (30, 30) and maps.sum() > 0


# a mount that hides part of the revolution: the front half; all but a mast 40 deg wide behind; the
# rear half, an interval that wraps through 180 deg
SECTORS = {"front-half": (-90.0, 90.0), "mast-behind": (-160.0, 160.0), "rear-half": (90.0, -90.0)}


@pytest.mark.parametrize("sector", SECTORS.values(), ids=SECTORS.keys())
def test_a_mount_sector_hides_its_columns_on_both_casters(sector):
    """The columns outside the mount's sector return nothing, on both casters bit for bit, level and
    tilted, for points and row maps (a map centred on the sensor, so the hidden part shows); every
    return lies in the sector, and each visible column returns what the full circle's does (the
    same rays, the same noise)."""
    roi = RowMapConfig(x_min=-1.5)
    full_cfg = LidarConfig(max_range=10.0, columns=900)  # half the columns: 0.4 deg, 90 deg is still one
    cfg = replace(full_cfg, sector_deg=sector)
    points, maps = assert_backends_identical(cfg, roi)
    params, seeds = make_fields(FieldConfig(), 4)  # assert_backends_identical's batch
    poses, keys = corridor_poses(4, 0.2, 1.8), torch.arange(4) * 11 + 3
    full, full_maps = Lidar(full_cfg).update(params, seeds, poses, keys, row_map=roi, tilt=FOUR_TILTS)
    visible = torch.as_tensor(visible_points(cfg))
    assert 0 < int(visible.sum()) < len(visible)
    assert points[:, ~visible].isnan().all()
    assert torch.equal(points[:, visible].nan_to_num(), full[:, visible].nan_to_num())
    hit = ~points[..., 0].isnan()
    azimuth = torch.rad2deg(torch.atan2(points[..., 1], points[..., 0]).double())[hit]  # the sensor frame
    start, end = sector
    assert (torch.remainder(azimuth - start, 360.0) <= (end - start) % 360.0 + 1e-4).all()
    assert torch.equal(row_map(points, roi), maps) and not torch.equal(maps, full_maps)


def test_a_front_half_sensor_agrees_with_embree():
    """The Embree reference drops the columns a mount hides too, and agrees on the others."""
    pytest.importorskip("embreex")
    cfg = LidarConfig(max_range=30.0, rings=tuple(range(16)), sector_deg=(-90.0, 90.0), **NOISE_FREE)
    field_cfg = FieldConfig(frequency=2.6, gap_prob=0.1)
    params, seeds = make_fields(field_cfg, 1, seed=3)
    poses = corridor_poses(1, field_cfg.amplitude, field_cfg.frequency, seed=1)
    hits, agree = embree_agreement(cfg, params, seeds, poses, [None, BODY_ON_MOUNT])
    assert hits > 20000
    assert agree / hits >= 0.999, f"only {agree / hits:.5f} of {hits} rays agree within 1 mm"


needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (scripts/gpu_check.sh)")


def assert_caster_gives_the_kernels_scans(device: str, num_envs: int, cfg: LidarConfig, tilted: bool):
    """The dense caster on `device` against the Numba kernel on the CPU: the same points to the last
    bit (or a message saying how many differ, and by how much) and the same row maps, whole and culled."""
    params, seeds = make_fields(FieldConfig(frequency=2.6, gap_prob=0.1), num_envs)
    poses = corridor_poses(num_envs, 0.2, 2.6)
    keys = torch.arange(num_envs) * 11 + 3
    tilt = None
    if tilted:  # every third sensor level, the others rolled and pitched by up to 10 deg
        tilt = random_tilts(num_envs, 10.0, seed=3)
        tilt[::3] = torch.eye(3, dtype=torch.float64)
    roi = RowMapConfig()
    p_kernel, m_kernel = Lidar(cfg).update(params, seeds, poses, keys, row_map=roi, backend="numba", tilt=tilt)
    caster = Lidar(cfg, device=device)
    on_device = [t.to(device) for t in (params, seeds, poses, keys)]
    tilt_on_device = tilt.to(device) if tilted else None
    p_cast, m_cast = caster.update(*on_device, row_map=roi, backend="torch", tilt=tilt_on_device)
    p_cast, m_cast = p_cast.cpu(), m_cast.cpu()
    one_sided = torch.isnan(p_kernel).any(-1) != torch.isnan(p_cast).any(-1)
    both = ~torch.isnan(p_kernel).any(-1) & ~one_sided
    differ = p_kernel[both] != p_cast[both]
    worst = (p_kernel[both] - p_cast[both]).abs().max().item() if both.any() else 0.0
    assert not one_sided.any() and not differ.any(), (
        f"on {device}: {int(one_sided.sum())} returns on one caster only, {int(differ.sum())} coordinates "
        f"of {int(both.sum())} returns differ, by up to {worst:.3g} m"
    )
    assert torch.equal(m_kernel, m_cast)
    _, m_culled = caster.update(*on_device, row_map=roi, points=False, backend="torch", tilt=tilt_on_device)
    assert torch.equal(m_kernel, m_culled.cpu())


# the default VLP-16; the most channels in the band (24) and the most irregular table of the other
# built-ins (the VLP-32C's 200 m held to 100: the dense cast grows with the area); a front-half mount
CUDA_SENSORS = {
    "vlp-16": LidarConfig(),
    "os1-128": LidarConfig(model="os1-128"),
    "vlp-32c": LidarConfig(model="vlp-32c", max_range=100.0),
    "vlp-16-front-half": LidarConfig(sector_deg=(-90.0, 90.0)),
}


@needs_cuda
@pytest.mark.parametrize("cfg", CUDA_SENSORS.values(), ids=CUDA_SENSORS.keys())
@pytest.mark.parametrize("tilted", [False, True], ids=["level", "mixed-tilts"])
def test_the_cuda_caster_gives_the_cpu_kernels_scans_to_the_last_bit(tilted, cfg):
    """The GPU trains on the scans the CPU evaluates on: 64 full-range noisy scans of a curved field
    with gaps, from level sensors or a mix of level and tilted ones, cast on CUDA, are the Numba
    kernel's to the last bit, for other sensors and a mount's sector too. Without CUDA,
    test_numba_and_torch_backends_are_identical and the tests after it make the same comparison on
    PyTorch's CPU path."""
    assert_caster_gives_the_kernels_scans("cuda", 64, cfg, tilted)


def test_an_identity_tilt_is_the_level_scan_exactly():
    """Zero roll and pitch are the identity, and an identity tilt casts the level path: the same
    points as no tilt at all, on both backends."""
    assert torch.equal(tilt_deg([0.0, 0.0], [0.0, 0.0]), torch.eye(3, dtype=torch.float64).expand(2, 3, 3))
    cfg = LidarConfig(max_range=10.0)
    params, seeds = make_fields(FieldConfig(), 2)
    poses, keys = corridor_poses(2, 0.2, 1.8), torch.tensor([5, 6])
    for backend in ("numba", "torch"):
        level, _ = Lidar(cfg).update(params, seeds, poses, keys, backend=backend)
        identity, _ = Lidar(cfg).update(params, seeds, poses, keys, backend=backend, tilt=tilt_deg([0, 0], [0, 0]))
        assert torch.equal(level.nan_to_num(), identity.nan_to_num())


def test_tilt_matrices_follow_ros_rep_103():
    """Roll turns about x, the left side (+y) up; pitch turns about y, a positive pitch looks down
    (+x towards -z); the tilt is Ry(pitch) @ Rx(roll); its angle is the rotation's angle."""
    a = math.radians(10.0)
    roll, pitch = tilt_deg(10.0, 0.0)[0].numpy(), tilt_deg(0.0, 10.0)[0].numpy()
    assert np.allclose(roll @ [0, 1, 0], [0, math.cos(a), math.sin(a)])
    assert np.allclose(pitch @ [1, 0, 0], [math.cos(a), 0, -math.sin(a)])
    assert np.allclose(tilt_deg(10.0, 10.0)[0].numpy(), pitch @ roll)
    assert np.allclose(rotation_angles(np.stack((roll, pitch, np.eye(3)))), [a, a, 0.0], atol=1e-15)


def test_a_pitched_sensor_sees_the_ground_nearer_ahead_than_behind():
    """Pitched down by p, the -3 deg ring's straight-ahead ray descends at 3 deg + p and meets the
    ground at mount_height / sin(3 deg + p), the straight-behind one at mount_height / sin(3 deg - p):
    the ground plane z = 0 under a tilted sensor. Over bare ground, along a corridor between far rows."""
    cfg = LidarConfig(**NOISE_FREE)
    params, seeds = make_fields(FieldConfig(amplitude=0.0, leaves_per_plant=0, row_spacing=2.0), 1)
    pose, key = torch.tensor([[20.0, 0.0, 0.0]], dtype=torch.float64), torch.zeros(1, dtype=torch.long)
    h, p = cfg.mount_height, math.radians(2.0)
    points, _ = Lidar(cfg).update(params, seeds, pose, key, tilt=tilt_deg(0.0, 2.0))
    ring_6 = points[0].double().norm(dim=1).reshape(cfg.columns, -1)[:, 0]  # the -3 deg ring, per column
    ahead, behind = ring_6[0].item(), ring_6[cfg.columns // 2].item()
    assert ahead == pytest.approx(h / math.sin(math.radians(3.0) + p), rel=1e-6)  # 4.59 m
    assert behind == pytest.approx(h / math.sin(math.radians(3.0) - p), rel=1e-6)  # 22.9 m
    level, _ = Lidar(cfg).update(params, seeds, pose, key)
    assert ahead < level[0, 0].double().norm().item() < behind


def test_a_pitched_body_on_an_opposite_mount_scans_like_a_level_sensor():
    """Perception composes the body's attitude with the mount's tilt: a body pitched 2 deg down on
    a mount pitched 2 deg up is level (the tilt within 1e-15 of the identity), and scans as a level
    sensor does, to float32 rounding (the points) and exactly (the row maps)."""
    from dataclasses import replace

    from croprl.sim.perception import Perception, sensor_tilts
    from croprl.world import make_world

    world = make_world("default")
    mounted = replace(world, lidar=replace(world.lidar, mount_pitch_deg=-2.0))
    params, seeds = make_fields(world.field, 4)
    poses = corridor_poses(4, 0.2, 1.8)
    attitude = torch.tensor([[0.0, math.radians(2.0)]] * 4, dtype=torch.float64)
    level = Perception(world, 4, expose_points=True, seed=1)
    tilted = Perception(mounted, 4, expose_points=True, seed=1)
    tilt = sensor_tilts(tilted.sensors, attitude)
    assert not torch.equal(tilt, torch.eye(3, dtype=torch.float64).expand(4, 3, 3))  # cast by the tilted path
    torch.testing.assert_close(tilt, torch.eye(3, dtype=torch.float64).expand(4, 3, 3), atol=1e-15, rtol=0)
    level.begin(params, seeds, poses)
    tilted.begin(params, seeds, poses, attitude)
    assert torch.equal(level.last_points.isnan(), tilted.last_points.isnan())
    finite = ~level.last_points.isnan()
    torch.testing.assert_close(tilted.last_points[finite], level.last_points[finite], atol=1e-6, rtol=2e-7)
    assert torch.equal(tilted.history.frames, level.history.frames)
    tilted.sense(params, seeds, poses, attitude=torch.zeros(4, 2, dtype=torch.float64))  # level ground: the mount shows
    assert not torch.equal(tilted.last_points.nan_to_num(), level.last_points.nan_to_num())


@pytest.mark.parametrize(
    "tilt, message",
    [
        (torch.eye(3, dtype=torch.float64).expand(2, 3, 3) * 1.01, "rotations"),
        (torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)).expand(2, 3, 3), "rotations"),
        (torch.eye(3, dtype=torch.float64).expand(3, 3, 3), r"\(2, 3, 3\)"),
        (tilt_deg([0.0, 88.0], [0.0, 0.0]), "steeper"),
    ],
    ids=["scaled", "mirror", "shape", "too-steep"],
)
def test_a_tilt_that_is_no_rotation_is_refused(tilt, message):
    params, seeds = make_fields(FieldConfig(), 2)
    with pytest.raises(ValueError, match=message):
        Lidar().update(params, seeds, corridor_poses(2, 0.2, 1.8), torch.arange(2), tilt=tilt)


@pytest.mark.parametrize("tilted", [False, True], ids=["level", "tilted"])
@pytest.mark.parametrize("roi", [RowMapConfig(), RowMapConfig(x_min=-1.5)], ids=["ahead", "centred"])
def test_culled_cast_gives_the_full_casts_row_map(roi, tilted):
    """Casting only the geometry that can reach the row map's region (with noise and dropout on)
    gives exactly the row map of the full 100 m cast, over straight and curved fields, level or
    tilted by up to 20 deg (where a cull box not grown by the tilt loses cells)."""
    lidar = Lidar(LidarConfig())
    for field_cfg in (FieldConfig(amplitude=0.0), FieldConfig(frequency=2.6)):
        params, seeds = make_fields(field_cfg, 12, seed=5)
        poses = corridor_poses(12, field_cfg.amplitude, field_cfg.frequency, yaw_spread=0.6)
        keys = torch.arange(12) + 100
        tilt = random_tilts(12, 20.0, seed=7) if tilted else None
        full_points, full_maps = lidar.update(params, seeds, poses, keys, row_map=roi, points=True, tilt=tilt)
        _, culled_maps = lidar.update(params, seeds, poses, keys, row_map=roi, points=False, tilt=tilt)
        assert torch.equal(full_maps, culled_maps)
        assert torch.equal(row_map(full_points, roi), full_maps)
        assert full_maps.sum() > 0


@pytest.mark.parametrize("tilted", [False, True], ids=["level", "mixed-tilts"])
def test_a_row_map_in_units_of_the_row_spacing_is_one_map_on_both_casters(tilted):
    """A batch of fields from 0.55 to 0.90 m rows, each scan mapped at its own row spacing: the CPU
    kernel, the PyTorch path and both culled casts give the same maps, phi of the points at each
    field's spacing, and a wide row spacing's map reaches past the paper's 1.5 m to each side."""
    lidar = Lidar(LidarConfig(max_range=10.0))
    params, seeds = make_fields(FieldConfig(row_spacing=(0.55, 0.90), frequency=2.2), 6, seed=2)
    poses = corridor_poses(6, 0.2, 2.2)
    keys = torch.arange(6) + 40
    roi = RowMapConfig(spacing_reference=0.70)
    scan = dict(row_map=roi, tilt=MIXED_TILTS if tilted else None)
    p_numba, m_numba = lidar.update(params, seeds, poses, keys, backend="numba", **scan)
    _, m_torch = lidar.update(params, seeds, poses, keys, backend="torch", **scan)
    assert torch.equal(m_numba, m_torch)
    assert torch.equal(row_map(p_numba, roi, params[:, F.ROW_SPACING]), m_numba)
    for backend in ("numba", "torch"):
        _, m_culled = lidar.update(params, seeds, poses, keys, points=False, backend=backend, **scan)
        assert torch.equal(m_numba, m_culled)
    fixed = row_map(p_numba, RowMapConfig())
    wide = int(params[:, F.ROW_SPACING].argmax())
    assert params[wide, F.ROW_SPACING] > 0.8 and not torch.equal(fixed[wide], m_numba[wide])
    assert cull_box(LidarConfig(), roi, row_spacing=0.9)[3] > 0.9 / 0.7 * 1.5


def test_cull_box_holds_the_region_and_the_sensor():
    box = cull_box(LidarConfig(), RowMapConfig())
    margin = NOISE_CLIP * 0.01
    assert box[0] <= -margin and box[1] >= 3.0 + margin and box[2] <= -1.5 - margin and box[3] >= 1.5 + margin


def test_cull_box_holds_the_region_turned_by_any_tilt_of_its_angle():
    """The region's 3-D corners (height band and noise margin included), turned by 200 rotations
    of 10 deg about random axes, stay inside the box grown for a 10 deg tilt: not the level box."""
    cfg, roi = LidarConfig(), RowMapConfig()
    margin = NOISE_CLIP * 0.01
    x_span, y_span, z_span = (-margin, 3 + margin), (-1.5 - margin, 1.5 + margin), (-0.2 - margin, 0.2 + margin)
    corners = np.array(list(itertools.product(x_span, y_span, z_span)))
    axes = np.random.default_rng(0).normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    k = np.swapaxes(np.cross(axes[:, None], np.eye(3)), 1, 2)  # K v = axis x v
    angle = math.radians(10.0)
    rotations = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k  # Rodrigues' formula
    assert np.allclose(rotation_angles(rotations), angle, atol=1e-12)
    moved = np.einsum("nij,cj->nci", rotations, corners)[..., :2].reshape(-1, 2)
    box, level = cull_box(cfg, roi, angle), cull_box(cfg, roi)
    inside = (moved[:, 0] >= box[0]) & (moved[:, 0] <= box[1]) & (moved[:, 1] >= box[2]) & (moved[:, 1] <= box[3])
    assert inside.all()
    outside_level = (moved[:, 0] > level[1]) | (moved[:, 1] < level[2]) | (moved[:, 1] > level[3])
    assert outside_level.any()


def test_rings_and_point_order():
    """Point m * 4 + c is column m, c-th middle ring; each point's elevation is its ring's."""
    cfg = LidarConfig(**NOISE_FREE)
    lidar = Lidar(cfg)
    assert lidar.ring.tolist()[:8] == [6, 7, 8, 9, 6, 7, 8, 9]
    params, seeds = make_fields(FieldConfig(), 1)
    points, _ = lidar.update(params, seeds, corridor_poses(1, 0.2, 1.8), torch.zeros(1, dtype=torch.long))
    p = points[0].double()
    assert points.shape == (1, 7200, 3)
    hit = ~torch.isnan(p[:, 0])
    elevation = torch.rad2deg(torch.atan2(p[:, 2], p[:, :2].norm(dim=1)))
    expected = torch.tensor(cfg.elevations_deg, dtype=torch.float64)[lidar.ring]
    assert torch.allclose(elevation[hit], expected[hit], atol=1e-3)
    azimuth = torch.atan2(p[:, 1], p[:, 0]) % (2 * math.pi)
    column = torch.arange(7200) // 4
    assert torch.allclose(azimuth[hit], (column * 2 * math.pi / 1800).double()[hit], atol=1e-5)


def test_noise_dropout_and_minimum_range():
    """Range noise is zero-mean with the configured sigma and bounded; dropout loses about the
    configured fraction; returns nearer than min_range are dropped."""
    params, seeds = make_fields(FieldConfig(), 8)
    poses = corridor_poses(8, 0.2, 1.8)
    keys = torch.arange(8)
    clean, _ = Lidar(LidarConfig(**NOISE_FREE)).update(params, seeds, poses, keys)
    noisy, _ = Lidar(LidarConfig(range_noise_std=0.01, dropout_prob=0.05)).update(params, seeds, poses, keys)
    both = ~torch.isnan(clean[..., 0]) & ~torch.isnan(noisy[..., 0])
    dr = noisy[both].double().norm(dim=1) - clean[both].double().norm(dim=1)
    assert abs(dr.mean().item()) < 5e-4
    assert 0.009 < dr.std().item() < 0.011
    assert dr.abs().max().item() <= NOISE_CLIP * 0.01 + 1e-5
    lost = (~torch.isnan(clean[..., 0]) & torch.isnan(noisy[..., 0])).sum() / (~torch.isnan(clean[..., 0])).sum()
    assert 0.04 < lost.item() < 0.06
    near, _ = Lidar(LidarConfig(min_range=0.9, **NOISE_FREE)).update(params, seeds, poses, keys)
    r_clean = clean.double().norm(dim=2)
    r_near = near.double().norm(dim=2)
    assert torch.isnan(r_near[r_clean < 0.9]).all()
    assert torch.equal(r_near[r_clean >= 0.9], r_clean[r_clean >= 0.9])


def test_noise_is_one_definition_for_both_casters():
    """The range noise and the dropout draw of a ray are the functions in croprl.sim.lidar.noise: compiled
    by the kernel and applied to tensors by the PyTorch path, they give the same numbers for every key
    (here 2^16 ray keys and both ends of the quantile table)."""
    from croprl.sim.hashing import combine, torch_combine, torch_uniform, uniform
    from croprl.sim.lidar import kernels, noise

    keys = torch.cat((torch_combine(torch.tensor(1234), torch.arange(1 << 16)), torch.tensor([0, 0xFFFFFFFF])))
    table = torch.as_tensor(noise.NORMAL_TABLE)
    batched = noise.truncated_normal(keys, table)
    compiled = torch.tensor([kernels.truncated_normal(k, table.numpy()) for k in keys.tolist()], dtype=table.dtype)
    assert batched.dtype == torch.float64 and torch.equal(batched, compiled)
    assert batched[-2] == -NOISE_CLIP and batched.abs().max() <= NOISE_CLIP
    lost = noise.dropped(torch_uniform(keys, noise.DROPOUT_STREAM), 0.05)
    compiled_lost = [kernels.dropped(uniform(k, noise.DROPOUT_STREAM), 0.05) for k in keys.tolist()]
    assert lost.tolist() == compiled_lost and 0.04 < lost.double().mean() < 0.06
    assert torch_combine(keys[:3], 7).tolist() == [combine(k, 7) for k in keys[:3].tolist()]


def test_same_noise_key_same_scan():
    params, seeds = make_fields(FieldConfig(), 2)
    poses = corridor_poses(2, 0.2, 1.8)
    lidar = Lidar()
    a, _ = lidar.update(params, seeds, poses, torch.tensor([7, 8]))
    b, _ = lidar.update(params, seeds, poses, torch.tensor([7, 8]))
    c, _ = lidar.update(params, seeds, poses, torch.tensor([9, 8]))
    assert torch.equal(a.nan_to_num(), b.nan_to_num())
    assert not torch.equal(a[0].nan_to_num(), c[0].nan_to_num())
    assert torch.equal(a[1].nan_to_num(), c[1].nan_to_num())


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(columns=0), "columns"),
        (dict(rings=(6, 16)), "rings"),
        (dict(rings=(7, 6)), "rings"),
        (dict(max_range=0.0), "max_range"),
        (dict(min_range=-1.0), "min_range"),
        (dict(range_noise_std=-0.1), "range_noise_std"),
        (dict(dropout_prob=1.5), "dropout_prob"),
        (dict(mount_height=0.0), "mount_height"),
        (dict(mount_roll_deg=30.0), "mount_roll_deg"),
        (dict(mount_pitch_deg=(-31.0, 0.0)), "mount_pitch_deg"),
        (dict(sector_deg=(30.0, 30.0)), "sector_deg"),  # zero width
        (dict(sector_deg=(-360.0, 90.0)), "sector_deg"),  # more than a turn
        (dict(sector_deg=(-90.0,)), "sector_deg"),
    ],
)
def test_invalid_lidar_config_names_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        LidarConfig(**kwargs)
