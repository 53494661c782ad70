"""Training presets as plain dicts (rsl-rl style), and their command-line overrides.

`paper` is Table 2 of the paper via rsl-rl PPO. The paper states nothing else, so every other value
is rsl-rl's usual one and is listed here: 24 steps per environment, 5 learning epochs, 4 mini-batches,
initial action std 1.0, ELU activations, max grad norm 1.0, clipped value loss, adam, 4096
environments ("batch 4096" read as the number of environments). `no-history` (tau = 1) and
`no-downsampling` (raw 7200-point scans) are the paper's ablations, otherwise identical. `cpu` is the
default: the fastest configuration found that still learns the paper's task on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import copy

from croprl import config_spec as spec

PAPER: dict = {
    "preset": "paper",
    "seed": 0,
    "device": "cpu",
    "iterations": 1500,
    # a built-in world's name or a world file: `resolve` puts the whole tree here. The default world's
    # field is the paper's training field (f = 1.8 rad/m, A = 0.20 m)
    "world": "default",
    # last_command: the actor also reads its last action (croprl's addition; the paper's actor reads maps)
    "env": {"num_envs": 4096, "history": 3, "observation": "row_map", "last_command": False},
    "num_steps_per_env": 24,
    "algorithm": {
        "class_name": "PPO",
        "clip_param": 0.2,
        "learning_rate": 1.0e-3,
        "gamma": 0.99,
        "lam": 0.95,
        "schedule": "adaptive",
        "desired_kl": 0.01,
        "entropy_coef": 0.005,
        "value_loss_coef": 1.0,
        "num_learning_epochs": 5,
        "num_mini_batches": 4,
        "max_grad_norm": 1.0,
        "use_clipped_value_loss": True,
        "use_mixed_precision": False,
        # None, or rsl-rl's symmetry extension's config (croprl.learn.symmetry: the task's left-right mirror)
        "symmetry_cfg": None,
        # None, or rsl-rl's random network distillation (an intrinsic reward for novel observations):
        # {num_outputs, predictor_hidden_dims, target_hidden_dims[, weight, weight_schedule, learning_rate,
        # activation, state_normalization, reward_normalization]}, passed to rsl-rl as given
        "rnd_cfg": None,
    },
    # obs_normalization: rsl-rl's running mean/std normalizer before the MLP (exported with the actor)
    "actor": {
        "hidden_dims": [512, 256, 128], "activation": "elu", "init_std": 1.0, "min_std": 0.0, "obs_normalization": False
    },
    "critic": {
        "hidden_dims": [512, 256, 128], "activation": "elu", "observation": "policy", "obs_normalization": False
    },
    "eval": {"interval": 10, "trials": 8, "length": 30.0},  # periodic evaluation on the training field
    "final_eval": {"trials": 15, "length": 100.0},  # after training: SPEC.md's protocol, straight and training field
    "save_interval": 50,
    "checkpoint_seconds": 120.0,  # s, also save checkpoints/latest.pt this often: a kill loses at most this
    "snapshot_interval": 0,  # > 0: keep the actor every this many iterations (time-to-quality measurements)
    # PyTorch's threads for training (the env step holds itself to one): "auto" is one on up to 2 usable
    # cores, where a second stalls whenever another process runs (croprl.sim.threads); a run's config.yaml
    # records the count it used. Results are bit-identical for one thread count
    "torch_threads": "auto",
    # None, or {"start": a world, "widen_until": fraction of the iterations[, "hold": ranges drawn
    # whole from the start]}: croprl.learn.curriculum
    "curriculum": None,
    # rsl-rl's logger: tensorboard, or wandb / neptune (TensorBoard files are written beside them too),
    # logging to the project logger_project
    "logger": "tensorboard",
    "logger_project": "croprl",
}


def _derive(base: dict, **changes) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


PRESETS: dict[str, dict] = {
    "paper": PAPER,
    "no-history": _derive(PAPER, preset="no-history", env={"history": 1}),
    # the raw observation is 3 x 21 600 numbers: 4096 environments of it do not fit a CPU's rollout
    # storage comfortably, so on CPU use --num-envs 256 (about 2 GB of storage)
    "no-downsampling": _derive(PAPER, preset="no-downsampling", env={"observation": "points"}),
    # cpu: 256 environments; an actor half the paper's width (the PPO update, not the simulator, bounds
    # CPU training); a lower initial action std (0.6: sampled actions drive well sooner); a floor on
    # the std (0.05); an asymmetric critic on the 10 privileged numbers. The actor still sees only
    # row maps. Measured in docs/training.md.
    "cpu": _derive(
        PAPER,
        preset="cpu",
        iterations=80,
        env={"num_envs": 256},
        actor={"hidden_dims": [256, 128], "init_std": 0.6, "min_std": 0.05},
        critic={"hidden_dims": [256, 128], "observation": "privileged"},
    ),
}
# robust: the cpu preset over the `robust` world's distribution (croprl.world.robust_world, whose reward
# also charges an action past the clip), widened from the default world by a curriculum over the first
# 55 % of the iterations, the best checkpoint chosen on 24 validation trials drawn from that
# distribution (never Table 3's fields). Sized to train in under 30 minutes on a 2-core CPU:
# docs/training.md.
PRESETS["robust"] = _derive(
    PRESETS["cpu"],
    preset="robust",
    world="robust",
    # a floor of 0.1 on the action std: at the cpu preset's 0.05 the runs that reached it early stopped
    # improving on the validation draws (docs/training.md, r12 and r16)
    actor={"min_std": 0.1},
    iterations=600,
    eval={"interval": 25, "trials": 24, "length": 30.0},
    snapshot_interval=50,
    # row spacing is drawn whole from the start: an MLP on row maps learns where its rows lie
    curriculum={"start": "default", "widen_until": 0.55, "hold": ["field.row_spacing"]},
)

DEFAULT_PRESET = "cpu"

# rsl-rl's loggers by croprl's name: the package each needs beyond the sim extra (None: none)
LOGGERS = {"tensorboard": None, "wandb": "wandb", "neptune": "neptune"}
# rsl-rl's random network distillation: the keys a config gives (rsl-rl adds num_states and obs_groups)
# weight is required: rsl-rl scales it by the env's step at the first step, without a default
RND_REQUIRED = ("num_outputs", "predictor_hidden_dims", "target_hidden_dims", "weight")
RND_OPTIONAL = ("activation", "state_normalization", "reward_normalization", "weight_schedule", "learning_rate")
# keys an rsl-rl user may reach for that croprl spells otherwise: the unknown-key error says where
RSL_RL_NAMES = {
    "empirical_normalization": "rsl-rl 5 normalizes inside each model: set actor.obs_normalization and "
    "critic.obs_normalization",
    "policy": "rsl-rl 5 configures the actor and the critic apart: set actor.* and critic.*",
    "wandb_project": "croprl names the project of either logger: set logger_project",
    "neptune_project": "croprl names the project of either logger: set logger_project",
}


def resolve(preset: str, overrides: dict | None = None, world: str | None = None) -> dict:
    """A preset with its whole world tree, in `world` (a built-in name or a world file) if given,
    then overrides given as {"dotted.key": value} (e.g. {"env.num_envs": 64, "world.robot.lag": 0.08}).

    Every key must exist (a misspelt one is an error, not a silent new value), and the world is
    validated and written out whole, so config.yaml holds every value the run used."""
    from croprl.world import load_world, world_from_dict

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    cfg = copy.deepcopy(PRESETS[preset])
    loaded = load_world(world or cfg["world"])
    cfg["world"] = loaded.to_dict()
    for dotted, value in (overrides or {}).items():
        node = cfg
        keys = dotted.split(".")
        for depth, key in enumerate(keys[:-1]):
            if not isinstance(node.get(key), dict):
                raise ValueError(f"unknown config key {dotted!r}: {'.'.join(keys[: depth + 1])} is not a section")
            node = node[key]
        if keys[-1] not in node:
            if keys[-1] in RSL_RL_NAMES:
                raise ValueError(f"unknown config key {dotted!r}: {RSL_RL_NAMES[keys[-1]]}")
            section = ".".join(keys[:-1]) or "the config"
            raise ValueError(f"unknown config key {dotted!r}; {section} has {', '.join(node)}")
        node[keys[-1]] = value
    _rederive_sensor(cfg["world"], loaded.lidar, overrides or {})
    cfg["world"] = world_from_dict(cfg["world"]).to_dict()
    validate(cfg)
    return cfg


def _rederive_sensor(world: dict, before, overrides: dict) -> None:
    """`world.lidar.model=os1-64` (or a new table or band) as a world file naming it would: the
    values the world took from its old sensor model (`before`, its LidarConfig) leave the tree, to
    come from the new one; the values the world chose itself, and those overridden, stay."""
    from croprl.world.lidar import rederived

    given = {key.split(".")[2]: value for key, value in overrides.items() if key.startswith("world.lidar.")}
    for name in rederived(before, given) if given else ():
        world["lidar"].pop(name, None)


# (dotted key, spec): a run's values, checked before anything is built, so a typo is one line naming
# the key, not a traceback after iteration 1 (croprl.config_spec: the world's dataclasses use the same)
_CHECKS = (
    # seed * 1000 + rank seeds torch's generators, which take nothing at or beyond 2**64
    ("seed", spec.whole(at_least=0, below=2**53)),
    ("iterations", spec.whole(at_least=1)),
    ("num_steps_per_env", spec.whole(at_least=1)),
    ("save_interval", spec.whole(at_least=1)),
    ("checkpoint_seconds", spec.number(above=0)),
    ("snapshot_interval", spec.whole(at_least=0)),
    ("env.num_envs", spec.whole(at_least=1)),
    ("env.history", spec.whole(at_least=1)),
    ("env.observation", spec.choice("row_map", "points")),
    ("env.last_command", spec.flag()),
    ("eval.interval", spec.whole(at_least=1)),
    ("eval.trials", spec.whole(at_least=1)),
    ("eval.length", spec.number(above=0)),
    ("final_eval.trials", spec.whole(at_least=0)),
    ("final_eval.length", spec.number(above=0)),
    ("algorithm.learning_rate", spec.number(above=0)),
    ("algorithm.clip_param", spec.number(above=0)),
    ("algorithm.gamma", spec.number(above=0, at_most=1)),
    ("algorithm.lam", spec.number(at_least=0, at_most=1)),
    ("algorithm.schedule", spec.choice("adaptive", "fixed")),
    ("algorithm.desired_kl", spec.number(above=0)),
    ("algorithm.entropy_coef", spec.number(at_least=0)),
    ("algorithm.value_loss_coef", spec.number(at_least=0)),
    ("algorithm.num_learning_epochs", spec.whole(at_least=1)),
    ("algorithm.num_mini_batches", spec.whole(at_least=1)),
    ("algorithm.max_grad_norm", spec.number(above=0)),
    ("algorithm.use_clipped_value_loss", spec.flag()),
    ("algorithm.use_mixed_precision", spec.flag()),
    ("actor.hidden_dims", spec.sequence(spec.whole(at_least=1, at_most=2**16), 1, 16)),
    ("actor.init_std", spec.number(above=0)),
    ("actor.min_std", spec.number(at_least=0)),
    ("critic.hidden_dims", spec.sequence(spec.whole(at_least=1, at_most=2**16), 1, 16)),
    ("critic.observation", spec.choice("policy", "privileged")),
    ("actor.obs_normalization", spec.flag()),
    ("critic.obs_normalization", spec.flag()),
    ("logger", spec.choice(*LOGGERS)),
    ("logger_project", spec.text()),
)
# keys a config saved before they existed lacks: absent, they take the preset's value
_ADDED_LATER = {
    "env.last_command": False,
    "actor.obs_normalization": False,
    "critic.obs_normalization": False,
    "logger": "tensorboard",
    "logger_project": "croprl",
}


_REQUIRED = object()


def _at(cfg: dict, dotted: str, default=_REQUIRED):
    node = cfg
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            if default is not _REQUIRED:
                return default
            raise ValueError(f"config: {dotted} is missing")
        node = node[key]
    return node


def validate(cfg: dict) -> None:
    """Refuse a training config that cannot run, naming the key (the world is checked by its dataclasses)."""
    for dotted, value_spec in _CHECKS:
        spec.check_value(f"config: {dotted}", _at(cfg, dotted, _ADDED_LATER.get(dotted, _REQUIRED)), value_spec)
    threads = cfg["torch_threads"]
    if threads != "auto" and not (isinstance(threads, int) and not isinstance(threads, bool) and threads >= 1):
        raise ValueError(f"config: torch_threads must be auto or a whole number >= 1, got {threads!r}")
    curriculum = cfg.get("curriculum")
    if curriculum is not None:
        if not isinstance(curriculum, dict) or not {"start", "widen_until"} <= set(curriculum) <= {
            "start", "widen_until", "hold"}:
            raise ValueError(f"config: curriculum must be null or {{start, widen_until[, hold]}}, got {curriculum!r}")
        until = curriculum["widen_until"]
        if not (isinstance(until, int | float) and not isinstance(until, bool) and 0 <= until <= 1):
            raise ValueError(f"config: curriculum.widen_until must be a fraction in [0, 1], got {until!r}")
        from croprl.learn.curriculum import check_hold
        from croprl.world import load_world, world_from_dict

        load_world(curriculum["start"])  # a bad name or file is one line here, not after the env is built
        check_hold(curriculum.get("hold", []), world_from_dict(cfg["world"]))
    device = cfg["device"]
    if not (isinstance(device, str) and (device == "cpu" or device == "cuda" or device.startswith("cuda:"))):
        raise ValueError(f"config: device must be cpu, cuda or cuda:N, got {device!r}")
    if cfg["algorithm"].get("class_name", "PPO") != "PPO":
        raise ValueError(
            f"config: algorithm.class_name must be PPO, got {cfg['algorithm']['class_name']!r}: croprl trains with "
            "rsl-rl's PPO only (its Distillation needs a trained teacher policy and a runner croprl does not have)"
        )
    check_rnd(cfg["algorithm"].get("rnd_cfg"))
    check_logger(_at(cfg, "logger", "tensorboard"))


def check_rnd(rnd) -> None:
    """rsl-rl's RND config: None, or the keys its RandomNetworkDistillation takes from a config."""
    if rnd is None:
        return
    if not isinstance(rnd, dict):
        raise ValueError(f"config: algorithm.rnd_cfg must be null or a mapping, got {rnd!r}")
    for key in ("num_states", "obs_groups"):
        if key in rnd:
            raise ValueError(f"config: algorithm.rnd_cfg.{key} is set by rsl-rl from the env's observations: drop it")
    missing = [key for key in RND_REQUIRED if key not in rnd]
    unknown = sorted(set(rnd) - set(RND_REQUIRED) - set(RND_OPTIONAL))
    if missing or unknown:
        problem = f"lacks {', '.join(missing)}" if missing else f"has unknown key(s) {', '.join(unknown)}"
        raise ValueError(
            f"config: algorithm.rnd_cfg {problem}; it takes {', '.join(RND_REQUIRED)} and optionally "
            f"{', '.join(RND_OPTIONAL)}"
        )
    dims = spec.sequence(spec.whole(at_least=-1, at_most=2**16), 1, 16)  # -1: as wide as the input (rsl-rl's)
    for key, value_spec in (
        ("num_outputs", spec.whole(at_least=1)),
        ("predictor_hidden_dims", dims),
        ("target_hidden_dims", dims),
        ("weight", spec.number(at_least=0)),
        ("learning_rate", spec.number(above=0)),
        ("state_normalization", spec.flag()),
        ("reward_normalization", spec.flag()),
    ):
        if key in rnd:
            spec.check_value(f"config: algorithm.rnd_cfg.{key}", rnd[key], value_spec)
            if value_spec is dims and 0 in rnd[key]:
                raise ValueError(f"config: algorithm.rnd_cfg.{key} holds a layer of width 0, got {rnd[key]!r}")
    schedule = rnd.get("weight_schedule")
    if schedule is not None and not (
        isinstance(schedule, dict) and schedule.get("mode") in ("constant", "step", "linear")
    ):
        raise ValueError(
            "config: algorithm.rnd_cfg.weight_schedule must be null or {mode: constant, step or linear, ...}, "
            f"got {schedule!r}"
        )


