"""The Stable-Baselines3 adapter: SB3's same-step resets (exactly the Gymnasium adapter's episodes,
one step earlier), seeding, copies, the VecEnv methods, and a short PPO run that learns."""

from __future__ import annotations

from copy import deepcopy
from dataclasses import replace

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

from croprl.sim.gym_env import CropRowVectorEnv
from croprl.sim.threads import torch_threads
from croprl.world import make_world

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecMonitor  # noqa: E402

from croprl.sim.sb3 import CropRowSB3VecEnv  # noqa: E402
from croprl.world.field import FieldConfig

N = 4
# envs 0 and 1 turn into the plants, 2 and 3 drive straight: collisions (terminations) and time-outs
TURNS = np.array([[1.0], [-1.0], [0.0], [0.0]], np.float32)


def kwargs(time_limit: float = 2.0, world: str = "clean") -> dict:
    world = make_world(world)
    world.episode = replace(world.episode, time_limit=time_limit)
    return {"world": world, "fields": (FieldConfig(amplitude=0.0),)}


def test_it_is_an_sb3_vecenv():
    env = CropRowSB3VecEnv(num_envs=N, **kwargs())
    assert isinstance(env, VecEnv) and env.num_envs == N and env.render_mode is None
    assert env.observation_space.shape == (2700,) and env.action_space.shape == (1,)
    assert env.reset().shape == (N, 2700)
    assert env.get_attr("max_episode_length") == [20] * N and len(env.get_attr("dt", [1, 2])) == 2
    assert not env.has_attr("no_such_attribute")
    assert env.env_method("reseed", 3) == [None] * N
    env.set_attr("max_episode_length", 20)
    with pytest.raises(NotImplementedError, match="whole batch"):
        env.set_attr("max_episode_length", 10, indices=[0])
    with pytest.raises(NotImplementedError, match="whole batch"):
        env.env_method("reseed", 3, indices=0)
    assert env.env_is_wrapped(VecMonitor) == [False] * N
    env.set_options({"reset_mask": None})
    with pytest.raises(ValueError, match="no reset options"):
        env.reset()


def test_same_step_resets_are_the_gymnasium_episodes_one_step_earlier():
    """Side by side with the NEXT_STEP adapter, same seed and actions: up to the first episode end
    everything agrees; there SB3 returns the new episode's first observation (what Gymnasium returns a
    step later) and keeps the last one in terminal_observation; TimeLimit.truncated is Gymnasium's truncation."""
    sb3, gym = CropRowSB3VecEnv(num_envs=N, **kwargs()), CropRowVectorEnv(num_envs=N, **kwargs())
    sb3.seed(7)
    assert np.array_equal(sb3.reset(), gym.reset(seed=7)[0])
    for _ in range(30):
        obs, reward, done, infos = sb3.step(TURNS)
        gym_obs, gym_reward, terminated, truncated, _ = gym.step(TURNS)
        assert np.array_equal(done, terminated | truncated) and np.allclose(reward, gym_reward)
        assert [info["TimeLimit.truncated"] for info in infos] == truncated.tolist()
        if done.any():
            break
        assert np.array_equal(obs, gym_obs) and not any("terminal_observation" in info for info in infos)
    ended = np.flatnonzero(done)
    assert 0 < len(ended) < N  # a partial reset: the others' observations stay theirs
    for i in ended:
        assert np.array_equal(infos[i]["terminal_observation"], gym_obs[i])
    assert np.array_equal(obs[~done], gym_obs[~done])
    gym_obs, gym_reward, *_ = gym.step(TURNS)  # NEXT_STEP: the restart
    assert np.array_equal(obs[done], gym_obs[done]) and (gym_reward[done] == 0).all()
    # run on to see a time-out as well as collisions
    flags = set()
    for _ in range(40):
        _, _, done, infos = sb3.step(TURNS)
        flags |= {infos[i]["TimeLimit.truncated"] for i in np.flatnonzero(done)}
        assert all(("terminal_observation" in info) == d for info, d in zip(infos, done, strict=True))
    assert flags == {True, False}


def test_seed_replays_within_one_instance_and_returns_are_copies():
    env = CropRowSB3VecEnv(num_envs=N, **kwargs(world="default"))  # range noise and dropout

    def rollout(seed):
        env.seed(seed)
        out = [env.reset()]
        for _ in range(25):
            out.append(env.step(TURNS))
        return out

    first = deepcopy(rollout(3))
    again = rollout(3)
    assert any(step[2].any() for step in first[1:]), "no episode ended"
    assert data_equivalence(first, again, exact=True)
    history = env.env.history.numpy()
    last = again[-1]
    assert not np.shares_memory(last[0], history) and not np.shares_memory(last[0], again[-2][0])
    for step in again[1:]:
        for info in step[3]:
            if "terminal_observation" in info:
                assert not np.shares_memory(info["terminal_observation"], step[0])


def test_a_closed_env_raises():
    env = CropRowSB3VecEnv(num_envs=N, **kwargs())
    env.reset()
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(TURNS)
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


class EpisodeReturns(BaseCallback):
    """The returns (VecMonitor's) of the episodes that end in each rollout."""

    def __init__(self):
        super().__init__()
        self.rollouts: list[list[float]] = []

    def _on_rollout_start(self) -> None:
        self.rollouts.append([])

    def _on_step(self) -> bool:
        self.rollouts[-1] += [info["episode"]["r"] for info in self.locals["infos"] if "episode" in info]
        return True


def test_sb3_ppo_learns_to_drive_the_row():
    """8 robots, 3 s episodes on a straight clean row, 8 rollouts of 64 steps (4096 steps, ~5 s):
    PPO starts at random actions (return ~1; zero action, straight ahead, earns ~6.5) and its mean
    episode return at least doubles from the first two rollouts to the last two."""
    env = VecMonitor(CropRowSB3VecEnv(num_envs=8, **kwargs(time_limit=3.0)))
    returns = EpisodeReturns()
    with torch_threads(1):  # one thread: the same floating-point sums, the same run, on any machine
        model = PPO(
            "MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=4, learning_rate=1e-3, seed=0, device="cpu"
        )
        model.learn(8 * 64 * 8, callback=returns)
    means = [float(np.mean(r)) for r in returns.rollouts]
    assert len(means) == 8 and all(len(r) >= 10 for r in returns.rollouts)
    first, last = np.mean(means[:2]), np.mean(means[-2:])
    print(f"mean episode return per rollout: {np.round(means, 2).tolist()}")
    assert last >= 2 * first and last >= first + 1.0, means
