"""`evaluate_fields(..., physics="mujoco")` is the kinematic evaluation with MuJoCo's physics: the same
trials (fields, seeds, starts), the same controller calls and the same figures, in the same format."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from croprl.controllers import Controller
from croprl.evaluate.protocol import evaluate_fields as batched
from croprl.world import make_world
from croprl.world.field import FieldConfig

pytest.importorskip("mujoco")


def in_mujoco(controller, world, fields, **options):
    return batched(controller, world, fields, physics="mujoco", physics_options={"threads": 2}, **options)


WORLD = make_world("default")
FIELDS = {"straight": FieldConfig(amplitude=0.0), "curved": FieldConfig(frequency=2.2)}


class Blind(Controller):
    """Drives straight ahead whatever it senses: on a curved row it hits a stalk, at a place
    fixed by the field and the start alone."""

    def reset(self, num_envs, device):
        self.calls = 0

    def __call__(self, observation):
        self.calls += 1
        assert observation.row_maps.shape[1:] == (3, 30, 30)
        return torch.zeros(observation.row_maps.shape[0], 1)


class CentreLine(Controller):
    """A test controller that cheats: it steers from the true corridor geometry in the env's
    "privileged" observation (offset, heading error, centre line ahead), not from the LiDAR."""

    def reset(self, num_envs, device):
        pass

    def __call__(self, observation):
        state = observation.policy["privileged"].double()
        offset, heading_error = state[:, 0], torch.asin(state[:, 1].clamp(-1, 1))
        centre = torch.stack((-offset, state[:, 2], state[:, 3]), 1)  # the centre line 0, 0.5, 1 m ahead
        bend = (centre[:, 2] - 2 * centre[:, 1] + centre[:, 0]) / 0.25
        omega = 0.563 * (bend - 4.0 * offset - 2.5 * heading_error)
        return (omega / 1.2).clamp(-1, 1)[:, None].float()


def test_same_trials_and_format_as_the_batched_evaluation():
    ours = in_mujoco(Blind(), WORLD, FIELDS, trials=3, length=3.0, seed=5, record=True)
    theirs = batched(Blind(), WORLD, FIELDS, trials=3, length=3.0, seed=5, record=True)
    assert ours.keys() == theirs.keys()
    for name in FIELDS:
        a, b = ours[name], theirs[name]
        assert a.keys() == b.keys() == {"trials", "summary", "poses", "params", "seeds"}
        np.testing.assert_array_equal(a["params"], b["params"])  # the same field, trial for trial
        np.testing.assert_array_equal(a["seeds"], b["seeds"])
        np.testing.assert_array_equal(a["poses"][0], b["poses"][0])  # the same start
        for key in b["trials"]:
            assert a["trials"][key].shape == b["trials"][key].shape == (3,)
            assert a["summary"][key].keys() == b["summary"][key].keys()


def test_a_blind_robot_hits_the_stalk_croprl_says_it_hits():
    ours = in_mujoco(Blind(), WORLD, {"curved": FIELDS["curved"]}, trials=4, length=3.0, seed=1)["curved"]
    theirs = batched(Blind(), WORLD, {"curved": FIELDS["curved"]}, trials=4, length=3.0, seed=1)["curved"]
    assert not ours["trials"]["success"].any()
    # croprl tests contact every 11 mm of travel and stops before the touch; MuJoCo every 1 mm
    np.testing.assert_allclose(ours["trials"]["distance"], theirs["trials"]["distance"], atol=0.02)


def test_a_row_following_controller_reaches_the_end_of_the_row():
    fields = {"straight": FIELDS["straight"], "training": FieldConfig()}
    out = in_mujoco(CentreLine(), WORLD, fields, trials=2, length=5.0, seed=2)
    for name in fields:
        trials = out[name]["trials"]
        assert trials["success"].all(), name
        np.testing.assert_array_equal(trials["distance"], 5.0)
        # at 0.563 m/s, 5 m take 8.9 s (the step that ends past the row's end); the curve's path is longer
        assert ((trials["time"] >= 8.9) & (trials["time"] <= 9.3)).all(), trials["time"]
        assert ((trials["path_length"] > 5.0) & (trials["path_length"] < 5.3)).all()
        assert (trials["max_lateral"] < 0.15).all()


def test_bad_arguments_say_what_is_wrong():
    with pytest.raises(ValueError, match="at least one field"):
        in_mujoco(Blind(), WORLD, {}, trials=1, length=1.0)
    with pytest.raises(ValueError, match="at least one trial"):
        in_mujoco(Blind(), WORLD, FIELDS, trials=0, length=1.0)