def check_logger(logger: str) -> None:
    """A wandb or neptune logger whose package is missing is one line now, not an ImportError at iteration 1."""
    package = LOGGERS[logger]
    if package is None:
        return
    import importlib.util

    try:
        found = importlib.util.find_spec(package) is not None
    except ValueError:  # in sys.modules without a spec: imported, so there
        found = True
    if not found:
        raise ValueError(f"config: logger {logger} needs the {package} package, which is not installed: "
                         f"pip install {package}")
    if logger == "neptune":
        import os

        unset = [name for name in ("NEPTUNE_API_TOKEN", "NEPTUNE_USERNAME") if not os.environ.get(name)]
        if unset:
            raise ValueError(f"config: logger neptune needs {' and '.join(unset)} set in the environment")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`croprl train`'s options: here, beside the presets they override, so that the parser needs no PyTorch."""
    parser.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS))
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    parser.add_argument(
        "--allow-config-change",
        action="store_true",
        help="with --resume: train on with an edited config.yaml (recorded in the run's config_changes.yaml)",
    )
    parser.add_argument("--num-envs", type=int)
    parser.add_argument("--iterations", type=int, help="total PPO iterations of the run")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--device")
    parser.add_argument("--world", help="a built-in world (default, clean, rough, robust) or a world file (.yaml)")
    parser.add_argument("--amplitude", type=float, help="m, training field amplitude")
    parser.add_argument("--frequency", type=float, help="rad/m, training field frequency")
    parser.add_argument("--name", help="run name (default: the preset's)")
    parser.add_argument("--runs-dir", default="runs")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config value, e.g. --set algorithm.entropy_coef=0.01",
    )
