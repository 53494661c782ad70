"""The robot side of other LiDARs and mounts: the policy's own sensor table, ring numbering and sector.

A policy for another sensor is the recording's ONNX model with another sensor section in its
policy.json (`deploy_support.policy_for`; the model reads row maps only). The real frame is an
Ouster OS1-128's (../shared/real/orchard_os1_128, made by someone else): no ring field, its points in
ouster-ros' sensor frame, in Ouster's row-major order (the top beam's points first, each beam one run
of azimuths from +90 to -90 deg), so that its true channels can be read off the order.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from croprl.cli import main
from croprl.deploy import RowFollower
from croprl.deploy.beams import SIMULATED, cylindrical, elevations_from, find_beams
from croprl.deploy.channels import ChannelTable, read_channels
from croprl.deploy.config import DeployConfig, SensorConfig, config_sha256
from croprl.deploy.coverage import sectors_seen
from croprl.deploy.ground import GroundCheck, measure_ground
from croprl.deploy.recordings import read_pcd
from croprl.world.sensors import SENSOR_MODELS, ring_of_channel, sensor_model
from deploy_support import MOUNT, azimuth_deg, policy_for, recording, synthetic_scan

ORCHARD = Path(__file__).resolve().parents[2] / "shared" / "real" / "orchard_os1_128" / "orchard.pcd"
ORCHARD_MOUNT = 0.77  # m, the orchard OS1-128's beams above its ground, as the ground check measures them
needs_orchard = pytest.mark.skipif(not ORCHARD.is_file(), reason=f"the real frame {ORCHARD} is not here")


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return recording(tmp_path_factory)


@pytest.fixture(scope="module")
def orchard():
    """The frame's (N, 3) float32 points and each point's true channel (0 the lowest beam), from its order."""
    cloud = read_pcd(ORCHARD).cloud
    xyz = np.stack([cloud[k] for k in "xyz"], axis=1)
    beam = np.concatenate(([0], np.cumsum(np.diff(azimuth_deg(xyz)) > 5.0)))  # a new beam where azimuth jumps back
    assert beam[-1] == 127  # 128 beams, top first
    return xyz, 127 - beam


def _table(model: str, **sensor) -> ChannelTable:
    table = sensor_model(model).elevations_deg
    return ChannelTable.of(SensorConfig(table, (0,), 0.0, 100.0, 0.0, 0.0, MOUNT, model=model, **sensor))


# -- policy.json -----------------------------------------------------------------------------------


def test_export_writes_the_sensors_model_numbering_and_sector(rec):
    sensor = json.loads(rec.json_path.read_text())["sensor"]
    assert (sensor["model"], sensor["ring_numbering"], sensor["sector_deg"]) == ("vlp-16", "lowest_first", [-180, 180])


def test_an_old_policy_json_reads_as_a_vlp16_that_sees_the_whole_circle(rec, tmp_path):
    body = json.loads(rec.json_path.read_text())
    for key in ("model", "ring_numbering", "sector_deg"):  # a policy.json from before them
        del body["sensor"][key]
    body["config_sha256"] = config_sha256(body)
    (tmp_path / "policy.json").write_text(json.dumps(body))
    (tmp_path / "policy.onnx").write_bytes(rec.onnx_path.read_bytes())
    old = DeployConfig.read(tmp_path / "policy.json")
    assert old == DeployConfig.read(rec.json_path)  # exactly today's VLP-16, lowest ring first, full circle
    assert (old.sensor.model, old.sensor.ring_numbering, old.sensor.sector_deg) == (
        "vlp-16", "lowest_first", (-180.0, 180.0),
    )  # fmt: skip
    xyz, ring = rec.xyz_ring(5)
    today = RowFollower(rec.json_path).preprocess(xyz, ring)
    np.testing.assert_array_equal(RowFollower(tmp_path).preprocess(xyz, ring), today)
    own = SensorConfig((-10.0, -5.0, 0.0, 5.0), (2,), 0.0, 50.0, 0.0, 0.0, MOUNT)  # a table of one's own
    assert (own.model, own.ring_numbering) == ("custom", "lowest_first")


# -- ring numbering --------------------------------------------------------------------------------


def test_an_ouster_numbered_scan_selects_the_policys_channels(rec, tmp_path):
    table = sensor_model("os1-64").elevations_deg
    xyz, channel = synthetic_scan(table, columns=1024)
    ring = ring_of_channel(channel, 64, "highest_first")  # ouster-ros: ring 0 is the top beam
    assert ring[channel == 63].max() == 0 and ring[channel == 0].min() == 63
    follower = RowFollower(policy_for(rec, tmp_path / "os1", "os1-64"))
    got = read_channels(xyz, ring, ChannelTable.of(follower.config.sensor))
    np.testing.assert_array_equal(got.channel, channel)
    np.testing.assert_array_equal(read_channels(xyz, None, ChannelTable.of(follower.config.sensor)).channel, channel)
    follower.step(xyz, ring)
    assert follower.stop_code == "sparse_row_map", follower.stop_reason  # every check before it passed


@pytest.mark.parametrize(
    ("model", "scan_numbering", "policy_numbering"),
    [
        ("os1-64", "highest_first", "lowest_first"),  # an Ouster's rings read as a Velodyne's
        ("vlp-16", "highest_first", "lowest_first"),  # a VLP-16 whose driver numbers from the top
        ("os1-128", "lowest_first", None),  # an Ouster whose rings were renumbered from the bottom
    ],
)
def test_a_ring_field_in_the_other_numbering_is_a_ring_mismatch(rec, tmp_path, model, scan_numbering, policy_numbering):
    table = sensor_model(model).elevations_deg
    xyz, channel = synthetic_scan(table, columns=1024)
    ring = ring_of_channel(channel, len(table), scan_numbering)
    follower = RowFollower(policy_for(rec, tmp_path / "p", model, ring_numbering=policy_numbering))
    follower.step(xyz, ring)
    assert follower.stop_code == "ring_mismatch", follower.stop_reason
    assert f"ring_numbering {follower.config.sensor.ring_numbering}" in follower.stop_reason
    follower.step(xyz)  # without the ring field the elevations name the channels
    assert follower.stop_code == "sparse_row_map", follower.stop_reason


# -- the real OS1-128 frame ------------------------------------------------------------------------


@needs_orchard
def test_the_orchard_frames_beams_are_seen_from_where_they_start(orchard):
    xyz, _ = orchard
    returns = np.ones(len(xyz), dtype=bool)
    horizontal, z = cylindrical(xyz, returns)
    table = _table("os1-128")
    sensor_frame = table.origins[-1]
    assert (sensor_frame.radius, sensor_frame.height) == (0.015806, 0.038195)
    # from the frame's origin a beam's elevation depends on the range (38 mm are 1.1 deg at 2 m): no peaks
    smeared, _ = find_beams(elevations_from(horizontal, z, SIMULATED), returns, 0.334, 128)
    centres, beam = find_beams(elevations_from(horizontal, z, sensor_frame), returns, 0.334, 128)
    assert len(smeared) < 64 and len(centres) == 128 and (beam >= 0).all()
    # the unit's own beams: 42.46 deg (the OS1's 42.4), 0.24-0.36 deg apart, up to 0.67 deg off the uniform table
    assert centres[0] == pytest.approx(-21.44, abs=0.01) and centres[-1] == pytest.approx(21.02, abs=0.01)
    assert np.abs(centres - np.asarray(sensor_model("os1-128").elevations_deg)).max() == pytest.approx(0.67, abs=0.01)


@needs_orchard
def test_the_orchard_frame_is_read_as_an_os1_128s_beam_by_beam(orchard):
    xyz, truth = orchard
    table = _table("os1-128")
    got = read_channels(xyz, None, table)
    np.testing.assert_array_equal(got.channel, truth)
    assert got.origin == table.origins[-1]  # ouster-ros' sensor frame
    ring = ring_of_channel(truth, 128, "highest_first")  # as ouster-ros would have numbered them
    with_ring = read_channels(xyz, ring, table)
    np.testing.assert_array_equal(with_ring.channel, truth)
    assert with_ring.origin == got.origin
    lifted = xyz - np.array([0.0, 0.0, got.origin.height], dtype=np.float32)
    ground = measure_ground(lifted, got.channel, table.elevations_deg)
    assert ground.height == pytest.approx(ORCHARD_MOUNT, abs=0.005) and ground.tilt_deg < 1.0


def _replayed(policy: Path, out: Path) -> list[dict]:
    assert main(["replay", str(ORCHARD), "--policy", str(policy), "--out", str(out), "--no-gif"]) == 0
    with open(out.with_suffix(".csv")) as handle:
        return list(csv.DictReader(handle))


@needs_orchard
@pytest.mark.parametrize(
    ("model", "sensor", "code"),
    [
        # read as its own sensor's; a full-circle policy then finds the front half only (the frame is cropped)
        ("os1-128", {}, "partial_revolution"),
        # a front-half policy at the orchard's mount reads it through: nothing in the maize row map's window
        ("os1-128", {"sector_deg": (-90.0, 90.0), "mount_height": ORCHARD_MOUNT}, "sparse_row_map"),
        ("os1-128", {"sector_deg": (-90.0, 90.0)}, "mount_height"),  # a policy trained at 0.40 m
        ("os1-64", {"sector_deg": (-90.0, 90.0), "mount_height": ORCHARD_MOUNT}, "sensor_mismatch"),
        ("os1-32", {}, "sensor_mismatch"),
        ("vlp-16", {}, "sensor_mismatch"),
        ("vlp-32c", {}, "sensor_mismatch"),
        ("hdl-32e", {}, "sensor_mismatch"),
        ("xt32", {}, "sensor_mismatch"),
    ],
)
def test_croprl_replay_reads_the_orchard_frame_as_an_os1_128s_only(rec, tmp_path, model, sensor, code):
    (row,) = _replayed(policy_for(rec, tmp_path / "policy", model, **sensor), tmp_path / "replay")
    assert row["stop_code"] == code, row["stop_reason"]
    if model == "os1-64":
        assert "0.67 deg apart: another sensor, with more beams" in row["stop_reason"]


def test_every_built_in_is_refused_another_built_ins_scan(rec, tmp_path):
    policies = {name: ChannelTable.of(RowFollower(policy_for(rec, tmp_path / name, name)).config.sensor)
                for name in SENSOR_MODELS}  # fmt: skip
    for scanned, model in SENSOR_MODELS.items():
        xyz, channel = synthetic_scan(model.elevations_deg, columns=1024)
        for name, table in policies.items():
            if name == scanned:
                np.testing.assert_array_equal(read_channels(xyz, None, table).channel, channel)
            else:
                with pytest.raises(Exception, match="sensor_mismatch") as refused:
                    read_channels(xyz, None, table)
                assert refused.value.code == "sensor_mismatch", (scanned, name)


# -- the ground check and the sector ---------------------------------------------------------------


def test_the_ground_check_reads_the_sensors_own_downward_beams():
    for name, model in SENSOR_MODELS.items():
        table = np.asarray(model.elevations_deg)
        downward = GroundCheck().rings(table)[:-1]
        assert downward.any() and (table[downward] <= -9.0).all() and (table[~downward] > -9.0).all(), name
        xyz, channel = synthetic_scan(table, columns=1024, height=0.5)
        ground = measure_ground(xyz, read_channels(xyz, None, _table(name)).channel, table)
        assert ground.height == pytest.approx(0.5, abs=1e-3) and ground.tilt_deg < 0.1, name


def test_the_sectors_a_mount_leaves_are_those_wholly_inside_it():
    azimuths = -180 + 10 * np.arange(36)  # each sector's start
    assert (sectors_seen(36) == np.ones(36, dtype=bool)).all()
    assert list(azimuths[sectors_seen(36, (-90.0, 90.0))]) == list(range(-90, 90, 10))  # the front half
    assert list(azimuths[sectors_seen(36, (90.0, -90.0))]) == [*range(-180, -90, 10), *range(90, 180, 10)]  # wraps
    assert np.count_nonzero(sectors_seen(36, (-160.0, 160.0))) == 32  # all but a mast 40 deg wide behind
    assert list(azimuths[sectors_seen(36, (-4.0, 4.0))]) == [0]  # narrower than a sector: the one at its middle


@pytest.mark.parametrize(
    ("sector", "keep", "code"),
    [
        ((-90.0, 90.0), lambda az: np.abs(az) < 90, None),  # a front-half sensor: its empty rear is no fault
        ((-90.0, 90.0), lambda az: np.abs(az) < 45, "partial_revolution"),  # half its own sector
        ((-160.0, 160.0), lambda az: np.abs(az) < 160, None),  # a mast hiding 40 deg behind
        ((-160.0, 160.0), lambda az: np.abs(az) < 100, "partial_revolution"),  # 200 of its 320 deg
        ((-180.0, 180.0), lambda az: np.abs(az) < 90, "partial_revolution"),  # a full-circle policy, as before
    ],
)
def test_coverage_is_measured_against_the_policys_sector(rec, tmp_path, sector, keep, code):
    xyz, ring = rec.xyz_ring(5)
    kept = keep(azimuth_deg(xyz))
    follower = RowFollower(policy_for(rec, tmp_path / "p", sector_deg=sector))
    follower.step(xyz[kept], ring[kept])
    assert follower.stop_code == code, follower.stop_reason
    if code is not None:
        assert f"of the policy's sector (azimuth {sector[0]:+g} to {sector[1]:+g} deg" in follower.stop_reason or (
            sector == (-180.0, 180.0) and "of the revolution" in follower.stop_reason
        )
    else:
        assert follower.last_report.coverage >= 0.9


def test_returns_outside_the_policys_sector_are_not_read(rec, tmp_path):
    xyz, ring = rec.xyz_ring(5)
    inside = np.abs(azimuth_deg(xyz)) <= 60  # the row map's window reaches 90 deg to each side
    narrow = RowFollower(policy_for(rec, tmp_path / "narrow", sector_deg=(-60.0, 60.0)))
    np.testing.assert_array_equal(narrow.preprocess(xyz, ring), narrow.preprocess(xyz[inside], ring[inside]))
    assert (narrow.preprocess(xyz, ring) != RowFollower(rec.json_path).preprocess(xyz, ring)).any()
