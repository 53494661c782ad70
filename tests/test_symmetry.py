"""The task's left-right mirror (croprl.learn.symmetry) and the centring term of the reward."""

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict

from croprl.learn.symmetry import mirror, mirror_row_maps
from croprl.policy_io import PolicyInputs
from croprl.sim import field as F
from croprl.sim.env import PRIVILEGED_MIRROR, CropRowEnv, EnvConfig
from croprl.sim.perception import Perception
from croprl.world import RewardConfig, make_world


def mirrored_pair_world():
    """Straight rows of identical bare stalks, a noise-free sensor: a scene that is its own mirror
    image about the centre line, up to the stalks' random radii."""
    world = make_world("clean")
    bare = replace(world.field, amplitude=0.0, frequency=0.0, jitter=0.0, radius_min=0.015, radius_max=0.015)
    return replace(world, field=bare)


def test_the_mirror_of_a_row_map_is_the_row_map_seen_from_the_mirrored_pose():
    world = mirrored_pair_world()
    g = torch.Generator().manual_seed(0)
    params = F.sample_params([world.field], torch.arange(4), g).repeat(2, 1)
    seeds = F.sample_seeds([world.field], torch.arange(4), g).repeat(2)
    poses = torch.tensor([[5.0, 0.06, 0.12], [9.3, -0.1, -0.2], [20.0, 0.0, 0.3], [31.7, 0.11, 0.0]],
                         dtype=torch.float64)
    mirrored_poses = poses * torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)
    perception = Perception(world, 8, seed=0)
    perception.begin(params, seeds, torch.cat([poses, mirrored_poses]))
    maps = perception.history.latest  # (8, 30, 30)
    assert maps[:4].sum() > 100  # the rows are in view
    flipped = mirror_row_maps(maps[4:].flatten(1), world.row_map.shape).reshape(maps[4:].shape)
    # a cell whose border a stalk's edge straddles may differ by a ray: the rest agree exactly
    agree = (flipped == maps[:4]).double().mean()
    assert agree > 0.995, f"only {agree:.2%} of cells agree"


def test_mirror_appends_each_observation_and_action_mirrored_and_twice_is_the_identity():
    env = CropRowEnv(EnvConfig(num_envs=3, world=make_world("default")))
    obs = env.get_observations()
    actions = torch.tensor([[0.3], [-0.7], [0.0]])
    both, both_actions = mirror(env, obs, actions)
    assert both.batch_size[0] == 6 and both_actions.shape == (6, 1)
    assert torch.equal(both[:3]["policy"], obs["policy"])
    torch.testing.assert_close(both_actions[3:], -actions)
    privileged = obs["privileged"]
    torch.testing.assert_close(both[3:]["privileged"], privileged * torch.tensor(PRIVILEGED_MIRROR))
    assert torch.equal(both[3:]["privileged"][:, -1], privileged[:, -1])  # the half row spacing stays
    again, _ = mirror(env, both[3:], None)
    assert torch.equal(again[3:]["policy"], obs["policy"])
    maps = both[3:]["policy"].reshape(3, env.inputs.history, 30, 30)
    assert torch.equal(maps[..., 0], obs["policy"].reshape(3, env.inputs.history, 30, 30)[..., -1])
    env.close()


def test_mirror_refuses_what_it_cannot_mirror():
    world = make_world("default")
    env = CropRowEnv(EnvConfig(num_envs=2, world=world, inputs=PolicyInputs(world.row_map, observation="points")))
    with pytest.raises(ValueError, match="row-map observations"):
        mirror(env, env.get_observations(), None)
    env.close()
    env = CropRowEnv(EnvConfig(num_envs=2, world=make_world("default")))
    extra = TensorDict({"policy": torch.zeros(2, 2700), "depth": torch.zeros(2, 4)}, batch_size=[2])
    with pytest.raises(ValueError, match="depth"):
        mirror(env, extra, None)
    env.close()


def test_the_centring_term_costs_the_squared_offset_in_half_row_spacings():
    """Two envs alike but for the centring weight: their rewards differ by exactly
    w * (lateral offset / (row_spacing / 2))^2 on every step, and by nothing without it."""
    weight = 0.5
    world = make_world("default")
    envs = [CropRowEnv(EnvConfig(num_envs=4, world=replace(world, reward=RewardConfig(centre_weight=w)),
                                 mode="eval", seed=3)) for w in (0.0, weight)]
    actions = torch.tensor([[0.4], [-0.4], [0.1], [0.0]])
    for _ in range(5):
        (_, plain, _, _), (_, centred, _, _) = (env.step(actions) for env in envs)
        x, y = envs[1].pose[:, 0], envs[1].pose[:, 1]
        params = envs[1].params
        offset = y - params[:, F.AMPLITUDE] * torch.sin(params[:, F.FREQUENCY] * x)
        expected = weight * (offset / (params[:, F.ROW_SPACING] / 2)) ** 2
        torch.testing.assert_close(plain - centred, expected.float(), rtol=1e-5, atol=1e-6)
        assert (expected > 0).all()
    for env in envs:
        env.close()


def test_a_negative_centring_weight_is_refused():
    with pytest.raises(ValueError, match="centre_weight"):
        RewardConfig(centre_weight=-0.1)
