"""Every value a world file, `--set` or a command-line flag takes is checked for its kind and range
before anything runs (croprl.config_spec), and a user's YAML is read strictly (croprl.yaml_io): a bad
value is one line naming its key, never a silently different run."""

from __future__ import annotations

from pathlib import Path

import pytest

from croprl.cli import main
from croprl.learn import presets
from croprl.policy.checkpoint import load_checkpoint
from croprl.world import WORLDS, load_world, make_world, world_from_dict
from croprl.yaml_io import MAX_ALIAS_NODES, load_yaml

REPORT = Path(__file__).resolve().parents[1] / "report"


@pytest.mark.parametrize(
    "key, text",
    [
        ("world.lidar.max_range", ".inf"),  # would write Infinity into policy.json
        ("world.lidar.elevations_deg", "[-3, .nan, 3]"),
        ("world.lidar.rings", "[6.5, 7]"),
        ("world.lidar.columns", "1.5"),
        ("world.lidar.columns", "1800.0"),  # a count is an int
        ("world.lidar.columns", "10000000"),
        ("world.lidar.min_range", "100"),  # not below max_range
        ("world.lidar.mount_height", "true"),
        ("world.row_map.voxel_size", "0.001"),  # a 3000 x 3000 x 400 grid
        ("world.row_map.z_max", "10"),  # 102 height levels, one bit each in a 64-bit word
        ("world.row_map.spacing_reference", "'0.7'"),
        ("world.leaves_collide", "'false'"),  # a string, read as true
        ("world.leaves_collide", "1"),
        ("world.name", "5"),
        ("world.field.seed", str(2**64)),
        ("world.field.seed", "-1"),
        ("world.field.rows_per_side", "2.5"),
        ("world.field.rows_per_side", "1000000"),
        ("world.field.leaves_per_plant", "[0, 1.5]"),
        ("world.field.plant_spacing", "0.0001"),
        ("world.field.row_length", ".inf"),
        ("world.field.amplitude", "[0.3, 0.1]"),  # min > max
        ("world.field.radius_min", "0.03"),  # above radius_max
        ("world.field.max_curvature", "0"),
        ("world.robot.speed", ".nan"),
        ("world.robot.lag", "[0.1, 0.2, 0.3]"),
        ("world.robot.substeps", "1000000000"),
        ("world.terrain.waves", "2.0"),
        ("world.terrain.roll_deg", "20"),
        ("world.terrain.wavelength_min", "9.0"),  # above wavelength_max
        ("world.reward.progress", "y"),
        ("world.reward.smoothness_sigma", "0"),
        ("world.episode.time_limit", ".inf"),
        ("algorithm.desired_kl", "-1"),
        ("algorithm.desired_kl", ".nan"),
        ("algorithm.gamma", "1.5"),
        ("algorithm.use_clipped_value_loss", "'false'"),
        ("algorithm.schedule", "sometimes"),
        ("env.last_command", "'yes'"),
        ("actor.hidden_dims", "[256, 1.5]"),
        ("seed", str(2**60)),
    ],
)
def test_a_bad_value_is_one_line_naming_its_key(key, text):
    value = load_yaml(text, f"--set {key}")  # as `croprl train --set KEY=TEXT` reads it
    with pytest.raises(ValueError) as refused:
        presets.resolve("cpu", {key: value})
    message = str(refused.value)
    assert key in message and len(message.splitlines()) == 1 and len(message) < 400, message


def test_a_refusal_says_what_the_value_must_be():
    with pytest.raises(ValueError, match=r"world.lidar.max_range: .* finite number in \(0, 1000\], or null, got inf"):
        presets.resolve("cpu", {"world.lidar.max_range": float("inf")})
    with pytest.raises(ValueError, match=r"3000 x 3000 x 400 grid, 3.6e\+09 voxels .* voxel_size >= 0.0151 m"):
        presets.resolve("cpu", {"world.row_map.voxel_size": 0.001})


@pytest.mark.parametrize("source", [*WORLDS, *sorted(p.name for p in REPORT.glob("*.pt"))])
def test_built_in_worlds_and_committed_checkpoints_worlds_load_unchanged(source):
    if source in WORLDS:
        tree = make_world(source).to_dict()
    else:
        tree = load_checkpoint(REPORT / source)["config"]["world"]
    # a checkpoint from before a key existed lacks it (it comes from the base world); the rest is its own
    assert _within(tree, world_from_dict(tree).to_dict())


def _within(tree, loaded) -> bool:
    if isinstance(tree, dict):
        return all(key in loaded and _within(value, loaded[key]) for key, value in tree.items())
    return tree == loaded and type(tree) is type(loaded)


# 352 bytes, 10^9 strings once expanded
ALIAS_BOMB = 'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]\n' + "".join(
    f"{name}: &{name} [{', '.join([f'*{before}'] * 10)}]\n" for before, name in zip("abcdefgh", "bcdefghi", strict=True)
)


@pytest.mark.parametrize(
    "text, message",
    [
        ("robot: {speed: 0.5, speed: 5.0}", "duplicate key 'speed' on line 1"),
        ("robot:\n  lag: 0.1\n  speed: 0.5\n  speed: 5.0\n", "duplicate key 'speed' on line 4 (first on line 3)"),
        ("robot: {lag: 0.1}\nrobot: {lag: 0.2}\n", "duplicate key 'robot'"),
        (ALIAS_BOMB, f"aliases expand it by more than {MAX_ALIAS_NODES} nodes"),
        ("field: &f {amplitude: *f}", "recursive"),
        ("robot: {lag: [0.1", "not valid YAML"),
    ],
    ids=["flow-duplicate", "block-duplicate", "section-duplicate", "alias-bomb", "recursive-alias", "syntax"],
)
def test_a_world_file_that_yaml_would_misread_is_refused_in_one_line(tmp_path, text, message):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as refused:
        load_world(path)
    assert message in str(refused.value) and str(path) in str(refused.value)
    assert len(str(refused.value).splitlines()) == 1 and len(str(refused.value)) < 300


def test_a_few_aliases_and_merge_keys_still_load(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("lidar: {mount_roll_deg: &tilt [-1.0, 1.0], mount_pitch_deg: *tilt}\n"
                    "episode: {<<: {time_limit: 12.0, eval_lateral: 0.1}, eval_lateral: 0.02}\n")
    world = load_world(path)
    assert world.lidar.mount_roll_deg == world.lidar.mount_pitch_deg == (-1.0, 1.0)
    assert world.episode.time_limit == 12.0 and world.episode.eval_lateral == 0.02  # the explicit key wins


def test_set_refuses_a_duplicate_key_and_trains_nothing(tmp_path, capsys):
    assert main(["train", "--runs-dir", str(tmp_path), "--set", "world.robot={speed: 0.5, speed: 5.0}"]) == 2
    err = capsys.readouterr().err
    assert "--set world.robot: duplicate key 'speed'" in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "argv, message",
    [
        (["scan", "--x", "1e12"], "scan pose x"),
        (["scan", "--y=-1e9"], "scan pose y"),
        (["scan", "--seed", str(2**64)], "scan: seed must be a whole number in [0, 2**63)"),
        (["play", "nowhere.pt", "--length", "1e6"], "--length (m, the row) must be a finite number in (0, 100]"),
        (["play", "nowhere.pt", "--seed", "-1"], "play: error: --seed"),
    ],
)
def test_a_command_line_value_out_of_bounds_is_refused_before_any_work(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path / ("out.gif" if argv[0] == "play" else "out.npz"))]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())
