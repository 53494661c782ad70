"""The LiDARs croprl knows by name (croprl.world.sensors) and how a world names one: each built-in is
its vendor's table, the row map reads the channels in an elevation band (a VLP-16 keeps the paper's
middle four), and a scan's `ring` is numbered as the vendor's ROS driver numbers it."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from croprl.cli import main
from croprl.config_spec import SettingError
from croprl.sim.lidar.pattern import channel_of_points, ring_of_points
from croprl.world import load_world, make_world, world_from_dict
from croprl.world.lidar import MAX_CHANNELS, LidarConfig
from croprl.world.sensors import (
    HIGHEST_FIRST,
    LOWEST_FIRST,
    SENSOR_MODELS,
    channel_of_ring,
    channels_in_band,
    ring_of_channel,
    sensor_model,
)

VLP16_DEG = tuple(float(e) for e in range(-15, 16, 2))


def test_the_default_sensor_is_todays_vlp16_field_for_field():
    cfg = LidarConfig()
    assert cfg.model == "vlp-16" and cfg.ring_numbering == LOWEST_FIRST and cfg.band_deg == (-4.0, 4.0)
    assert cfg.elevations_deg == VLP16_DEG and cfg.rings == (6, 7, 8, 9)
    assert [cfg.elevations_deg[c] for c in cfg.rings] == [-3.0, -1.0, 1.0, 3.0]  # the paper's middle four
    assert (cfg.columns, cfg.max_range, cfg.min_range, cfg.range_noise_std) == (1800, 100.0, 0.0, 0.01)
    assert cfg == LidarConfig(elevations_deg=VLP16_DEG, rings=(6, 7, 8, 9))  # a table that is a VLP-16's names it
    assert make_world("clean").lidar.model == "vlp-16" and make_world("clean").lidar.range_noise_std == 0.0


@pytest.mark.parametrize("name", sorted(SENSOR_MODELS))
def test_every_built_in_loads_by_name_with_its_own_table(name):
    sensor = sensor_model(name)
    table = sensor.elevations_deg
    assert list(table) == sorted(set(table)) and 1 <= len(table) <= MAX_CHANNELS and sensor.source
    cfg = LidarConfig(model=name)
    assert cfg.elevations_deg == table and cfg.ring_numbering == sensor.ring_numbering
    assert (cfg.columns, cfg.max_range, cfg.min_range, cfg.range_noise_std) == (
        sensor.columns, sensor.max_range, sensor.min_range, sensor.range_noise_std)  # fmt: skip
    # the row map's channels: every one in the band (-4, +4) deg, and no other
    assert cfg.rings == channels_in_band(table, (-4.0, 4.0)) and cfg.rings
    assert all(-4.0 <= table[c] <= 4.0 for c in cfg.rings)
    assert all(not -4.0 <= e <= 4.0 for c, e in enumerate(table) if c not in cfg.rings)
    world = world_from_dict({"lidar": {"model": name, "mount_height": 0.5}})
    assert world.lidar == LidarConfig(model=name, mount_height=0.5)


def test_the_vendors_tables_are_the_ones_their_drivers_use():
    assert sensor_model("vlp-32c").elevations_deg[:4] == (-25.0, -15.639, -11.31, -8.843)
    assert sensor_model("hdl-32e").elevations_deg[::31] == (-30.67, 10.67)
    assert sensor_model("xt32").elevations_deg[::31] == (-16.0, 15.0)
    os1 = sensor_model("os1-128").elevations_deg
    assert os1[::127] == (-21.2, 21.2) and np.allclose(np.diff(os1), 42.4 / 127, atol=1e-3)  # uniform
    assert [sensor_model(n).ring_numbering for n in ("vlp-16", "os1-64", "xt32")] == [
        LOWEST_FIRST, HIGHEST_FIRST, HIGHEST_FIRST]  # fmt: skip


def test_a_sensor_named_in_a_world_file_round_trips_and_croprl_world_prints_it(tmp_path, capsys):
    path = tmp_path / "orchard_robot.yaml"
    path.write_text("lidar: {model: os1-128, mount_height: 0.5}\n")
    world = load_world(path)
    assert world.lidar.model == "os1-128" and len(world.lidar.rings) == 24 and world.lidar.columns == 1024
    assert world_from_dict(yaml.safe_load(yaml.safe_dump(world.to_dict()))) == world
    assert main(["world", str(path)]) == 0
    printed = tmp_path / "printed.yaml"
    printed.write_text(capsys.readouterr().out)
    assert load_world(printed) == world  # the printed tree names the world and its sensor whole


def test_a_model_keeps_what_its_world_chose_and_takes_the_rest():
    clean = world_from_dict({"base": "clean", "lidar": {"model": "xt32"}}).lidar
    assert clean.range_noise_std == 0.0 and clean.dropout_prob == 0.0  # the clean world's noise-free sensor
    assert clean.columns == 2000 and clean.ring_numbering == HIGHEST_FIRST  # the XT32's
    robust = world_from_dict({"base": "robust", "lidar": {"model": "os1-64"}}).lidar
    assert robust.range_noise_std == (0.0, 0.02) and robust.mount_height == (0.35, 0.45)
    band = world_from_dict({"lidar": {"band_deg": [-2.0, 2.0]}}).lidar
    assert band.rings == (7, 8)  # -1 and +1 deg


def test_a_users_own_table_keeps_working():
    mine = {"elevations_deg": [-10.0, -4.5, -1.5, 1.5, 4.5, 10.0], "rings": [2, 3], "columns": 900}
    cfg = world_from_dict({"lidar": mine}).lidar
    assert cfg.model == "custom" and cfg.rings == (2, 3) and cfg.columns == 900
    assert cfg.ring_numbering == LOWEST_FIRST and cfg.max_range == 100.0  # what a custom table leaves: a VLP-16's
    assert world_from_dict({"lidar": {"elevations_deg": mine["elevations_deg"]}}).lidar.rings == (2, 3)  # the band's
    assert world_from_dict({"lidar": {"elevations_deg": list(SENSOR_MODELS["hdl-32e"].elevations_deg)}}).lidar.model \
        == "hdl-32e"  # a built-in's table names the built-in


def test_ring_and_channel_in_both_numberings():
    channel = np.arange(64)
    assert np.array_equal(ring_of_channel(channel, 64, LOWEST_FIRST), channel)
    assert np.array_equal(ring_of_channel(channel, 64, HIGHEST_FIRST), 63 - channel)  # ouster-ros: ring 0 the top
    for numbering in (LOWEST_FIRST, HIGHEST_FIRST):
        assert np.array_equal(channel_of_ring(ring_of_channel(channel, 64, numbering), 64, numbering), channel)
    with pytest.raises(ValueError, match="ring_numbering"):
        ring_of_channel(channel, 64, "firing_order")


def test_a_scans_ring_field_is_the_vendors_number():
    vlp16 = LidarConfig()
    assert np.array_equal(ring_of_points(vlp16), np.tile(np.array([6, 7, 8, 9], np.uint16), 1800))  # as before
    os1 = LidarConfig(model="os1-64")
    ring, channel = ring_of_points(os1), channel_of_points(os1)
    assert ring.dtype == np.uint16 and len(ring) == os1.num_points
    assert np.array_equal(ring, 63 - channel) and list(channel[:12]) == list(range(26, 38))
    # the ring a driver writes names the same beam again: its elevation is the channel's
    elevation = np.asarray(os1.elevations_deg)[channel_of_ring(ring, 64, os1.ring_numbering)]
    assert np.array_equal(elevation, np.asarray(os1.elevations_deg)[channel])


@pytest.mark.parametrize(
    "lidar, key",
    [
        ({"model": "os9-128"}, "model"),
        ({"model": "custom"}, "model"),
        ({"band_deg": [2.0, 2.0]}, "band_deg"),
        ({"band_deg": [3.0, -3.0]}, "band_deg"),
        ({"band_deg": [30.0, 40.0]}, "band_deg"),  # holds no channel of a VLP-16
        ({"band_deg": [-4.0]}, "band_deg"),
        ({"ring_numbering": "firing_order"}, "ring_numbering"),
        ({"model": "os1-64", "elevations_deg": list(VLP16_DEG)}, "elevations_deg"),  # a model with another table
        ({"elevations_deg": [3.0, 1.0, -1.0]}, "elevations_deg"),
    ],
)
def test_a_bad_sensor_is_one_line_naming_its_key(lidar, key):
    with pytest.raises(ValueError) as refused:
        world_from_dict({"lidar": lidar})
    message = str(refused.value)
    assert message.startswith(f"world.lidar.{key}: LidarConfig.{key} ") and len(message.splitlines()) == 1, message
    assert len(message) < 300, message
    with pytest.raises(SettingError, match=key):
        LidarConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in lidar.items()})


def test_an_unknown_model_name_lists_the_known_ones():
    with pytest.raises(SettingError, match=r"lidar.model must be one of vlp-16, .*xt32, got 'os9'"):
        sensor_model("os9")


def test_set_names_a_model_as_a_world_file_would():
    from croprl.learn import presets

    lidar = presets.resolve("cpu", {"world.lidar.model": "os1-64"})["world"]["lidar"]
    assert lidar["ring_numbering"] == HIGHEST_FIRST and lidar["rings"] == list(range(26, 38))
    assert len(lidar["elevations_deg"]) == 64 and lidar["columns"] == 1024
    # a value given beside it stays, and so does one the world chose itself (clean: noise-free)
    overrides = {"world.lidar.model": "xt32", "world.lidar.columns": 1000}
    lidar = presets.resolve("cpu", overrides, world="clean")["world"]["lidar"]
    assert lidar["columns"] == 1000 and lidar["range_noise_std"] == 0.0
    with pytest.raises(ValueError, match=r"^world.lidar.elevations_deg: .*not the os1-64's table"):
        presets.resolve("cpu", {"world.lidar.model": "os1-64", "world.lidar.elevations_deg": [-1.0, 1.0]})
