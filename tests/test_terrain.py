"""Uneven ground: the body's roll and pitch as a smooth function of where it stands."""

from __future__ import annotations

import math

import pytest
import torch

from croprl.sim.terrain import attitude
from croprl.world import make_world, world_from_dict
from croprl.world.terrain import TerrainConfig


def along_the_row(n: int = 2001, length: float = 100.0, y: float = 0.0) -> torch.Tensor:
    x = torch.linspace(0.0, length, n, dtype=torch.float64)
    return torch.stack((x, torch.full_like(x, y), torch.zeros_like(x)), dim=1)


def test_rough_ground_tilts_by_its_rms_and_varies_smoothly_along_the_row():
    cfg = make_world("rough").terrain
    poses = along_the_row()
    fields = torch.arange(64, dtype=torch.int64) * 7919 + 11
    # over many fields the RMS is the configured one
    tilt = torch.stack([attitude(cfg, torch.full((len(poses),), int(s)), poses) for s in fields[:16]])
    rms = tilt.pow(2).mean(dim=(0, 1)).sqrt()
    assert math.degrees(rms[0]) == pytest.approx(cfg.roll_deg, rel=0.2)
    assert math.degrees(rms[1]) == pytest.approx(cfg.pitch_deg, rel=0.2)
    # a few degrees, not a slope: peaks within 3.5 sigma
    assert math.degrees(tilt.abs().max()) < 3.5 * max(cfg.roll_deg, cfg.pitch_deg)
    # smooth: between two scans (5 cm apart at 0.56 m/s) the body turns by under a degree
    step = tilt.diff(dim=1).abs().max()
    assert math.degrees(step) < 1.0


def test_the_same_place_tilts_the_same_way_and_other_fields_and_corridors_differ():
    cfg = make_world("rough").terrain
    poses = along_the_row(201, 20.0)
    seeds = torch.full((201,), 42)
    first = attitude(cfg, seeds, poses)
    assert torch.equal(first, attitude(cfg, seeds, poses))
    assert not torch.allclose(first, attitude(cfg, torch.full((201,), 43), poses))
    assert not torch.allclose(first, attitude(cfg, seeds, along_the_row(201, 20.0, y=0.7)))  # the next corridor


def test_level_ground_is_exactly_level_and_a_range_draws_an_rms_per_field():
    poses = along_the_row(50)
    assert torch.equal(attitude(TerrainConfig(), torch.full((50,), 3), poses), torch.zeros(50, 2, dtype=torch.float64))
    cfg = TerrainConfig(roll_deg=(0.0, 4.0), pitch_deg=0.0)
    per_field = [attitude(cfg, torch.full((2001,), s), along_the_row())[:, 0].pow(2).mean().sqrt() for s in range(12)]
    spread = torch.stack(per_field)
    assert spread.max() > 2 * spread.min()  # flat-ish and rough fields in one batch
    assert (attitude(cfg, torch.arange(12), torch.zeros(12, 3))[:, 1] == 0).all()


@pytest.mark.parametrize(
    "kwargs, name",
    [({"roll_deg": -1.0}, "roll_deg"), ({"pitch_deg": (3.0, 1.0)}, "pitch_deg"), ({"roll_deg": 20.0}, "roll_deg"),
     ({"wavelength_min": 0.0}, "wavelength"), ({"waves": 0}, "waves")],
)
def test_bad_terrain_names_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TerrainConfig(**kwargs)


def test_the_rough_world_is_the_default_world_on_uneven_ground_and_round_trips():
    rough, default = make_world("rough"), make_world("default")
    assert rough.terrain.roll_deg > 0 and default.terrain.flat
    assert (rough.field, rough.robot, rough.lidar) == (default.field, default.robot, default.lidar)
    assert world_from_dict(rough.to_dict()).terrain == rough.terrain
    tree = default.to_dict()
    del tree["terrain"]  # a world saved before terrain existed: level ground
    assert world_from_dict(tree).terrain.flat


def test_the_rough_world_scans_from_the_tilted_body_in_both_casters():
    from croprl.sim.env import CropRowEnv

    level = CropRowEnv(num_envs=6, world=make_world("default"), seed=2)
    rough = CropRowEnv(num_envs=6, world=make_world("rough"), seed=2)
    assert level.attitude() is None and rough.attitude().abs().max() > math.radians(0.2)
    assert torch.equal(level.pose, rough.pose)  # the same fields and starts: only the ground differs
    assert not torch.equal(level.history, rough.history)  # the tilted scans see another row map
    twin = CropRowEnv(num_envs=6, world=make_world("rough"), seed=2, lidar_backend="torch")
    assert torch.equal(rough.history, twin.history)
    for env in (rough, twin):
        for _ in range(3):
            env.step(torch.full((6, 1), 0.1))
    assert torch.equal(rough.history, twin.history)


def test_the_oracle_drives_the_rough_world_as_the_default_one():
    """The oracle reads the true pose, not the scan; the rough ground tilts only the scans."""
    from croprl.controllers import make_controller
    from croprl.evaluate.protocol import evaluate_fields
    from croprl.world.field import FieldConfig

    fields = {"straight": FieldConfig(amplitude=0.0), "curved": FieldConfig(frequency=2.4)}
    runs = [evaluate_fields(make_controller("oracle", make_world(name)), make_world(name), fields, trials=2,
                            length=4.0, seed=1, record=True) for name in ("default", "rough")]
    for name in fields:
        default, rough = (run[name] for run in runs)
        for key in ("success", "distance", "path_length"):
            assert torch.equal(torch.as_tensor(default["trials"][key]), torch.as_tensor(rough["trials"][key])), key
        for a, b in zip(default["poses"], rough["poses"], strict=True):  # NaN past each trial's end
            assert torch.allclose(torch.as_tensor(a), torch.as_tensor(b), rtol=0, atol=0, equal_nan=True)
