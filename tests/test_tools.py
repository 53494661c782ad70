"""The user-facing tools: `croprl scan`, `croprl bench`, `croprl train`."""

import json

import numpy as np
import pytest
import torch

from croprl.cli import main


def test_scan_writes_the_documented_npz(tmp_path):
    out = tmp_path / "scan.npz"
    assert main(["scan", "--x", "10", "--y", "0.05", "--yaw", "0.1", "--seed", "4", "--out", str(out), "--png"]) == 0
    scan = np.load(out)
    # by default the whole sensor, as a robot's VLP-16 sends it: 16 rings x 1800 columns
    assert scan["points"].shape == (28800, 3) and scan["points"].dtype == np.float32
    assert scan["ring"].shape == (28800,) and scan["ring"].dtype == np.uint16
    assert list(scan["rings"]) == list(range(16)) and list(np.unique(scan["ring"])) == list(range(16))
    assert list(scan["row_map_rings"]) == [6, 7, 8, 9]
    assert scan["row_map"].shape == (30, 30)
    assert scan["plants"].shape[1] == 4 and len(scan["plants"]) > 100
    assert scan["leaves"].shape[1:] == (4, 3) and len(scan["leaves"]) == 4 * len(scan["plants"])
    assert np.allclose(scan["pose"], [10, 0.05, 0.1]) and float(scan["sensor_height"]) == pytest.approx(0.40)
    # every plant is within the sensor's range
    d = np.hypot(scan["plants"][:, 0] - 10, scan["plants"][:, 1] - 0.05)
    assert d.max() <= 100.0 + scan["plants"][:, 2].max()
    assert (tmp_path / "scan.png").stat().st_size > 10_000


def test_scan_noise_free_and_clean_world(tmp_path):
    out = tmp_path / "clean.npz"
    assert main(["scan", "--world", "clean", "--amplitude", "0", "--x", "5", "--out", str(out)]) == 0
    clean = np.load(out)
    assert len(clean["leaves"]) == 0
    # the clean straight corridor seen from its centre is mirror-symmetric up to plant jitter
    left = (clean["row_map"][:, 15:] > 0).sum()
    right = (clean["row_map"][:, :15] > 0).sum()
    assert left > 0 and right > 0
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    main(["scan", "--noise-free", "--x", "3", "--out", str(a)])
    main(["scan", "--noise-free", "--x", "3", "--out", str(b)])
    assert np.array_equal(np.load(a)["points"], np.load(b)["points"], equal_nan=True)


def test_scan_bad_input_is_a_clear_error(tmp_path, capsys):
    assert main(["scan", "--plant-spacing", "0", "--out", str(tmp_path / "x.npz")]) == 2
    assert "plant_spacing" in capsys.readouterr().err
    assert main(["scan", "--x", "nan", "--out", str(tmp_path / "x.npz")]) == 2
    assert not (tmp_path / "x.npz").exists()


