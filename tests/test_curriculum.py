"""The curriculum: training starts in the default world and widens to the robust distribution."""

from __future__ import annotations

import pytest
import torch

from croprl.learn.curriculum import blend, level_at
from croprl.learn.presets import resolve
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv
from croprl.world import make_world
from croprl.world.field import FieldConfig
from croprl.world.robot import LAG


def test_level_zero_is_the_start_world_and_level_one_the_full_distribution():
    start, full = make_world("default"), make_world("robust")
    at_zero, at_one = blend(start, full, 0.0), blend(start, full, 1.0)
    assert at_zero.field.amplitude == (0.2, 0.2) and at_zero.field.frequency == (1.8, 1.8)
    assert at_zero.robot.lag == (0.15, 0.15) and at_zero.field.leaves_per_plant == (4, 4)
    assert (at_one.field, at_one.robot, at_one.lidar, at_one.terrain) == (full.field, full.robot, full.lidar,
                                                                          full.terrain)
    half = blend(start, full, 0.5)
    lo, hi = half.field.row_spacing
    assert full.field.row_spacing[0] < lo < 0.70 < hi < full.field.row_spacing[1]
    assert half.field.max_curvature == full.field.max_curvature  # fixed numbers are the full world's


def test_a_held_range_is_drawn_whole_from_the_first_iteration():
    """The robust preset holds row spacing: the policy reads every spacing from the start."""
    start, full = make_world("default"), make_world("robust")
    at_zero = blend(start, full, 0.0, hold=("field.row_spacing",))
    assert at_zero.field.row_spacing == full.field.row_spacing
    assert at_zero.field.frequency == (1.8, 1.8)  # the rest still starts at the default world
    assert resolve("robust")["curriculum"]["hold"] == ["field.row_spacing"]
    with pytest.raises(ValueError, match="field.rowspacing"):
        resolve("robust", {"curriculum.hold": ["field.rowspacing"]})
    with pytest.raises(ValueError, match="list of names"):
        resolve("robust", {"curriculum.hold": "field.row_spacing"})


def test_the_level_rises_linearly_until_widen_until():
    curriculum = {"start": "default", "widen_until": 0.5}
    assert [level_at(curriculum, done, 100) for done in (0, 25, 50, 90)] == [0.0, 0.5, 1.0, 1.0]
    assert level_at(None, 0, 100) == 1.0


def test_the_env_draws_new_episodes_from_the_curriculums_world():
    full = make_world("robust")
    env = CropRowEnv(num_envs=32, world=full, seed=0)
    assert env.params[:, F.ROW_SPACING].std() > 0.03  # built on the full distribution
    env.set_distribution(blend(make_world("default"), full, 0.0))
    env.reset()
    assert (env.params[:, F.ROW_SPACING] == 0.70).all() and (env.params[:, F.FREQUENCY] == 1.8).all()
    assert (env.robots[:, LAG] == 0.15).all()
    with pytest.raises(ValueError, match="leaves_per_plant"):
        env.set_distribution(make_world("default", leaves_per_plant=9))


def test_the_robust_preset_widens_from_the_default_world_and_validates_its_curriculum():
    cfg = resolve("robust")
    assert cfg["world"]["name"] == "robust" and cfg["curriculum"]["start"] == "default"
    assert cfg["world"]["field"]["max_curvature"] <= 1.4 + 1e-9
    with pytest.raises(ValueError, match="widen_until"):
        resolve("robust", {"curriculum.widen_until": 2})
    with pytest.raises(ValueError, match="unknown world"):
        resolve("robust", {"curriculum.start": "nowhere"})


def test_the_robust_distribution_is_weighted_to_tight_curves_within_the_curvature_bound():
    """Tight curves are what a policy has to be trained on (docs/training.md): nearly half of the robust
    fields peak above 1 1/m, none above the 1.4 1/m the slowest robot drawn can still turn."""
    cfg = make_world("robust").field
    params = F.sample_params([cfg], torch.arange(4000), torch.Generator().manual_seed(0))
    peak = params[:, F.AMPLITUDE] * params[:, F.FREQUENCY] ** 2
    assert peak.max() <= cfg.max_curvature + 1e-9
    assert (peak > 1.0).double().mean() > 0.4  # f 0-3 and A 0-0.3 drawn uniformly gave 0.15


def test_growth_stages_are_ranges_of_plant_height_and_leaf_size_per_field():
    cfg = make_world("robust").field
    ids = torch.arange(200)
    params = F.sample_params([cfg], ids, torch.Generator().manual_seed(0))
    assert params[:, F.HEIGHT_MAX].min() < 1.3 and params[:, F.HEIGHT_MAX].max() > 1.9
    assert (params[:, F.HEIGHT_MIN] <= params[:, F.HEIGHT_MAX]).all()
    assert params[:, F.LEAF_REACH_MAX].std() > 0.03
    with pytest.raises(ValueError, match="height_min"):
        FieldConfig(height_min=(0.5, 1.5), height_max=(1.2, 2.0))


def test_a_curriculum_run_logs_its_level_and_its_snapshots_give_a_time_to_quality_curve(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    from croprl.cli import main
    from croprl.report.curves import plot_time_to_quality, read_scalars

    tiny = ["--num-envs", "8", "--set", "num_steps_per_env=8", "--set", "eval.interval=2", "--set", "eval.trials=2",
            "--set", "eval.length=3.0", "--set", "actor.hidden_dims=[32]", "--set", "critic.hidden_dims=[32]",
            "--set", "final_eval.trials=0", "--set", "snapshot_interval=2", "--set", "curriculum.widen_until=0.5"]
    assert main(["train", "--preset", "robust", "--iterations", "4", "--runs-dir", str(tmp_path), *tiny]) == 0
    (run_dir,) = tmp_path.iterdir()
    levels = read_scalars(run_dir)["Curriculum/level"][1]
    assert levels == pytest.approx([0.5, 1.0, 1.0, 1.0])  # after 1, 2, 3, 4 of 4 iterations, full at half-way
    script = Path(__file__).parents[1] / "scripts" / "time_to_quality.py"
    spec = importlib.util.spec_from_file_location("time_to_quality", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "ttq.json"
    assert module.main([str(run_dir), "--trials", "1", "--length", "2", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert [p["iteration"] for p in data["points"]] == [2, 4] and all(p["wall_s"] > 0 for p in data["points"])
    assert all(0 <= p["successes"] <= 10 and len(p["per_field"]) == 10 for p in data["points"])
    assert plot_time_to_quality(out, tmp_path / "ttq.png").stat().st_size > 10_000
