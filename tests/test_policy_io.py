"""The frame history and action -> omega: one implementation for the simulator (PyTorch, batched) and
the robot (NumPy), held to the same tests."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

from croprl.policy_io import FrameHistory, PolicyInputs, actor_input, omega_of_action
from croprl.rowmap import RowMapConfig

BACKENDS = {
    "numpy": lambda a: np.asarray(a, dtype=np.float32),
    "torch": lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32)),
}


def _np(a):
    return a.numpy() if isinstance(a, torch.Tensor) else np.asarray(a)


@pytest.mark.parametrize("kind", BACKENDS)
def test_a_history_starts_as_its_first_frame_and_shifts_oldest_out(kind):
    make = BACKENDS[kind]
    frames = [make(np.full((2, 3, 3), k)) for k in range(5)]  # N = 2 robots, 3 x 3 maps
    history = FrameHistory.filled(frames[0], tau=3)
    assert history.tau == 3 and _np(history.frames).shape == (2, 3, 3, 3)
    assert (_np(history.frames) == 0).all()
    for k in range(1, 5):
        history.push(frames[k])
    assert [float(_np(history.frames)[0, t, 0, 0]) for t in range(3)] == [2.0, 3.0, 4.0]  # oldest first
    assert np.array_equal(_np(history.latest), _np(frames[4]))


@pytest.mark.parametrize("kind", BACKENDS)
def test_restarted_robots_begin_again_and_the_others_keep_their_history(kind):
    make = BACKENDS[kind]
    history = FrameHistory.filled(make(np.zeros((3, 2, 2))), tau=2)
    history.push(make(np.ones((3, 2, 2))), restart=[1])  # robot 1 begins a new episode with this frame
    got = _np(history.frames)
    assert got[0, 0].max() == 0 and got[0, 1].min() == 1  # shifted
    assert got[1].min() == 1  # filled with its first frame
    history.restart([2], make(np.full((1, 2, 2), 7)))
    assert _np(history.frames)[2].min() == 7 and _np(history.frames)[0, 1].min() == 1


@pytest.mark.parametrize("kind", BACKENDS)
def test_an_observation_handed_out_never_changes_under_its_reader(kind):
    make = BACKENDS[kind]
    history = FrameHistory.filled(make(np.zeros((1, 2, 2))), tau=2)
    seen = history.frames
    history.push(make(np.ones((1, 2, 2))))
    history.restart([0], make(np.full((1, 2, 2), 5)))
    assert _np(seen).max() == 0


def test_tau_must_be_a_whole_number():
    with pytest.raises(ValueError, match="tau"):
        FrameHistory.filled(np.zeros((1, 2, 2)), tau=0)


@pytest.mark.parametrize("kind", ["numpy", "torch", "float"])
def test_omega_is_the_clipped_action_times_omega_max(kind):
    actions = [-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0]
    if kind == "float":
        got = [float(omega_of_action(a, 1.2)) for a in actions]
    else:
        make = {"numpy": np.asarray, "torch": torch.tensor}[kind]
        got = _np(omega_of_action(make(actions, dtype=np.float64 if kind == "numpy" else torch.float64), 1.2))
    np.testing.assert_array_equal(got, [-1.2, -1.2, -0.3, 0.0, 0.6, 1.2, 1.2])


def test_the_robot_runtime_and_sim2sim_share_the_pipeline_instead_of_copying_it():
    """The follower uses policy_io (no history or omega of its own), and sim2sim reaches no private
    member of the env: MuJoCo is a physics backend behind the env's public interface."""
    src = Path(__file__).resolve().parents[1] / "src" / "croprl"
    follower = (src / "deploy" / "follower.py").read_text()
    assert "FrameHistory" in follower and "omega_of_action" in follower and "np.concatenate" not in follower
    mujoco = [*(src / "sim" / "physics" / "mujoco").glob("*.py"), src / "evaluate" / "sim2sim.py"]
    assert len(mujoco) > 2  # the folders moved once: a glob that matches nothing checks nothing
    for path in mujoco:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "env":
                assert not node.attr.startswith("_"), f"{path.name} reaches env.{node.attr}"


@pytest.mark.parametrize("kind", BACKENDS)
def test_the_actor_reads_the_history_flattened_then_its_last_action_clipped(kind):
    make = BACKENDS[kind]
    history = FrameHistory.filled(make(np.arange(8).reshape(2, 2, 2)), tau=2)  # N = 2 robots, 2 x 2 maps
    maps_only = _np(actor_input(history.frames))
    assert maps_only.shape == (2, 8) and list(maps_only[1]) == [4, 5, 6, 7, 4, 5, 6, 7]  # oldest first
    last = BACKENDS[kind](np.array([0.25, -3.0], dtype=np.float64))
    got = actor_input(history.frames, last)
    assert _np(got).dtype == np.float32  # the frames' dtype: what the actor and the ONNX graph take
    assert np.array_equal(_np(got)[:, :8], maps_only) and list(_np(got)[:, 8]) == [0.25, -1.0]
    with pytest.raises(ValueError, match="last_action holds 1 robots' actions, the frames 2"):
        actor_input(history.frames, last[:1])


