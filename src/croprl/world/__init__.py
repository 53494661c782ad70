"""The world: one config tree for everything a run is trained and judged in.

A world is the field, the robot, the LiDAR, the row map, the reward's weights and the episodes'
rules (starts, time limits). It is one tree of dataclasses that presets name, that dotted overrides
reach (`--set world.robot.lag=0.08`), that a user writes for their own robot and field as one YAML
file (`croprl train --world my_field.yaml`), and that every run's `config.yaml` and every checkpoint
carry whole: evaluation, export, play and the robot's `policy.json` are rebuilt from the tree a run
saved, never from today's code defaults.

Built-in worlds: `default` is as hard as we can honestly make a field (leaves, range noise, dropout,
lag, yaw gain, slip) and is what every result is reported on first; `clean` is the idealized world
(bare stalks, a noise-free sensor, lag only), reported beside it. An idealized world made the
paper's task trivial in a prototype, so every result names the world it was measured in. `rough` is
the default world on uneven ground (croprl.sim.terrain): the body, and the LiDAR with it, rolls and
pitches by a few degrees that vary smoothly along the row.

A world file is a tree like `croprl world default` prints. It may leave values out: they come from
the built-in world its `base:` names (`default` if it names none).
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from croprl.config_spec import SettingError, check_fields, choice, flag, number, part, setting, text
from croprl.rowmap import RowMapConfig
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig, rederived
from croprl.world.robot import RobotConfig
from croprl.world.terrain import TerrainConfig

PROGRESS_KINDS = ("x", "row")


@dataclass(frozen=True)
class RewardConfig:
    """SPEC.md "Reward": r = task_weight * progress * r_pen - collision_penalty * collided
    - centre_weight * (lateral offset / half the row spacing)^2 - action_bound_weight * max(|a| - 1, 0)^2.

    Progress is SPEC.md's distance along world x ("x"), or the step projected on the row's tangent
    at the robot ("row"). At a constant speed progress along x pays a little for a flatter path than
    the row's; along the tangent, following the row pays most. On straight rows the two are the same.
    Policies trained on either cut the bends alike (docs/training.md, r20), so every world uses "x".

    The centring term is not the paper's (0 keeps its reward): progress alone pays a policy to stay
    off the stalks, not to stay near the centre line, and on tight curves the slack it leaves is the
    margin the next bend needs. Training reads the offset from the true pose; the policy never does."""

    task_weight: float = setting(5.0, number(at_least=0.0))  # per m of progress
    # "x": along world x (SPEC.md), "row": along the row's tangent at the robot
    progress: str = setting("x", choice(*PROGRESS_KINDS))
    # (rad/s)^2, r_pen = clip(1 - (omega_k - omega_{k-1})^2 / sigma, 0, 1)
    smoothness_sigma: float = setting(0.5, number(above=0.0))
    collision_penalty: float = setting(1.0, number(at_least=0.0))  # on the step that collides
    # per step at an offset of half the row spacing (a stalk row)
    centre_weight: float = setting(0.0, number(at_least=0.0))
    # per step, times (|a| - 1)^2 where the action passes the clip: omega = clip(a) * omega_max makes
    # an action beyond it cost nothing, and a policy saturating there keeps its std (docs/training.md)
    action_bound_weight: float = setting(0.0, number(at_least=0.0))

    def __post_init__(self):
        check_fields(self)


@dataclass(frozen=True)
class EpisodeConfig:
    """SPEC.md "Episodes": where robots start and when an episode ends, in training and evaluation."""

    time_limit: float = setting(20.0, number(above=0.0))  # s, training time-out (a truncation)
    start_margin: float = setting(1.0, number(at_least=0.0))  # m, training starts this far inside the row's ends
    # m, training start offset ~ U(-a, a) from the corridor centre
    train_lateral: float = setting(0.10, number(at_least=0.0))
    # deg, training start heading ~ U(-h, h) from the row tangent
    train_heading_deg: float = setting(10.0, number(at_least=0.0))
    # m, the same in evaluation (every trial starts at x = 0)
    eval_lateral: float = setting(0.05, number(at_least=0.0))
    eval_heading_deg: float = setting(5.0, number(at_least=0.0))  # deg
    # evaluation cap: this times the nominal time row_length / speed
    eval_time_factor: float = setting(2.0, number(above=0.0))

    def __post_init__(self):
        check_fields(self)


@dataclass
class WorldConfig:
    name: str = setting("default", text())
    field: FieldConfig = setting(spec=part(FieldConfig), factory=FieldConfig)
    robot: RobotConfig = setting(spec=part(RobotConfig), factory=RobotConfig)
    lidar: LidarConfig = setting(spec=part(LidarConfig), factory=LidarConfig)
    row_map: RowMapConfig = setting(spec=part(RowMapConfig), factory=RowMapConfig)
    reward: RewardConfig = setting(spec=part(RewardConfig), factory=RewardConfig)
    episode: EpisodeConfig = setting(spec=part(EpisodeConfig), factory=EpisodeConfig)
    terrain: TerrainConfig = setting(spec=part(TerrainConfig), factory=TerrainConfig)  # level ground unless set
    # leaves are soft unless set (the paper's plants were rigid meshes)
    leaves_collide: bool = setting(False, flag())

    def __post_init__(self):
        check_fields(self)

    def to_dict(self) -> dict:
        """The whole tree as plain YAML-able values (tuples become lists)."""
        return _plain(asdict(self))


WORLDS = ("default", "clean", "rough", "robust")

# The rough world's ground: RMS body roll 2 deg and pitch 1.5 deg (peaks near 5 and 4 deg) over
# undulations 1.5-8 m long. docs/worlds.md says where these come from.
ROUGH_TERRAIN = TerrainConfig(roll_deg=2.0, pitch_deg=1.5)


def make_world(name: str = "default", **field_overrides) -> WorldConfig:
    """A built-in world; keyword arguments override its field's parameters."""
    if name == "default":
        world = WorldConfig(name="default")
    elif name == "clean":
        world = WorldConfig(
            name="clean",
            field=FieldConfig(leaves_per_plant=0),
            robot=RobotConfig(lag=0.1, yaw_gain=1.0, slip=0.0),
            lidar=LidarConfig(range_noise_std=0.0, dropout_prob=0.0),
        )
    elif name == "rough":
        world = WorldConfig(name="rough", terrain=ROUGH_TERRAIN)
    elif name == "robust":
        world = robust_world()
    else:
        raise ValueError(f"unknown world {name!r}; choose one of {', '.join(WORLDS)}, or give a .yaml world file")
    if field_overrides:
        world.field = replace(world.field, **field_overrides)
    return world