def test_scan_band_is_the_whole_scans_band_and_gives_the_same_row_map(tmp_path):
    pose = ["--x", "7", "--y", "-0.1", "--yaw", "0.05", "--seed", "2"]  # noise and dropout on
    assert main(["scan", *pose, "--out", str(tmp_path / "all.npz")]) == 0
    assert main(["scan", *pose, "--rings", "band", "--out", str(tmp_path / "band.npz")]) == 0
    whole, band = np.load(tmp_path / "all.npz"), np.load(tmp_path / "band.npz")
    assert band["points"].shape == (7200, 3) and list(band["rings"]) == [6, 7, 8, 9]
    assert list(band["row_map_rings"]) == [6, 7, 8, 9]
    # the band's points of the whole revolution are the very ones the row map was computed from
    in_band = np.isin(whole["ring"], [6, 7, 8, 9])
    assert np.array_equal(whole["points"][in_band], band["points"], equal_nan=True)
    assert np.array_equal(whole["ring"][in_band], band["ring"])
    assert np.array_equal(whole["row_map"], band["row_map"]) and band["row_map"].any()
    # the lowest ring sees mostly the ground 0.40 m below the sensor (the rest: stalks and leaves in the way)
    low = whole["points"][whole["ring"] == 0]
    with np.errstate(invalid="ignore"):
        assert (np.abs(low[:, 2] + 0.40) < 0.05).mean() > 0.5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A small untrained policy of the default world, exported for the robot: enough to see a scan refused."""
    from croprl.learn.export import export_policy
    from croprl.learn.random_policy import small_checkpoint

    root = tmp_path_factory.mktemp("policy")
    onnx_path, _ = export_policy(small_checkpoint(root / "policy.pt", seed=3), root / "export")
    return onnx_path


def test_scan_as_pcd_is_what_the_robot_drives_on_and_the_band_alone_is_refused(tmp_path, exported):
    from croprl.deploy.follower import RowFollower
    from croprl.deploy.reasons import NO_GROUND
    from croprl.deploy.recordings import read_scans
    from croprl.deploy.replay import replay

    whole, band = tmp_path / "all.pcd", tmp_path / "band.pcd"
    assert main(["scan", "--out", str(tmp_path / "all.npz"), "--pcd", str(whole)]) == 0  # the default pose
    assert main(["scan", "--rings", "band", "--out", str(tmp_path / "band.npz"), "--pcd", str(band)]) == 0
    [cloud] = [s.cloud for s in read_scans(whole)]
    assert cloud.dtype.names == ("x", "y", "z", "intensity", "ring")
    assert [cloud.dtype[k] for k in cloud.dtype.names] == [np.dtype(np.float32)] * 4 + [np.dtype(np.uint16)]
    scan = np.load(tmp_path / "all.npz")
    returns = np.isfinite(scan["points"]).all(axis=1)
    assert len(cloud) == returns.sum() and np.array_equal(cloud["ring"], scan["ring"][returns])
    assert np.array_equal(np.stack([cloud[k] for k in "xyz"], 1), scan["points"][returns])  # the sensor frame

    [step] = replay(whole, RowFollower(exported))
    assert step.stop_reason is None, step.stop_reason  # neither no_ground nor sensor_mismatch: driven on
    assert step.command.v > 0 and np.isfinite(step.command.omega)
    assert np.array_equal(step.row_map, scan["row_map"])  # the robot's row map is the simulator's
    # the row map's channels alone are what the issue reports: the robot's ground check cannot see the ground
    [step] = replay(band, RowFollower(exported))
    assert step.stop_reason.startswith(f"{NO_GROUND}:") and step.command == (0.0, 0.0)

    assert main(["replay", str(whole), "--policy", str(exported), "--out", str(tmp_path / "r"), "--no-gif"]) == 0
    assert (tmp_path / "r.csv").read_text().count("\n") == 2  # the header and the one scan, not stopped


def test_scan_bad_rings_or_pcd_path_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "x.npz"
    assert main(["scan", "--rings", "middle", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("croprl scan: error: --rings 'middle'") and err.count("\n") == 1, err
    assert main(["scan", "--pcd", str(tmp_path / "x.txt"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--pcd" in err and ".pcd" in err and err.count("\n") == 1, err
    (tmp_path / "file").write_text("")  # a file where the .pcd's directory should be
    assert main(["scan", "--pcd", str(tmp_path / "file" / "x.pcd"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"croprl scan: error: cannot write {tmp_path / 'file'}") and err.count("\n") == 1, err
    assert not out.exists() and not list(tmp_path.glob("**/*.pcd"))


def test_bench_prints_json_with_the_documented_keys(capsys):
    pytest.importorskip("embreex")
    from croprl.learn.bench import run

    run(sizes=(8,), as_json=True, steps=2, peer_envs=8, update_steps=2)
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) >= {"env_steps_per_s", "embree_scans_per_s", "ratio", "peak_memory_mb"}
    assert result["env_steps_per_s"]["8"] > 0 and result["embree_scans_per_s"] > 0
    assert all(result["update_ms"][load][threads] > 0 for load in ("idle", "busy") for threads in ("1", "2"))
    assert result["device"] == "cpu" and result["sensor"] == "vlp-16" and result["rays_per_scan"] == 7200
    # the median of 3 timings, env and Embree in turn, each with its spread and its own ratio
    assert result["repeats"] == 3 and result["steps_per_timing"]["8"] == 2 and len(result["ratio_pairs"]) == 3
    lo, hi = result["env_steps_per_s_range"]["8"]
    assert lo <= result["env_steps_per_s"]["8"] <= hi
    lo, hi = result["embree_scans_per_s_range"]
    assert lo <= result["embree_scans_per_s"] <= hi
    assert abs(result["ratio"] - result["env_steps_per_s"]["8"] / result["embree_scans_per_s"]) < 0.011
    torch.set_num_threads(2)


def test_bench_sensor_is_a_built_in_in_the_default_world(capsys):
    """`croprl bench --sensor NAME` swaps only the LiDAR (the VLP-16's world is the default one itself);
    an unknown name is one line and exit code 2."""
    from croprl.learn.bench import bench_world
    from croprl.world import make_world

    assert bench_world("vlp-16") == make_world("default")
    world = bench_world("os1-128")
    assert world.lidar.model == "os1-128" and len(world.lidar.rings) == 24 and world.field == make_world().field
    assert main(["bench", "--sensor", "os2-128"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("croprl bench: error: --sensor must be one of vlp-16, ") and err.count("\n") == 1, err


def test_bench_times_about_40_000_env_steps_a_timing_within_one_episode():
    from croprl.learn.bench import MAX_STEPS, REPEATS, WARM_UP, steps_per_timing

    assert steps_per_timing(1024) == 40 and steps_per_timing(4096) == 10 and steps_per_timing(256) == MAX_STEPS
    assert WARM_UP + REPEATS * MAX_STEPS < 200  # the default world's 20 s episodes: no mass time-out inside


GPUS = torch.cuda.device_count() if torch.cuda.is_available() else 0


@pytest.mark.parametrize(
    "device, problem",
    [("gpu", "a device is cpu, cuda or cuda:N"), ("cuda:x", "a device is cpu, cuda or cuda:N"),
     (f"cuda:{GPUS}", "no CUDA device" if GPUS == 0 else f"this machine has {GPUS} CUDA device(s)")]
    + ([] if GPUS else [("cuda", "this PyTorch build sees no CUDA device (use --device cpu)")]),
)
def test_bench_on_a_device_it_cannot_use_is_one_line(device, problem, capsys):
    assert main(["bench", "--device", device]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"croprl bench: error: --device {device}: ") and problem in err and err.count("\n") == 1
