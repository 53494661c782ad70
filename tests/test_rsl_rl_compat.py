"""What an rsl-rl user expects of croprl: rsl-rl's own checkpoints evaluate with the world given, and
rsl-rl's options (its loggers, RND, observation normalization) pass through the presets, refused in
one line where they cannot run."""

from __future__ import annotations

import sys
import types
from importlib.machinery import ModuleSpec

import numpy as np
import pytest
import torch
import yaml
from rsl_rl.runners import OnPolicyRunner

from croprl.cli import main
from croprl.learn import presets
from croprl.policy.checkpoint import CheckpointError, load_checkpoint
from croprl.policy.controller import load_policy
from croprl.policy.rsl_rl_checkpoint import infer_inputs
from croprl.policy_io import PolicyInputs
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.world import make_world

TINY = ["--num-envs", "4", "--iterations", "2", "--name", "r"] + [
    arg
    for item in ("num_steps_per_env=4", "eval.interval=2", "eval.trials=1", "eval.length=2.0",
                 "actor.hidden_dims=[16]", "critic.hidden_dims=[16]", "final_eval.trials=0")
    for arg in ("--set", item)
]  # fmt: skip
RND = "algorithm.rnd_cfg={num_outputs: 8, predictor_hidden_dims: [16], target_hidden_dims: [16], weight: 0.5}"


def _train(tmp_path, *sets: str):
    extra = [arg for item in sets for arg in ("--set", item)]
    assert main(["train", "--runs-dir", str(tmp_path), *TINY, *extra]) == 0
    return next(tmp_path.iterdir())


# -- rsl-rl's own checkpoints -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def rsl_rl_model(tmp_path_factory):
    """model_0.pt as rsl-rl's OnPolicyRunner.save writes it, from an rsl-rl config as its users write one
    (log-std Gaussian, observation normalization), on a CropRowEnv of the default world; and its runner."""
    env = CropRowEnv(EnvConfig(num_envs=2, world=make_world("default")))
    train_cfg = {
        "num_steps_per_env": 4,
        "save_interval": 10,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {"class_name": "PPO"},
        "actor": {
            "class_name": "MLPModel", "hidden_dims": [32, 16], "activation": "elu", "obs_normalization": True,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.5, "std_type": "log"},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": [32, 16], "activation": "elu"},
    }  # fmt: skip
    runner = OnPolicyRunner(env, train_cfg, None, "cpu")
    # statistics that are not the identity's: the exported and evaluated actor must apply them
    runner.alg.get_policy().obs_normalizer.train()
    runner.alg.get_policy().update_normalization(env.get_observations())
    runner.current_learning_iteration = 7
    path = tmp_path_factory.mktemp("rsl_rl") / "model_7.pt"
    runner.save(str(path))
    return path, runner, env


def test_a_plain_rsl_rl_checkpoint_loads_with_the_world_given_and_acts_as_it_did(rsl_rl_model):
    path, runner, env = rsl_rl_model
    loaded = load_policy(path, world="default")
    assert loaded.inputs == PolicyInputs(make_world("default").row_map)  # 2700 numbers: 3 row maps of 30 x 30
    assert loaded.config["actor"]["hidden_dims"] == [32, 16] and loaded.config["actor"]["obs_normalization"]
    assert loaded.config["rsl_rl_checkpoint"] == {"iter": 7, "std_type": "log"} and loaded.world.name == "default"
    obs = env.get_observations()
    theirs = runner.alg.get_policy().eval()(obs)
    assert torch.equal(loaded.actor(obs), theirs) and loaded.actor.obs_normalizer.count > 0


