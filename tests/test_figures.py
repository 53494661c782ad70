"""croprl.report.figures and croprl play: the paper's figures and the episode GIF, on tiny rows and an untrained
actor."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
import torch
from PIL import Image

from croprl.cli import main
from croprl.controllers import Controller
from croprl.evaluate.play import play
from croprl.evaluate.protocol import evaluate_fields
from croprl.policy.checkpoint import CheckpointError, save_checkpoint
from croprl.policy.controller import load_policy
from croprl.policy_io import PolicyInputs
from croprl.report import figures
from croprl.rowmap import RowMapConfig
from croprl.world import make_world

PNG_LIMIT = 300_000  # bytes: figures go into reports and the repository


def _assert_png(path, min_width=400):
    assert path.is_file()
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size < PNG_LIMIT
    with Image.open(path) as image:
        assert image.width >= min_width


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A randomly initialised actor in the cpu preset's format (no training)."""
    from croprl.learn import presets
    from croprl.policy.run_config import build_actor

    cfg = presets.resolve("cpu", {"actor.hidden_dims": [16]})
    torch.manual_seed(0)
    actor = build_actor(cfg)
    path = tmp_path_factory.mktemp("run") / "policy.pt"
    return save_checkpoint({"actor_state_dict": actor.state_dict(), "config": cfg, "iteration": 0}, path)


class StraightAhead(Controller):
    """Zero yaw rate, from a tau = 1 observation: a controller that says what it reads."""

    inputs = PolicyInputs(RowMapConfig(), history=1)

    def __init__(self):
        self.widths = set()

    def __call__(self, observation):
        policy = observation.policy["policy"]
        self.widths.add(policy.shape[1])
        return torch.zeros(policy.shape[0], 1)


def test_trajectory_figure_returns_the_evaluation_statistics(checkpoint, tmp_path):
    world = make_world("clean")
    loaded = load_policy(checkpoint)
    straight = StraightAhead()
    controllers = {"untrained (tau=3)": loaded.controller(False), "straight ahead": straight}
    stats = figures.trajectory_figure(controllers, world, tmp_path / "traj.png", trials=2, length=2.0, seed=3)
    _assert_png(tmp_path / "traj.png")
    assert set(stats) == set(controllers)
    assert list(stats["straight ahead"]) == ["straight", "curved (f=1.8, A=0.20)"]
    assert straight.widths == {1 * 30 * 30}  # the controller's own tau, not the default 3
    # the same numbers evaluate_fields gives for the same seed
    curved = evaluate_fields(loaded.controller(False), world, {"c": world.field}, 2, 2.0, 3)
    summary = curved["c"]["summary"]
    got = stats["untrained (tau=3)"]["curved (f=1.8, A=0.20)"]
    assert got["mean_distance"] == pytest.approx(summary["distance"]["mean"])
    assert got["rms_lateral"] == pytest.approx(summary["rms_lateral"]["mean"])
    assert got["success"] == pytest.approx(summary["success"]["mean"])
    for per_field in stats.values():
        for s in per_field.values():
            assert 0.0 <= s["mean_distance"] <= 2.0 and 0.0 <= s["success"] <= 1.0 and s["rms_lateral"] >= 0.0


def test_trajectory_figure_takes_custom_fields_and_sampled_policies(checkpoint, tmp_path):
    world = make_world("clean")
    fields = {"f=2.6": replace(world.field, frequency=2.6)}
    controllers = {"s": StraightAhead(), "loaded": load_policy(checkpoint).controller(sampled=True)}
    stats = figures.trajectory_figure(controllers, world, tmp_path / "t.png", trials=1, length=1.0, fields=fields)
    assert list(stats["s"]) == ["f=2.6"] and list(stats["loaded"]) == ["f=2.6"]
    _assert_png(tmp_path / "t.png", min_width=300)
    with pytest.raises(ValueError):
        figures.trajectory_figure({}, world, tmp_path / "none.png")
    with pytest.raises(ValueError, match="LoadedPolicy is not a croprl.controllers.Controller"):
        figures.trajectory_figure({"a policy, not its controller": load_policy(checkpoint)}, world, tmp_path / "p.png")


def test_distance_boxplots_against_frequency_and_amplitude(tmp_path):
    rng = np.random.default_rng(0)
    specs = {
        "straight": {"frequency": 0.0, "amplitude": 0.0},
        "training (f=1.8, A=0.20)": {"frequency": 1.8, "amplitude": 0.20},
        "f=2.4, A=0.20": {"frequency": 2.4, "amplitude": 0.20},
        "A=0.23, f=1.8": {"frequency": 1.8, "amplitude": 0.23},
        "f=3.0, A=0.20": {"frequency": 3.0, "amplitude": 0.20},  # not in the paper: a box, no marker
    }
    results = {label: {"trials": {"distance": rng.uniform(0, 100, 15)}} for label in specs}
    path = figures.distance_boxplots(results, specs, tmp_path / "box.png", title="Table 3 (clean world)")
    _assert_png(path)
    with pytest.raises(ValueError, match="no frequency/amplitude spec"):
        figures.distance_boxplots(results, {"straight": specs["straight"]}, tmp_path / "bad.png")


def test_paper_table3_is_spec_md_table3():
    assert len(figures.PAPER_TABLE3) == 10
    assert figures.PAPER_TABLE3[(0.0, 0.0)] == (100.0, 0.0, 177.49, 0.56)
    assert figures.PAPER_TABLE3[(1.8, 0.20)][0] == 83.89
    assert figures.PAPER_TABLE3[(1.8, 0.24)] == (19.57, 14.00, 35.67, 25.57)


def test_downsampling_figure(tmp_path):
    path = figures.downsampling_figure(make_world("default"), tmp_path / "down.png", positions=3)
    _assert_png(path)
    with pytest.raises(ValueError):
        figures.downsampling_figure(make_world("clean"), tmp_path / "x.png", positions=0)


def test_play_writes_one_frame_per_control_step(checkpoint, tmp_path, capsys):
    out = play(checkpoint, tmp_path / "ep.gif", world_name="clean", field_overrides={"amplitude": 0.0}, length=1.0)
    printed = capsys.readouterr().out
    steps = int(re.search(r"after (\d+) control steps", printed).group(1))
    assert "clean world" in printed and "rendered frame" in printed
    with Image.open(out) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == steps + 1  # the start, then one frame per step
    assert 1 <= steps <= 40  # 1 m at 0.563 m/s is 18 steps; the time cap is twice that


def test_play_refuses_bad_input(checkpoint, tmp_path, capsys):
    with pytest.raises(CheckpointError):
        play(tmp_path / "missing.pt", tmp_path / "x.gif")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        play(junk, tmp_path / "x.gif")
    with pytest.raises(ValueError, match="bad field override"):
        play(checkpoint, tmp_path / "x.gif", field_overrides={"curviness": 1.0}, length=1.0)
    with pytest.raises(ValueError, match=r"--length \(m, the row\) must be a finite number in \(0, 100\]"):
        play(checkpoint, tmp_path / "x.gif", length=0.0)
    assert main(["play", str(junk), "--out", str(tmp_path / "x.gif")]) == 2
    assert "croprl play: error:" in capsys.readouterr().err
    assert not (tmp_path / "x.gif").exists()
