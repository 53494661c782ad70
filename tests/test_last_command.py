"""An actor that reads its last action (`env.last_command`): the same input in training, in
evaluation, in the exported graph and on the robot."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from croprl.deploy.config import DeployConfig, DeployConfigError
from croprl.deploy.follower import RowFollower
from croprl.deploy.recordings import read_scans
from croprl.evaluate.protocol import evaluation_env, rollout
from croprl.learn import presets
from croprl.learn.export import export_policy
from croprl.learn.random_policy import small_checkpoint
from croprl.learn.symmetry import mirror
from croprl.policy.controller import PolicyController, load_policy
from croprl.policy.run_config import build_actor, inputs_of, make_env, observation_size
from croprl.policy_io import actor_input, omega_of_action
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.sim2robot.parity import compare, record_sim
from croprl.world import make_world


def _cfg(last_command: bool = True, **overrides) -> dict:
    return presets.resolve("cpu", {"env.num_envs": 4, "env.last_command": last_command, **overrides})


def test_the_training_observation_ends_in_the_last_action_clipped_and_0_after_a_reset():
    cfg = _cfg()
    assert observation_size(cfg) == 3 * 30 * 30 + 1 == observation_size(_cfg(False)) + 1
    env = make_env(cfg)
    obs = env.reset()
    assert obs["policy"].shape == (4, 2701) and (obs["policy"][:, -1] == 0).all()
    obs, *_ = env.step(torch.tensor([[0.5], [-0.25], [2.0], [-7.0]]))
    torch.testing.assert_close(obs["policy"][:, -1], torch.tensor([0.5, -0.25, 1.0, -1.0]))
    env.reset_envs(torch.tensor([1]))
    assert env.get_observations()["policy"][1, -1] == 0  # a new episode starts at rest


def test_evaluation_hands_the_actor_what_training_would_have():
    """Evaluation's env is built from the controller's inputs, so the last action is appended where
    training appends it (the env): the actor reads its maps, then the action it chose a step before
    (0 at the start), clipped."""
    cfg = _cfg()
    torch.manual_seed(0)
    actor = build_actor(cfg).eval()
    controller = PolicyController.for_run(actor, cfg, sampled=True, seed=2)
    assert controller.inputs == inputs_of(cfg) and controller.inputs.last_command
    env, _ = evaluation_env(controller, make_world("default"), {"f": make_world("default").field}, 3, 10.0, 5)
    assert env.inputs == controller.inputs
    seen = []
    actor.register_forward_pre_hook(lambda module, args: seen.append(args[0]["policy"].clone()))
    steps = list(rollout(env, controller, max_steps=12))
    assert len(seen) == len(steps) == 12 and seen[0].shape == (3, 2701) and (seen[0][:, -1] == 0).all()
    for step, got in zip(steps, seen, strict=True):
        assert torch.equal(got[:, :-1], actor_input(step.observation.row_maps))  # the maps, oldest first
    for before, now in zip(steps, seen[1:], strict=False):
        assert torch.equal(now[:, -1], before.actions.reshape(-1).clip(-1.0, 1.0))  # bit for bit
    assert any((got[:, -1] != 0).any() for got in seen[1:])  # the actions did reach the input


def test_a_controller_handed_observations_without_its_last_action_says_so():
    actor = build_actor(_cfg()).eval()
    maps_only = CropRowEnv(EnvConfig(num_envs=2, world=make_world("default"), mode="eval"))
    controller = PolicyController.for_run(actor, _cfg(), sampled=False)
    reads = r"reads 2701 numbers \(3 row maps and its last action\), the observation holds 2700"
    with pytest.raises(ValueError, match=reads):
        controller(maps_only.get_observations())


def test_the_mirror_mirrors_the_maps_and_negates_the_last_action():
    env = make_env(_cfg())
    obs = env.reset()
    obs, *_ = env.step(torch.tensor([[0.5], [-0.25], [0.1], [0.0]]))
    both, _ = mirror(env, obs)
    twice, _ = mirror(env, both[4:])
    torch.testing.assert_close(both[4:]["policy"][:, -1], -obs["policy"][:, -1])
    torch.testing.assert_close(twice[4:]["policy"], obs["policy"])


def test_the_config_key_must_be_true_or_false():
    with pytest.raises(ValueError, match="env.last_command must be true or false"):
        _cfg("yes")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("last-command")
    checkpoint = small_checkpoint(root / "policy.pt", seed=3, field={"amplitude": 0.0}, last_command=True)
    onnx_path, json_path = export_policy(checkpoint, root / "export")
    return checkpoint, onnx_path, json_path, root


def test_the_export_says_the_policy_reads_its_last_action(exported):
    checkpoint, _, json_path, _ = exported
    config = DeployConfig.read(json_path)
    assert load_policy(checkpoint).inputs.last_command and config.last_command
    assert config.inputs == load_policy(checkpoint).inputs  # the robot reads what the simulator's policy read
    assert config.observation_size == 2701


def test_the_robot_replays_the_simulators_commands_with_the_last_action_fed_back(exported):
    checkpoint, onnx_path, _, root = exported
    record = record_sim(checkpoint, root / "bag", scans=25)
    result = compare(record, onnx_path)
    assert result["scans"] >= 10 and result["stops"] == 0
    assert result["identical_row_maps"] == result["scans"]
    assert result["max_abs_delta_omega"] < 1e-5
    # on the robot, each scan's input is its history, then the action it chose for the scan before
    follower, previous, differs = RowFollower(onnx_path), 0.0, 0
    for scan in list(read_scans(record.bag))[:8]:
        command = follower.step(scan.cloud, stamp=scan.stamp)
        fed_back, at_rest = (float(follower.act(actor_input(follower.history[None], np.array([a])))[0, 0])
                             for a in (previous, 0.0))
        assert command.omega == pytest.approx(float(omega_of_action(fed_back, 1.2)), abs=1e-9)
        differs += fed_back != at_rest
        previous = follower.last_action
    assert differs >= 7  # every scan after the first: the fed-back action changes what it commands


def test_a_json_whose_width_does_not_fit_its_last_action_is_refused(exported, tmp_path):
    _, _, json_path, _ = exported
    body = json.loads(json_path.read_text())
    for last_command, size, match in ((False, 2701, "= 2700"), (True, 2700, r"\+ 1 \(the last action\) = 2701"),
                                      ("yes", 2701, "last_command must be true or false")):
        with pytest.raises(DeployConfigError, match=match):
            DeployConfig.from_dict({**body, "last_command": last_command, "observation_size": size})
    older = {key: value for key, value in body.items() if key != "last_command"}
    assert not DeployConfig.from_dict({**older, "observation_size": 2700}).last_command  # JSON from before it
