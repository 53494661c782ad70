"""The world tree: one description of field, robot, sensor, row map, reward and episodes, saved with
every run and checkpoint and rebuilt from there, never from today's code defaults."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import yaml

from croprl import world as W
from croprl.cli import main
from croprl.policy.checkpoint import load_checkpoint, save_checkpoint
from croprl.policy.controller import load_policy
from croprl.world import load_world, make_world, world_from_dict
from croprl.world.robot import RobotConfig

TINY = ["--num-envs", "4", "--iterations", "1", "--set", "num_steps_per_env=4", "--set", "eval.trials=1",
        "--set", "eval.length=2.0", "--set", "final_eval.trials=0", "--set", "actor.hidden_dims=[16]",
        "--set", "critic.hidden_dims=[16]"]


def test_a_world_round_trips_through_its_tree_and_yaml():
    for name in W.WORLDS:
        world = make_world(name)
        tree = yaml.safe_load(yaml.safe_dump(world.to_dict()))
        assert world_from_dict(tree) == world
    assert make_world("clean").to_dict()["robot"]["slip"] == 0.0


def test_a_world_file_names_its_base_and_changes_what_it_lists(tmp_path):
    path = tmp_path / "my_field.yaml"
    path.write_text("base: clean\nrobot: {lag: 0.08}\nlidar: {mount_height: 0.55}\nfield: {row_spacing: [0.6, 0.8]}\n")
    world = load_world(path)
    assert world.name == "my_field" and world.robot.lag == 0.08 and world.lidar.mount_height == 0.55
    assert world.field.row_spacing == (0.6, 0.8)  # a (min, max) range, drawn per environment
    assert world.field.leaves_per_plant == 0 and world.robot.yaw_gain == 1.0  # the rest: the clean world's


@pytest.mark.parametrize(
    "text, message",
    [
        ("robot: {lagg: 0.1}", "unknown key world.robot.lagg"),
        ("robot: {lag: -1}", "world.robot.lag: RobotConfig.lag"),
        ("robot: {lag: abc}", "RobotConfig.lag"),
        ("reward: {smoothness_sigma: 0}", "RewardConfig.smoothness_sigma"),
        ("episode: 3", "world.episode must be a mapping"),
        ("base: muddy", "world.base"),
        ("- 1\n- 2", "must be a mapping"),
        ("robot: {lag: [0.1", "not valid YAML"),
    ],
)
def test_a_bad_world_file_is_a_clear_error_naming_the_value(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_world(path)


def test_an_unknown_world_or_missing_file_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="unknown world 'muddy'"):
        load_world("muddy")
    with pytest.raises(ValueError, match="does not exist"):
        load_world(tmp_path / "nowhere.yaml")


def test_croprl_world_prints_a_tree_that_loads_back(tmp_path, capsys):
    assert main(["world", "clean"]) == 0
    path = tmp_path / "clean_copy.yaml"
    path.write_text(capsys.readouterr().out)
    assert replace(load_world(path), name="clean") == make_world("clean")


def test_a_run_saves_its_whole_world_and_export_writes_its_values_whatever_the_defaults(tmp_path, monkeypatch):
    """Train with non-default robot, sensor and row-map values; then change what the code's built-in
    world says; the checkpoint and the robot's policy.json still hold the run's own values."""
    overrides = ["--set", "world.lidar.mount_height=0.55", "--set", "world.robot.omega_max=1.0",
                 "--set", "world.robot.speed=0.5", "--set", "world.lidar.min_range=0.3",
                 "--set", "world.row_map.z_max=0.3"]
    assert main(["train", "--runs-dir", str(tmp_path), "--name", "odd", *TINY, *overrides]) == 0
    (run_dir,) = tmp_path.iterdir()
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())["world"]
    assert saved["lidar"]["mount_height"] == 0.55 and saved["robot"]["omega_max"] == 1.0
    assert set(saved) == {f for f in W.WorldConfig.__dataclass_fields__}  # the whole tree, not a name
    assert load_checkpoint(run_dir / "policy.pt")["config"]["world"] == saved

    changed = make_world("default")
    changed.robot = RobotConfig(speed=0.9, omega_max=2.0)
    changed.lidar = replace(changed.lidar, mount_height=0.9, min_range=0.0)
    monkeypatch.setattr(W, "make_world", lambda name="default", **kw: replace(changed, name=name))
    assert main(["export", str(run_dir), "--out", str(tmp_path / "robot")]) == 0
    deploy = json.loads((tmp_path / "robot" / "policy.json").read_text())
    text = json.dumps(deploy)
    assert deploy["sensor"]["mount_height"] == 0.55 and deploy["sensor"]["min_range"] == 0.3, text
    assert deploy["omega_max"] == 1.0 and deploy["speed"] == 0.5 and deploy["row_map"]["z_max"] == 0.3, text
    assert load_policy(run_dir).world.lidar.mount_height == 0.55


def test_a_checkpoint_without_a_world_tree_loads_with_a_warning_naming_the_defaults(tmp_path, capsys):
    from croprl.learn.random_policy import small_checkpoint

    path = small_checkpoint(tmp_path / "new.pt")
    payload = load_checkpoint(path)
    legacy = dict(payload["config"], world="default", field={"amplitude": 0.0, "frequency": 1.8})
    legacy["env"] = dict(legacy["env"], episode_time=12.0)
    save_checkpoint({**payload, "config": legacy}, tmp_path / "old.pt")
    loaded = load_policy(tmp_path / "old.pt")
    warning = capsys.readouterr().err
    assert "carries no world tree" in warning and "lag 0.15 s" in warning and "mount_height 0.4 m" in warning
    assert loaded.world.field.amplitude == 0.0 and loaded.world.episode.time_limit == 12.0
    assert loaded.world.robot == make_world("default").robot