def test_croprl_eval_takes_a_plain_rsl_rl_checkpoint_with_world(rsl_rl_model, tmp_path, capsys):
    path, *_ = rsl_rl_model
    out = tmp_path / "eval"
    argv = ["eval", "--policy", str(path), "--world", "default", "--trials", "2", "--length", "5",
            "--fields", "f=1.8,A=0.2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    assert "default world" in capsys.readouterr().out and (out / "sweep.csv").is_file()
    saved = yaml.safe_load((out / "sweep.yaml").read_text())
    assert saved["world"] == "default" and saved["controller"] == f"policy {path}" and saved["complete"]


def test_a_plain_rsl_rl_checkpoint_without_world_is_one_line(rsl_rl_model, tmp_path, capsys):
    path, *_ = rsl_rl_model
    with pytest.raises(CheckpointError, match="plain rsl-rl checkpoint .* --world is needed"):
        load_policy(path)
    assert main(["eval", "--policy", str(path), "--trials", "1", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "--world is needed" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "e").exists()


def test_a_plain_rsl_rl_checkpoint_in_a_world_of_other_row_maps_is_one_line_naming_both_sizes(
    rsl_rl_model, tmp_path, capsys
):
    path, *_ = rsl_rl_model
    tree = make_world("default").to_dict()
    tree["row_map"].update(x_length=2.0, y_min=-1.0, y_length=2.0)  # 20 x 20 cells: no count of them makes 2700
    coarse = tmp_path / "coarse.yaml"
    coarse.write_text(yaml.safe_dump(tree, sort_keys=False))
    assert main(["eval", "--policy", str(path), "--world", str(coarse), "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "reads 2700 numbers" in err and "observation is 1200 (3 row maps of 20 x 20 cells" in err
    assert len(err.strip().splitlines()) == 1


def test_what_an_actor_reads_is_inferred_from_its_input_width():
    world = make_world("default")
    rm, points = world.row_map, world.lidar.num_points
    assert infer_inputs(2700, world) == PolicyInputs(rm)
    assert infer_inputs(2701, world) == PolicyInputs(rm, last_command=True)
    assert infer_inputs(900, world) == PolicyInputs(rm, history=1)
    assert infer_inputs(3 * 3 * points, world) == PolicyInputs(rm, history=3, observation="points")
    with pytest.raises(CheckpointError, match="reads 2702 numbers"):
        infer_inputs(2702, world)


# -- rsl-rl's options through the presets ------------------------------------------------------------


@pytest.mark.parametrize(
    "override, message",
    [
        ("logger=wandb", "logger wandb needs the wandb package, which is not installed: pip install wandb"),
        ("logger=neptune", "logger neptune needs the neptune package, which is not installed: pip install neptune"),
        ("logger=mlflow", "logger must be one of tensorboard, wandb, neptune"),
        ("empirical_normalization=true", "rsl-rl 5 normalizes inside each model: set actor.obs_normalization"),
        ("wandb_project=rows", "set logger_project"),
        ("algorithm.class_name=Distillation", "croprl trains with rsl-rl's PPO only"),
        ("algorithm.rnd_cfg={num_outputs: 8}", "algorithm.rnd_cfg lacks predictor_hidden_dims, target_hidden_dims"),
        ("algorithm.rnd_cfg={num_outputs: 8, predictor_hidden_dims: [8], target_hidden_dims: [8]}", "lacks weight"),
        ("algorithm.rnd_cfg={num_outputs: 8, predictor_hidden_dims: [8], target_hidden_dims: [8], weight: 1,"
         " wieght: 1}",
         "unknown key(s) wieght"),
        ("algorithm.rnd_cfg={num_outputs: 8, predictor_hidden_dims: [8], target_hidden_dims: [8], num_states: 3}",
         "num_states is set by rsl-rl"),
        ("algorithm.rnd_cfg={num_outputs: 0, predictor_hidden_dims: [8], target_hidden_dims: [8], weight: 1}",
         "algorithm.rnd_cfg.num_outputs must be a whole number >= 1"),
        ("actor.obs_normalization=1", "actor.obs_normalization must be true or false"),
    ],
)
def test_an_rsl_rl_option_croprl_cannot_run_is_one_line_and_nothing_runs(tmp_path, capsys, override, message):
    if override.startswith("logger=") and override != "logger=mlflow":
        package = override.split("=")[1]
        if package in sys.modules or __import__("importlib").util.find_spec(package) is not None:
            pytest.skip(f"{package} is installed here")
    assert main(["train", "--runs-dir", str(tmp_path), "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


def test_the_presets_pass_rsl_rl_its_options():
    from croprl.policy.run_config import rsl_rl_config

    cfg = presets.resolve("cpu", {"logger": "tensorboard", "actor.obs_normalization": True})
    rsl = rsl_rl_config(cfg)
    assert rsl["logger"] == "tensorboard" and rsl["actor"]["obs_normalization"]
    assert not rsl["critic"]["obs_normalization"]
    assert rsl["algorithm"]["rnd_cfg"] is None
    cfg["logger"], cfg["logger_project"] = "wandb", "rows"  # rsl-rl's dict form, not its deprecated string
    assert rsl_rl_config(cfg)["logger"] == {"class_name": "rsl_rl.utils:WandbLogWriter", "project_name": "rows"}
    old = presets.resolve("cpu")
    for key in ("logger", "logger_project"):
        del old[key]
    del old["actor"]["obs_normalization"], old["critic"]["obs_normalization"], old["algorithm"]["rnd_cfg"]
    presets.validate(old)  # a config saved before these options trains as it did
    assert rsl_rl_config(old)["logger"] == "tensorboard" and not rsl_rl_config(old)["actor"]["obs_normalization"]


def test_a_wandb_logger_gets_rsl_rl_s_scalars_and_croprl_s_checkpoints(tmp_path, monkeypatch):
    """wandb is not installed here: a stand-in module records what rsl-rl's WandbLogWriter sends it."""
    import rsl_rl.utils.wandb_log_writer as writer

    calls = []
    fake = types.ModuleType("wandb")
    fake.__spec__ = ModuleSpec("wandb", None)
    fake.init = lambda **kwargs: calls.append(("init", kwargs))
    fake.log = lambda values, step=None: calls.append(("log", values, step))
    fake.save = lambda path, base_path=None: calls.append(("save", path))
    fake.finish = lambda: calls.append(("finish",))
    fake.config = types.SimpleNamespace(update=lambda values: calls.append(("config", sorted(values))))
    monkeypatch.setitem(sys.modules, "wandb", fake)
    monkeypatch.setattr(writer, "wandb", fake)
    run_dir = _train(tmp_path, "logger=wandb", "logger_project=rows")
    assert calls[0][0] == "init" and calls[0][1]["project"] == "rows" and calls[0][1]["name"] == run_dir.name
    logged = {tag for call in calls if call[0] == "log" for tag in call[1]}
    assert {"Train/mean_reward", "Loss/surrogate", "Eval/deterministic_distance", "Perf/total_env_steps"} <= logged
    saved = {call[1] for call in calls if call[0] == "save"}
    assert str(run_dir / "checkpoints" / "latest.pt") in saved and str(run_dir / "checkpoints" / "best.pt") in saved
    assert ("finish",) in calls and yaml.safe_load((run_dir / "config.yaml").read_text())["logger"] == "wandb"


def test_rnd_trains_saves_and_resumes_through_the_preset(tmp_path):
    from croprl.report.curves import read_scalars

    run_dir = _train(tmp_path, RND)
    latest = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    assert {"rnd_state_dict", "rnd_optimizer_state_dict"} <= set(latest)
    scalars = read_scalars(run_dir)
    assert scalars["Loss/rnd"][0] == [0, 1] and "Rnd/mean_intrinsic_reward" in scalars
    assert main(["train", "--resume", str(run_dir), "--iterations", "3"]) == 0
    resumed = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    assert resumed["iteration"] == 3
    predictor = "predictor.0.weight"
    assert not torch.equal(resumed["rnd_state_dict"][predictor], latest["rnd_state_dict"][predictor])


def test_observation_normalization_survives_the_checkpoint_export_and_evaluation(tmp_path, capsys):
    import onnxruntime

    from croprl.learn.export import export_policy

    run_dir = _train(tmp_path, "actor.obs_normalization=true", "critic.obs_normalization=true")
    loaded = load_policy(run_dir)
    normalizer = loaded.actor.obs_normalizer
    assert int(normalizer.count) == 2 * 4 * 4 and float(normalizer.std.min()) < 1.0  # 2 iterations of 4 x 4 steps
    onnx_path, _ = export_policy(run_dir)
    obs = np.random.default_rng(0).random((5, loaded.inputs.actor_size()), dtype=np.float32)
    session = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    (onnx_actions,) = session.run(None, {"obs": obs})
    from tensordict import TensorDict

    with torch.no_grad():
        actor_actions = loaded.actor(TensorDict({"policy": torch.from_numpy(obs)}, batch_size=[5])).numpy()
        unnormalized = loaded.actor.mlp(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(onnx_actions, actor_actions, atol=1e-5)
    assert not np.allclose(actor_actions, unnormalized, atol=1e-3)  # the normalizer is in both
    argv = ["eval", "--policy", str(run_dir), "--trials", "2", "--length", "5", "--fields", "f=1.8,A=0.2",
            "--actions", "deterministic", "--out", str(tmp_path / "eval")]  # fmt: skip
    assert main(argv) == 0 and (tmp_path / "eval" / "sweep.csv").is_file()


def test_resume_refuses_to_switch_observation_normalization_on_weights_without_it(tmp_path, capsys):
    run_dir = _train(tmp_path)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    cfg["actor"]["obs_normalization"] = True
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    capsys.readouterr()
    assert main(["train", "--resume", str(run_dir), "--iterations", "3", "--allow-config-change"]) == 2
    assert "actor.obs_normalization False -> True" in capsys.readouterr().err
