"""The frame history and action -> omega: one implementation for the simulator (PyTorch, batched) and
the robot (NumPy), held to the same tests."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

from croprl.policy_io import FrameHistory, actor_input, omega_of_action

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
    for path in (src / "sim2sim").glob("*.py"):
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