def robust_world() -> WorldConfig:
    """The `robust` preset's training distribution: not a world to report in, but every world a
    policy should drive. Field geometry across and beyond Table 3, bounded by what the slowest-turning
    robot drawn can turn (peak curvature A f^2 <= 1.4 1/m; Table 3's hardest is 1.35), corn to
    vegetable row and plant spacings, gaps, growth stages from short bare stalks to tall leafy ones,
    robots around the default (and MuJoCo's lag 0.05 s and gain 1.0), sensor mounts +-5 cm and
    +-1 deg, and ground from level to as rough as the `rough` world's; its row maps are in units of
    the row spacing (a policy trained in it needs its field's spacing on the robot)."""
    return WorldConfig(
        name="robust",
        field=FieldConfig(
            # weighted to the tight curves: drawn uniformly from f 0-3 and A 0-0.3, one field in seven
            # had a peak curvature above 1 1/m and no policy drove Table 3's f = 2.6; a policy trained
            # on f = 2.6 alone drove every Table 3 field (docs/training.md). Straight rows and gentle
            # curves need no training of their own
            amplitude=(0.10, 0.30),
            frequency=(1.5, 3.0),
            max_curvature=1.4,
            row_spacing=(0.55, 0.90),
            plant_spacing=(0.15, 0.35),
            jitter=(0.0, 0.04),
            gap_prob=(0.0, 0.20),
            height_min=(0.5, 1.0),
            height_max=(1.0, 2.2),
            leaves_per_plant=(0, 6),
            leaf_reach_max=(0.20, 0.40),
            leaf_width_max=(0.03, 0.07),
        ),
        robot=RobotConfig(speed=(0.50, 0.63), lag=(0.05, 0.20), yaw_gain=(0.85, 1.0), slip=(0.0, 0.08)),
        lidar=LidarConfig(
            mount_height=(0.35, 0.45),
            range_noise_std=(0.0, 0.02),
            dropout_prob=(0.0, 0.05),
            mount_roll_deg=(-1.0, 1.0),
            mount_pitch_deg=(-1.0, 1.0),
        ),
        # level to the rough world's ground: a scan pitched down 5 deg or more puts the ground into the
        # row map's far cells, and wider tilts in training cost Table 3 (docs/training.md)
        terrain=TerrainConfig(roll_deg=(0.0, ROUGH_TERRAIN.roll_deg), pitch_deg=(0.0, ROUGH_TERRAIN.pitch_deg)),
        # an action past the clip costs: without it half the seeds saturated into a bang-bang mode
        reward=RewardConfig(centre_weight=0.5, action_bound_weight=1.0),
        # row maps in units of the row spacing (0.70 m, SPEC's, is the paper's map): on fixed cells every
        # spacing's rows fall in other columns, and learning all those pictures cost the tightest bends
        # (docs/training.md, r24)
        row_map=RowMapConfig(spacing_reference=0.70),
    )


