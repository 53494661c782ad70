"""The CUDA code path, run on the CPU: an env whose LiDAR uses the batched PyTorch caster steps
exactly like the env on the Numba kernel."""

import torch

from croprl.sim.env import CropRowEnv
from croprl.world.field import FieldConfig


def test_torch_lidar_backend_gives_the_same_rollout():
    fields = (FieldConfig(amplitude=0.0), FieldConfig(frequency=2.6))
    numba_env = CropRowEnv(num_envs=4, fields=fields, seed=7, lidar_backend="numba")
    torch_env = CropRowEnv(num_envs=4, fields=fields, seed=7, lidar_backend="torch")
    g = torch.Generator().manual_seed(0)
    assert torch.equal(numba_env.get_observations()["policy"], torch_env.get_observations()["policy"])
    for _ in range(15):
        action = 0.5 * torch.randn(4, 1, generator=g)
        obs_a, reward_a, done_a, _ = numba_env.step(action)
        obs_b, reward_b, done_b, _ = torch_env.step(action)
        assert torch.equal(obs_a["policy"], obs_b["policy"])
        assert torch.equal(reward_a, reward_b) and torch.equal(done_a, done_b)
        assert torch.equal(numba_env.pose, torch_env.pose)
