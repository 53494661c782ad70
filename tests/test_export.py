"""`croprl export`: the ONNX graph computes what the PyTorch actor computes, and the JSON says how to feed it."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from croprl import __version__
from croprl.cli import main
from croprl.deploy.config import DeployConfig, sha256_of
from croprl.learn.export import export_onnx
from croprl.learn.random_policy import small_checkpoint
from croprl.policy.controller import load_policy


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    checkpoint = small_checkpoint(root / "run" / "policy.pt", seed=1)
    assert main(["export", str(root / "run")]) == 0  # the command line, as a user runs it
    return checkpoint, root / "run" / "policy.onnx", root / "run" / "policy.json"


def _onnx(path, obs: np.ndarray) -> np.ndarray:
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(None, {"obs": obs.astype(np.float32)})[0]


def test_onnx_matches_the_pytorch_actor_on_many_inputs_and_batch_sizes(exported):
    checkpoint, onnx_path, _ = exported
    actor = load_policy(checkpoint).actor
    rng = np.random.default_rng(0)
    for batch in (1, 7, 512):  # the batch axis is dynamic
        row_maps = rng.integers(0, 5, size=(batch, 2700)) / 4.0  # values a row map takes
        noise = rng.normal(0, 3, size=(batch, 2700))  # and far outside them
        for obs in (row_maps, noise):
            with torch.inference_mode():
                want = actor(TensorDict({"policy": torch.tensor(obs, dtype=torch.float32)}, batch_size=[batch]))
            got = _onnx(onnx_path, obs)
            assert got.shape == (batch, 1)
            np.testing.assert_allclose(got, want.numpy(), atol=1e-5, rtol=1e-5)


def test_the_observation_normalizer_is_part_of_the_graph(tmp_path):
    obs = TensorDict({"policy": torch.zeros(1, 12)}, batch_size=[1])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 1, hidden_dims=[8], obs_normalization=True).eval()
    actor.obs_normalizer.train()
    actor.obs_normalizer.update(torch.randn(256, 12) * 5 + 2)  # mean and std far from 0 and 1
    actor.obs_normalizer.eval()
    path = export_onnx(actor, 12, tmp_path / "normalized.onnx")
    x = torch.randn(33, 12) * 5 + 2
    with torch.inference_mode():
        want = actor(TensorDict({"policy": x}, batch_size=[33]))
    np.testing.assert_allclose(_onnx(path, x.numpy()), want.numpy(), atol=1e-5)


def test_the_json_carries_the_training_preprocessing(exported):
    checkpoint, onnx_path, json_path = exported
    config = DeployConfig.read(json_path)
    world = load_policy(checkpoint).world
    assert config.row_map == world.row_map
    assert (config.history, config.observation_size) == (3, 2700)
    assert (config.speed, config.omega_max, config.control_dt) == (0.563, 1.2, 0.1)
    assert config.sensor.rings == (6, 7, 8, 9)
    assert config.sensor.elevations_deg[6:10] == (-3.0, -1.0, 1.0, 3.0)
    assert (config.sensor.min_range, config.sensor.mount_height) == (0.0, 0.40)
    assert (config.sensor.model, config.sensor.ring_numbering, config.sensor.sector_deg) == (
        "vlp-16", "lowest_first", (-180.0, 180.0),
    )  # fmt: skip
    assert config.croprl_version == __version__
    assert config.model_file == "policy.onnx" and config.model_sha256 == sha256_of(onnx_path)
    assert json.loads(json_path.read_text())["format"] == "croprl-deploy-1"
    assert config.source["checkpoint"].endswith("policy.pt")


def test_the_json_carries_another_sensors_model_numbering_and_sector(tmp_path):
    from croprl.learn import presets
    from croprl.policy.checkpoint import save_checkpoint
    from croprl.policy.run_config import build_actor
    from croprl.world import make_world
    from croprl.world.lidar import LidarConfig
    from croprl.world.sensors import sensor_model

    cfg = presets.resolve("cpu", {"actor.hidden_dims": [8]})
    world = make_world("default")
    world.lidar = LidarConfig(model="os1-128", mount_height=0.5, sector_deg=(-90.0, 90.0))  # front half only
    cfg["world"] = world.to_dict()
    checkpoint = save_checkpoint({"actor_state_dict": build_actor(cfg).state_dict(), "config": cfg, "iteration": 0},
                                 tmp_path / "os1.pt")  # fmt: skip
    assert main(["export", str(checkpoint), "--out", str(tmp_path / "export")]) == 0
    sensor = DeployConfig.read(tmp_path / "export" / "policy.json").sensor
    assert (sensor.model, sensor.ring_numbering, sensor.sector_deg) == ("os1-128", "highest_first", (-90.0, 90.0))
    assert sensor.elevations_deg == sensor_model("os1-128").elevations_deg and sensor.mount_height == 0.5
    assert sensor.rings == tuple(range(52, 76))  # the 24 channels in the band, -3.9 to +3.9 deg


def test_cli_export_errors(tmp_path, capsys):
    assert main(["export", str(tmp_path / "no-such-run")]) == 2
    assert "croprl export: error:" in capsys.readouterr().err
    (tmp_path / "broken.pt").write_bytes(b"not a checkpoint")
    assert main(["export", str(tmp_path / "broken.pt")]) == 2
    assert "not a readable croprl checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("failing", ["policy.onnx", "policy.json"])
def test_a_failed_export_over_a_working_one_leaves_the_old_pair_working(exported, tmp_path, monkeypatch, capsys,
                                                                        failing):
    import errno
    import os
    import shutil

    from croprl.deploy import atomic
    from croprl.deploy.config import find_config
    from disk_support import failing_os

    _, onnx_path, json_path = exported
    out = tmp_path / "export"
    out.mkdir()
    old = {path.name: shutil.copy(path, out / path.name) for path in (onnx_path, json_path)}
    before = {name: (out / name).read_bytes() for name in old}
    other = small_checkpoint(tmp_path / "other.pt", seed=2)  # a different model: a mixed pair would show
    monkeypatch.setattr(atomic, "os", failing_os(errno.ENOSPC, "open", only=failing))  # the disk fills there
    assert main(["export", str(other), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"croprl export: error: cannot write {out / failing}: {os.strerror(errno.ENOSPC)}; " \
                  "the previous file there is kept\n"
    monkeypatch.undo()
    assert {name: (out / name).read_bytes() for name in old} == before
    assert sorted(p.name for p in out.iterdir()) == ["policy.json", "policy.onnx"]  # no temporaries left
    config, model = find_config(out)  # the old pair still loads, its hash checked
    assert model == out / "policy.onnx" and config.model_sha256 == sha256_of(model)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_export_refuses_a_checkpoint_whose_weights_are_not_finite(tmp_path, capsys, bad):
    from croprl.policy.checkpoint import load_checkpoint, save_checkpoint

    checkpoint = small_checkpoint(tmp_path / "diverged.pt", seed=1)
    payload = load_checkpoint(checkpoint)
    name = next(k for k, v in payload["actor_state_dict"].items() if v.is_floating_point() and v.ndim == 2)
    payload["actor_state_dict"][name][0, 0] = bad  # one weight of a diverged run is enough to command NaN
    save_checkpoint(payload, checkpoint)
    assert main(["export", str(checkpoint), "--out", str(tmp_path / "export")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"croprl export: error: {checkpoint}: tensor {name} holds 1 NaN or infinite value")
    assert err.count("\n") == 1 and not (tmp_path / "export").exists()
