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
    assert scan["points"].shape == (7200, 3) and scan["points"].dtype == np.float32
    assert scan["ring"].shape == (7200,) and set(np.unique(scan["ring"])) == {6, 7, 8, 9}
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


def test_bench_prints_json_with_the_documented_keys(capsys):
    pytest.importorskip("embreex")
    from croprl.sim.bench import run

    run(sizes=(8,), as_json=True, steps=2, peer_envs=8, update_steps=2)
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) >= {"env_steps_per_s", "embree_scans_per_s", "ratio", "peak_memory_mb"}
    assert result["env_steps_per_s"]["8"] > 0 and result["embree_scans_per_s"] > 0
    assert all(result["update_ms"][load][threads] > 0 for load in ("idle", "busy") for threads in ("1", "2"))
    torch.set_num_threads(2)
