"""The robot side: RowFollower, its watchdog, recorded data, `croprl replay`, the timing, and parity with the simulator.

One small random policy is exported once; the simulator drives a straight row with it and its scans
are recorded as a rosbag2 in the Velodyne layout (all 16 rings). Everything else reads that.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil

import numpy as np
import pytest
from PIL import Image

from croprl.cli import main
from croprl.deploy import STOP, DeployConfigError, RowFollower, ScanError, WatchdogConfig
from croprl.deploy.config import config_sha256, sha256_of
from croprl.deploy.pointcloud2 import xyz_ring
from croprl.deploy.recordings import RecordingError, read_scans, write_bag
from croprl.rowmap import row_map
from croprl.sim2robot.parity import compare
from deploy_support import MIN_SCANS, recording

FIRING_ORDER = np.array([0, 2, 4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15])  # laser id -> ring, VLP-16 packets


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    shared = recording(tmp_path_factory)
    return shared.record, shared.onnx_path, shared.json_path, shared.scans


def _xyz(scan):
    return xyz_ring(scan.cloud)


# -- parity -------------------------------------------------------------------------------------


def test_replayed_bag_gives_the_simulators_row_maps_and_omega(sim):
    record, onnx_path, _, _ = sim
    result = compare(record, onnx_path)
    assert result["scans"] == len(record.omega) >= MIN_SCANS
    assert result["identical_row_maps"] == result["scans"]
    assert result["stops"] == 0
    assert result["max_abs_delta_omega"] < 1e-5


def test_a_policy_in_units_of_the_row_spacing_drives_at_its_fields_spacing(tmp_path):
    """A policy whose row maps are in units of the row spacing, on 0.85 m rows: told the field's
    spacing, the robot's replay makes the simulator's maps and commands; not told it, the follower
    is refused at start, naming the setting."""
    from croprl.learn.export import export_policy
    from croprl.learn.random_policy import small_checkpoint
    from croprl.sim2robot.parity import record_sim

    checkpoint = small_checkpoint(
        tmp_path / "policy.pt", seed=3, field={"amplitude": 0.0, "row_spacing": 0.85},
        row_map={"spacing_reference": 0.70},
    )
    onnx_path, json_path = export_policy(checkpoint, tmp_path / "export")
    assert json.loads(json_path.read_text())["row_map"]["spacing_reference"] == 0.70
    record = record_sim(checkpoint, tmp_path / "bag", scans=12)
    assert record.row_spacing == 0.85
    result = compare(record, onnx_path)
    assert result["identical_row_maps"] == result["scans"] == len(record.omega) >= 10
    assert result["max_abs_delta_omega"] < 1e-5
    with pytest.raises(DeployConfigError, match="give the field's row spacing"):
        RowFollower(onnx_path)
    with pytest.raises(DeployConfigError, match=r"row_spacing: must be a number in \[0.3, 5\] m, got -0.85"):
        RowFollower(onnx_path, row_spacing=-0.85)
    # at another spacing the same scan is another map: the setting matters
    xyz, ring = xyz_ring(next(iter(read_scans(record.bag))).cloud)
    wrong = RowFollower(onnx_path, row_spacing=0.70).preprocess(xyz, ring)
    assert not np.array_equal(wrong, record.maps[0])


def test_db3_and_mcap_and_both_velodyne_layouts_replay_alike(sim, tmp_path):
    record, onnx_path, _, scans = sim
    recorded = [(s.stamp, *_xyz(s)) for s in scans]
    omegas = {}
    for storage, layout in (("sqlite3", "velodyne"), ("mcap", "velodyne-pcl")):
        bag = write_bag(tmp_path / f"{storage}-{layout}", recorded, storage=storage, layout=layout)
        follower = RowFollower(onnx_path)
        omegas[storage] = [follower.step(s.cloud, stamp=s.stamp).omega for s in read_scans(bag)]
    assert (tmp_path / "sqlite3-velodyne" / "sqlite3-velodyne.db3").is_file()
    np.testing.assert_array_equal(omegas["sqlite3"], omegas["mcap"])
    np.testing.assert_allclose(omegas["mcap"], record.omega, atol=1e-5)


def test_croprl_replay_writes_csv_and_gif(sim, tmp_path):
    record, onnx_path, _, _ = sim
    prefix = tmp_path / "out" / "field"
    args = ["replay", str(record.bag), "--topic", "/velodyne_points", "--policy", str(onnx_path)]
    assert main([*args, "--out", str(prefix), "--gif-frames", "8"]) == 0
    with open(tmp_path / "out" / "field.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(record.omega)
    np.testing.assert_allclose([float(r["omega_radps"]) for r in rows], record.omega, atol=1e-5)
    assert all(r["stop_reason"] == "" and float(r["v_mps"]) == 0.563 for r in rows)
    assert Image.open(tmp_path / "out" / "field.gif").n_frames == 8


# -- RowFollower ----------------------------------------------------------------------------------


def test_history_is_the_last_tau_maps_oldest_first(sim):
    _, onnx_path, _, scans = sim
    follower = RowFollower(onnx_path)
    first = follower.step(scans[0].cloud)
    maps = [follower.last_map]
    assert np.array_equal(follower.history, np.repeat(maps[0][None], 3, axis=0))  # filled with the first map
    for scan in scans[1:4]:
        command = follower.step(scan.cloud)
        maps.append(follower.last_map)
    np.testing.assert_array_equal(follower.history, np.stack(maps[-3:]))
    action = follower.act(np.stack(maps[-3:]).reshape(1, -1))[0, 0]
    assert command.omega == pytest.approx(np.clip(action, -1, 1) * 1.2, abs=1e-7)
    assert first.v == 0.563


def test_without_a_ring_field_channels_come_from_elevation(sim):
    _, onnx_path, _, scans = sim
    xyz, ring = _xyz(scans[5])
    follower = RowFollower(onnx_path)
    with_ring = follower.preprocess(xyz, ring)
    np.testing.assert_array_equal(follower.preprocess(xyz), with_ring)  # plain N x 3
    no_ring_field = scans[5].cloud[["x", "y", "z", "intensity"]]
    np.testing.assert_array_equal(follower.preprocess(no_ring_field), with_ring)
    middle = np.isin(ring, [6, 7, 8, 9])
    np.testing.assert_array_equal(with_ring, row_map(xyz[middle]))  # exactly the middle four rings


def test_a_driver_numbering_lasers_in_firing_order_is_refused(sim):
    _, onnx_path, _, scans = sim
    xyz, ring = _xyz(scans[5])
    firing_id = np.argsort(FIRING_ORDER)[ring]  # what a raw-packet driver would call each laser
    follower = RowFollower(onnx_path)
    with pytest.raises(ScanError, match="disagrees with the points' elevation"):
        follower.preprocess(xyz, firing_id)
    assert follower.step(xyz, firing_id) == STOP
    assert follower.stop_code == "ring_mismatch" and "numbers lasers differently" in follower.stop_reason


@pytest.mark.parametrize(
    ("points", "ring", "reason"),
    [
        (np.full((100, 3), np.nan, np.float32), None, "^no_points: the scan holds no returns"),
        (np.array([[np.inf, 0, 0], [1, np.nan, 0]], np.float32), None, "^no_points: "),
        (np.zeros((0, 3), np.float32), None, "^no_points: "),
        (np.zeros((500, 3), np.float32), None, "^no_points: .*at the origin"),  # an organized cloud's "no return"
        (np.zeros((10, 4), np.float32), None, r"^malformed_scan: .*shape \(N, 3\)"),
        (np.ones((10, 3), np.int32), None, "^malformed_scan: .*floating point"),
        ([[1.0, 0.0, 0.0]], None, "^malformed_scan: .*NumPy array"),
        (np.ones((10, 3), np.float32), np.zeros(9, np.int64), "^malformed_scan: .*one per point"),
        (np.ones((10, 3), np.float32), np.zeros(10, bool), "^malformed_scan: .*integers"),
        (np.zeros(5, dtype=[("x", "f4"), ("y", "f4")]), None, "^malformed_scan: .*no 'z' field"),
        (np.zeros(5, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("ring", "f4")]), None, "^malformed_scan: .*ring"),
    ],
)
def test_unusable_scans_stop_the_robot_and_say_why(sim, points, ring, reason):
    _, onnx_path, _, scans = sim
    follower = RowFollower(onnx_path)
    follower.step(scans[0].cloud)
    assert follower.step(points, ring) == STOP
    assert re.search(reason, follower.stop_reason), follower.stop_reason
    assert follower.history is None  # the next good scan starts a fresh history
    assert follower.step(scans[1].cloud).v == 0.563 and follower.stop_reason is None and follower.stop_code is None


def test_a_cloud_without_middle_channel_points_stops(sim):
    _, onnx_path, _, scans = sim
    xyz, ring = _xyz(scans[5])
    outer = ~np.isin(ring, [6, 7, 8, 9])
    follower = RowFollower(onnx_path)
    assert follower.step(xyz[outer], ring[outer]) == STOP
    assert follower.stop_code == "few_points" and "no points on the policy's channels" in follower.stop_reason
    few = np.isin(ring, [7]) & (np.arange(len(ring)) % 50 == 0)
    assert follower.step(xyz[few], ring[few]) == STOP
    assert follower.stop_code == "few_points" and "a partial or broken scan" in follower.stop_reason


def test_nan_and_inf_points_among_good_ones_are_ignored(sim):
    _, onnx_path, _, scans = sim
    xyz, ring = _xyz(scans[5])
    follower = RowFollower(onnx_path)
    clean = follower.preprocess(xyz, ring)
    dirty = xyz.copy()
    dirty[::97] = np.nan
    dirty[1::97, 0] = np.inf
    keep = np.ones(len(xyz), bool)
    keep[::97] = keep[1::97] = False
    np.testing.assert_array_equal(follower.preprocess(dirty, ring), follower.preprocess(xyz[keep], ring[keep]))
    assert np.abs(follower.preprocess(dirty, ring) - clean).sum() <= 0.25 * 60  # a few cells at most


def test_the_watchdog_stops_when_scans_stop_arriving(sim):
    _, onnx_path, _, scans = sim
    follower = RowFollower(onnx_path, WatchdogConfig(scan_timeout=0.3))
    assert follower.check(now=0.0) == STOP and follower.stop_reason.startswith("no_scan_yet: no usable scan yet")
    assert follower.step(scans[0].cloud, stamp=10.0).v > 0
    assert follower.check(now=10.2) is None  # fresh enough
    assert follower.check(now=10.5) == STOP
    assert "scan_timeout: no usable scan within scan_timeout = 0.3 s" == follower.stop_reason
    assert follower.step(scans[1].cloud, stamp=10.4).v > 0  # driving again, from a fresh history
    assert np.array_equal(follower.history[0], follower.history[-1])
    assert follower.step(scans[2].cloud, stamp=10.4) == STOP  # a repeated stamp
    assert follower.stop_code == "stale_stamp" and "is not after the newest one seen" in follower.stop_reason


def test_a_gap_between_scans_restarts_the_history(sim):
    _, onnx_path, _, scans = sim
    follower = RowFollower(onnx_path, WatchdogConfig(scan_timeout=0.3))
    for k in range(3):
        follower.step(scans[k].cloud, stamp=0.1 * k)
    assert not np.array_equal(follower.history[0], follower.history[-1])
    follower.step(scans[3].cloud, stamp=5.0)
    assert all(np.array_equal(m, follower.last_map) for m in follower.history)


# -- bad files ----------------------------------------------------------------------------------


def test_a_corrupt_onnx_file_or_a_json_that_does_not_fit_are_refused(sim, tmp_path):
    _, onnx_path, json_path, _ = sim
    bad = tmp_path / "bad"
    shutil.copytree(onnx_path.parent, bad)
    (bad / "policy.onnx").write_bytes(onnx_path.read_bytes()[:1000])
    with pytest.raises(DeployConfigError, match="does not match"):
        RowFollower(bad / "policy.onnx")  # the JSON names another model
    body = json.loads(json_path.read_text())
    (bad / "policy.json").write_text(_signed({**body, "model_sha256": sha256_of(bad / "policy.onnx")}))
    with pytest.raises(DeployConfigError, match="not a loadable ONNX model"):
        RowFollower(bad / "policy.onnx")
    (bad / "policy.onnx").write_bytes(onnx_path.read_bytes())
    (bad / "policy.json").write_text(_signed({**body, "history": 2, "observation_size": 1800}))
    with pytest.raises(DeployConfigError, match=r"takes input .* describes \(batch, 1800\)"):
        RowFollower(bad / "policy.onnx")
    (bad / "policy.json").write_text(_signed({**body, "history": 2}))
    with pytest.raises(DeployConfigError, match="observation_size 2700 != history 2"):
        RowFollower(bad)
    (bad / "policy.json").write_text("{not json")
    with pytest.raises(DeployConfigError, match="not a readable deployment JSON"):
        RowFollower(bad)
    with pytest.raises(DeployConfigError, match="trained at 0.40 m"):
        RowFollower(onnx_path, mount_height=0.6)


def _signed(body: dict) -> str:
    """`body` as JSON with the digest `croprl export` would have given it: only its content can be wrong."""
    return json.dumps({**body, "config_sha256": config_sha256(body)})


def _edited(body: dict, entry: str, value) -> dict:
    """A deep copy of `body` with `entry` ("sensor.rings") set to `value`, or removed for value DELETE."""
    body = json.loads(json.dumps(body))
    *parents, key = entry.split(".")
    inner = body
    for parent in parents:
        inner = inner[parent]
    if value is DELETE:
        del inner[key]
    else:
        inner[key] = value
    return body


DELETE = object()
VLP16_DEG = [float(e) for e in range(-15, 16, 2)]


@pytest.mark.parametrize(
    ("entry", "value", "refusal"),
    [
        ("speed", "0.5", r"speed: must be a number in \(0, 3\] m/s, got the str '0.5'"),
        ("speed", True, r"speed: must be a number .*, got the bool True"),
        ("speed", DELETE, "speed: missing"),
        ("omega_max", math.inf, r"omega_max: must be a number in \(0, 6.28319\] rad/s, got inf"),
        ("history", 3.0, r"history: must be a whole number in \[1, 100\], got 3.0"),
        ("sensor.mount_height", math.nan, r"sensor.mount_height: must be a number in \[0.15, 3\] m, got nan"),
        ("sensor.mount_height", 40.0, r"sensor.mount_height: .*got 40.0"),
        ("sensor.rings", [6, 6, 7, 8], r"sensor.rings: must be ascending without repeats, got \[6, 6, 7, 8\]"),
        ("sensor.rings", [6, 7, 8, 16], r"sensor.rings: \[6, 7, 8, 16\] must index sensor.elevations_deg"),
        ("sensor.rings", [6, 7.0, 8, 9], r"sensor.rings\[1\]: must be a whole number"),
        ("sensor.rings", [], "sensor.rings: must be a non-empty list"),
        ("sensor.elevations_deg", VLP16_DEG[::-1], "sensor.elevations_deg: must ascend with the ring number"),
        ("sensor.elevations_deg", [*VLP16_DEG[:-1], math.inf], r"sensor.elevations_deg\[15\]: .*got inf"),
        ("sensor.min_range", 200.0, "sensor.min_range: 200.0 must be below max_range 100.0"),
        ("sensor.mount_z", 0.4, "sensor.mount_z: unknown entry"),
        ("sensor.model", "os1-65", r"sensor.model: must be one of vlp-16, .*os1-128, .*custom, got 'os1-65'"),
        ("sensor.model", "os1-64", r"sensor.elevations_deg: not the os1-64's table \(64 channels"),  # a VLP-16's
        ("sensor.model", None, "sensor.model: must be a non-empty string, got None"),  # only its absence derives it
        ("sensor.ring_numbering", "top_first", "sensor.ring_numbering: must be one of lowest_first, highest_first"),
        ("sensor.sector_deg", [90.0, 90.0], r"sensor.sector_deg: must be \[from, to\] spanning more than 0"),
        ("sensor.sector_deg", [-90.0], r"sensor.sector_deg: must be \[from, to\]"),
        ("sensor.sector_deg", [0.0, 400.0], r"sensor.sector_deg\[1\]: must be a number in \[-360, 360\] deg"),
        ("sensor.sector_deg", "front", "sensor.sector_deg: must be a non-empty list"),
        ("sensor", [0.4], "sensor: must be an object"),
        ("row_map.voxel_size", "0.1", r"row_map.voxel_size: must be a number .*got the str '0.1'"),
        ("row_map.x_length", 2.95, "RowMapConfig.x_length = 2.95 m is not a whole number"),  # RowMapConfig's own
        ("row_map.cells", 30, "row_map.cells: unknown entry"),
        ("spead", 0.5, r"spead: unknown entry \(known: row_map, sensor, history, speed"),
        ("model_file", "../policy.onnx", "model_file: must be a file name beside the JSON"),
        ("model_sha256", "abc", "model_sha256: must be 64 lowercase hex digits"),
    ],
)
def test_every_entry_of_the_json_has_its_type_and_range(sim, tmp_path, entry, value, refusal):
    _, onnx_path, json_path, _ = sim
    shutil.copy(onnx_path, tmp_path)
    (tmp_path / "policy.json").write_text(_signed(_edited(json.loads(json_path.read_text()), entry, value)))
    with pytest.raises(DeployConfigError) as refused:
        RowFollower(tmp_path)
    message = str(refused.value)
    assert message.startswith(f"{tmp_path / 'policy.json'}: ") and "\n" not in message, message
    assert re.search(refusal, message), message


def test_the_json_is_refused_once_edited_and_read_however_it_is_laid_out(sim, tmp_path, capsys):
    _, onnx_path, json_path, _ = sim
    shutil.copy(onnx_path, tmp_path)
    text, body = json_path.read_text(), json.loads(json_path.read_text())
    written = tmp_path / "policy.json"
    written.write_text(text.replace('"speed": 0.563', '"speed": 0.9'))
    with pytest.raises(DeployConfigError, match="policy.json was edited after export: .*export the policy again"):
        RowFollower(tmp_path)
    written.write_text(text.replace("{", '{"speed": 0.563, ', 1))  # json.loads would keep the last "speed"
    with pytest.raises(DeployConfigError, match="policy.json: entry 'speed' appears twice"):
        RowFollower(tmp_path)
    written.write_text(json.dumps(body, sort_keys=True))  # another layout, the same content: the same digest
    assert RowFollower(tmp_path).config == RowFollower(onnx_path).config
    integers = _edited(_edited(body, "sensor.max_range", 100), "sensor.mount_x", 0)  # JSON's 100 is 100.0
    written.write_text(_signed(integers))
    assert RowFollower(tmp_path).config.sensor.max_range == 100.0
    assert isinstance(RowFollower(tmp_path).config.sensor.mount_x, float)
    # written before the digest: read (its entries checked all the same), with a warning once per file
    written.write_text(json.dumps({key: value for key, value in body.items() if key != "config_sha256"}))
    capsys.readouterr()
    assert RowFollower(tmp_path).config == RowFollower(tmp_path).config == RowFollower(onnx_path).config
    warnings = capsys.readouterr().err
    assert warnings.count("carries no config_sha256") == 1 and "export the policy again" in warnings, warnings
    written.write_text(json.dumps(_edited(_edited(body, "config_sha256", DELETE), "sensor.rings", [6, 6, 7, 8])))
    with pytest.raises(DeployConfigError, match="sensor.rings: must be ascending without repeats"):
        RowFollower(tmp_path)


def test_truncated_or_corrupt_bags_are_clear_errors(sim, tmp_path, capsys):
    record, onnx_path, _, _ = sim
    broken = tmp_path / "broken"
    shutil.copytree(record.bag, broken)
    mcap = next(broken.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    with pytest.raises(RecordingError):
        list(read_scans(broken))
    mcap.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    with pytest.raises(RecordingError):
        list(read_scans(broken))
    assert main(["replay", str(broken), "--policy", str(onnx_path)]) == 2
    assert "croprl replay: error:" in capsys.readouterr().err
    with pytest.raises(RecordingError, match="no PointCloud2 topic /points"):
        list(read_scans(record.bag, topic="/points"))
    with pytest.raises(RecordingError, match="does not exist"):
        list(read_scans(tmp_path / "nothing"))


def test_pcd_files_replay_like_the_bag(sim, tmp_path):
    import pypcd4

    _, onnx_path, _, scans = sim
    for k, scan in enumerate(scans[:4]):
        xyz, ring = _xyz(scan)
        columns = [xyz[:, 0], xyz[:, 1], xyz[:, 2], ring.astype(np.uint16)]
        types = (np.float32, np.float32, np.float32, np.uint16)
        pc = pypcd4.PointCloud.from_points(columns, ("x", "y", "z", "ring"), types)
        pc.save(tmp_path / f"scan{k:03d}.pcd")
    from_pcd, from_bag = RowFollower(onnx_path), RowFollower(onnx_path)
    got = [from_pcd.step(s.cloud, stamp=s.stamp).omega for s in read_scans(tmp_path)]
    want = [from_bag.step(s.cloud).omega for s in scans[:4]]
    assert got == want
    (tmp_path / "junk.pcd").write_text("VERSION nonsense\n")
    with pytest.raises(RecordingError, match="not a readable .pcd"):
        list(read_scans(tmp_path / "junk.pcd"))


# -- the benchmark --------------------------------------------------------------------------------


def test_the_benchmark_times_recorded_and_simulated_scans(sim):
    from croprl.deploy.bench import measure
    from croprl.sim2robot.bench import sim_clouds

    _, onnx_path, _, scans = sim
    keys = {"points_per_scan", "repeats", "median_ms", "p99_ms", "decode_median_ms", "target_ms", "pass"}
    recorded = measure(onnx_path, [s.cloud for s in scans], repeats=20, warmup=2)
    no_ring = measure(onnx_path, [s.cloud[["x", "y", "z"]] for s in scans[:3]], repeats=5, warmup=0)
    simulated = measure(onnx_path, sim_clouds(count=2), repeats=10, warmup=2)
    for result in (recorded, no_ring, simulated):
        assert set(result) == keys and result["median_ms"] > 0
    assert simulated["points_per_scan"] > 15_000  # full 16-ring revolutions, misses dropped


def test_the_benchmark_on_a_missing_recording_is_one_line(tmp_path, capsys):
    from croprl.deploy.bench import main as bench

    assert bench([str(tmp_path / "policy.onnx"), str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err