def load_world(name_or_path: str | Path) -> WorldConfig:
    """A built-in world by name, or a world file (YAML) by path."""
    text = str(name_or_path)
    if text in WORLDS:
        return make_world(text)
    path = Path(text)
    if path.suffix not in (".yaml", ".yml"):
        raise ValueError(f"unknown world {text!r}; choose one of {', '.join(WORLDS)}, or give a .yaml world file")
    if not path.is_file():
        raise ValueError(f"world file {path} does not exist")
    from croprl.yaml_io import load_yaml

    try:
        content = path.read_text()
    except UnicodeDecodeError:
        raise ValueError(f"world file {path} is not UTF-8 text") from None
    tree = load_yaml(content, f"world file {path}")
    tree = {} if tree is None else tree
    if isinstance(tree, dict):
        tree.setdefault("name", path.stem)
    try:
        return world_from_dict(tree)
    except ValueError as error:
        raise ValueError(f"world file {path}: {error}") from None


def world_from_dict(tree) -> WorldConfig:
    """A world from its tree: every key checked against the dataclasses (an unknown or misspelt key
    is an error naming its path), every value validated; what the tree leaves out comes from the
    built-in world named by its `base` key (`default` if none)."""
    if not isinstance(tree, dict):
        raise ValueError(f"a world must be a mapping of its parts (field, robot, ...), got {type(tree).__name__}")
    tree = dict(tree)
    base = tree.pop("base", None) or "default"
    if base not in WORLDS:
        raise ValueError(f"world.base must be one of {', '.join(WORLDS)}, got {base!r}")
    return _build(make_world(base), tree, "world")


def _build(default, tree: dict, path: str):
    if not isinstance(tree, dict):
        raise ValueError(f"{path} must be a mapping, got {tree!r}")
    names = [f.name for f in dataclasses.fields(default)]
    unknown = sorted(set(tree) - set(names))
    if unknown:
        raise ValueError(f"unknown key {path}.{unknown[0]}; {path} has {', '.join(names)}")
    values = {}
    for name in names:
        current = getattr(default, name)
        if name not in tree:
            values[name] = current
        elif dataclasses.is_dataclass(current):
            values[name] = _build(current, tree[name], f"{path}.{name}")
        else:
            values[name] = _frozen(tree[name])
    if isinstance(default, LidarConfig):  # a sensor named in the file brings its own table and numbers
        values |= dict.fromkeys(rederived(default, tree))
    try:
        return type(default)(**values)
    except SettingError as error:  # the dotted key first: what a world file or --set names
        raise ValueError(f"{path}.{error.name}: {error}") from None
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: {error}") from None


def _frozen(value):
    """YAML lists become tuples, as the dataclasses hold (min, max) ranges and ring lists."""
    return tuple(_frozen(v) for v in value) if isinstance(value, list | tuple) else value


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def legacy_world(config: dict, source: str) -> WorldConfig:
    """The world of a run saved before worlds were saved whole (its config names a built-in world
    and its field's f and A only). Rebuilt from this version's built-in world, with a warning that
    names the values assumed: a checkpoint written by an older croprl may have used others."""
    name = config.get("world", "default")
    world = make_world(name, **dict(config.get("field") or {}))
    episode_time = (config.get("env") or {}).get("episode_time")
    if episode_time is not None:
        world.episode = replace(world.episode, time_limit=float(episode_time))
    r, s, m = world.robot, world.lidar, world.row_map
    print(
        f"warning: {source} carries no world tree (saved by croprl before 0.2); assuming this version's "
        f"built-in {name!r} world: robot speed {r.speed} m/s, omega_max {r.omega_max} rad/s, lag {r.lag} s, "
        f"yaw_gain {r.yaw_gain}, slip {r.slip} s; lidar mount_height {s.mount_height} m, rings {list(s.rings)}, "
        f"range noise {s.range_noise_std} m, dropout {s.dropout_prob}; row map voxel {m.voxel_size} m, "
        f"x [{m.x_min}, {m.x_min + m.x_length}] m, y [{m.y_min}, {m.y_min + m.y_length}] m, "
        f"z [{m.z_min}, {m.z_max}] m (scripts/upgrade_checkpoint.py writes the tree into it)",
        file=sys.stderr,
    )
    return world