def _inputs(**changes) -> PolicyInputs:
    return PolicyInputs(RowMapConfig(), **changes)


@pytest.mark.parametrize(
    ("changes", "refusal"),
    [
        ({"history": 0}, "PolicyInputs.history must be a whole number >= 1, got 0"),
        ({"history": 3.0}, "PolicyInputs.history must be a whole number"),  # a count written as a float
        ({"observation": "depth"}, "PolicyInputs.observation must be one of row_map, points, got 'depth'"),
        ({"last_command": "false"}, "PolicyInputs.last_command must be true or false"),
        ({"row_map": {"voxel_size": 0.1}}, "PolicyInputs.row_map must be a RowMapConfig"),
    ],
)
def test_what_a_policy_reads_is_checked_field_by_field(changes, refusal):
    with pytest.raises(ValueError, match=refusal):
        PolicyInputs(**{"row_map": RowMapConfig(), **changes})


def test_the_actor_input_size_is_the_inputs_own():
    assert _inputs().actor_size() == 3 * 30 * 30
    assert _inputs(history=1, last_command=True).actor_size() == 901
    assert PolicyInputs(RowMapConfig(x_length=2.0), history=2).actor_size() == 2 * 20 * 30
    assert _inputs(observation="points").actor_size(points_per_scan=7200) == 3 * 7200 * 3
    with pytest.raises(ValueError, match="points per scan"):
        _inputs(observation="points").actor_size()


@pytest.mark.parametrize("kind", BACKENDS)
def test_the_inputs_append_the_last_action_only_for_a_policy_that_reads_it(kind):
    frames = BACKENDS[kind](np.ones((2, 3, 30, 30)))
    last = BACKENDS[kind](np.array([0.5, -2.0]))
    assert _np(_inputs().actor_input(frames, last)).shape == (2, 2700)  # a maps-only policy ignores it
    reads = _inputs(last_command=True)
    assert list(_np(reads.actor_input(frames, last))[:, -1]) == [0.5, -1.0]
    with pytest.raises(ValueError, match="reads its last action"):
        reads.actor_input(frames)
    with pytest.raises(ValueError, match="reads 1 frames"):
        _inputs(history=1).actor_input(frames)


def test_the_inputs_round_trip_through_a_plain_dict():
    inputs = PolicyInputs(RowMapConfig(spacing_reference=0.7), history=2, last_command=True)
    body = inputs.to_dict()
    assert body["row_map"]["spacing_reference"] == 0.7 and body["history"] == 2
    assert PolicyInputs.from_dict(body) == inputs
    assert PolicyInputs.from_dict({"row_map": {}}) == PolicyInputs(RowMapConfig())  # the rest: defaults
    for bad, refusal in (
        ({**body, "tau": 3}, r"inputs.tau: unknown entry \(known: row_map, history, observation, last_command\)"),
        ({"history": 3}, "inputs.row_map: missing"),
        ({**body, "history": 0}, "inputs.history must be a whole number >= 1"),
        ({**body, "row_map": {"voxel_size": -0.1}}, "inputs.row_map.voxel_size must be a finite number > 0"),
    ):
        with pytest.raises(ValueError, match=refusal):
            PolicyInputs.from_dict(bad, where="inputs")


def test_a_runs_config_says_what_its_actor_reads_and_its_env_reads_it():
    from croprl.learn import presets
    from croprl.policy.run_config import inputs_of, make_env, observation_size, world_of

    cfg = presets.resolve("cpu", {"env.num_envs": 2, "env.history": 2, "env.last_command": True})
    inputs = inputs_of(cfg)
    assert inputs == PolicyInputs(world_of(cfg).row_map, history=2, observation="row_map", last_command=True)
    assert observation_size(cfg) == inputs.actor_size() == 1801
    env = make_env(cfg)
    assert env.inputs == inputs and env.get_observations()["policy"].shape == (2, 1801)
    older = {**cfg, "env": {k: v for k, v in cfg["env"].items() if k != "last_command"}}
    assert not inputs_of(older).last_command  # a config from before the key
    with pytest.raises(ValueError, match="config env.history must be a whole number >= 1, got 0"):
        inputs_of({**cfg, "env": {**cfg["env"], "history": 0}})


def test_the_contract_stays_numpy_only():
    """The robot imports policy_io (through its deploy config) without PyTorch."""
    import subprocess
    import sys

    code = "import sys, croprl.policy_io, croprl.deploy.config; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
