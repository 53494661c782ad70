"""The Gymnasium adapter: spaces, NEXT_STEP autoreset, and Gymnasium's contract (the env checker's
checks that apply to a vector env, RecordEpisodeStatistics, reset_mask, close), and how Gymnasium's
users reach it: gym.make_vec, render() and RecordVideo, NumpyToTorch."""

from __future__ import annotations

from copy import deepcopy
from dataclasses import replace
from itertools import combinations
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import env_checker
from gymnasium.utils.passive_env_checker import data_shares_objects
from gymnasium.wrappers.vector import RecordEpisodeStatistics

from croprl.policy_io import PolicyInputs
from croprl.rowmap import RowMapConfig
from croprl.sim.gym_env import EPISODE_KEY, CropRowVectorEnv
from croprl.world import make_world
from croprl.world.field import FieldConfig

N = 4


def make(time_limit: float = 3.0, world: str = "clean", **kwargs) -> CropRowVectorEnv:
    """Short episodes (3 s: 30 steps) on a straight field."""
    world = make_world(world)
    world.episode = replace(world.episode, time_limit=time_limit)
    return CropRowVectorEnv(num_envs=N, world=world, fields=(FieldConfig(amplitude=0.0),), **kwargs)


def actions(steps: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.clip(rng.normal(0.0, 0.3, (N, 1)), -1, 1).astype(np.float32) for _ in range(steps)]


def rollout(env, seed: int, acts) -> list:
    """reset(seed) then a step per action: every value returned, deep-copied."""
    out = [deepcopy(env.reset(seed=seed))]
    out += [deepcopy(env.step(a)) for a in acts]
    return out


def test_a_few_hundred_steps_through_gymnasium():
    env = make()
    obs, info = env.reset(seed=3)
    assert obs.shape == (N, 2700) and obs.dtype == np.float32
    assert env.single_observation_space.contains(obs[0]) and env.action_space.shape == (N, 1)
    episodes, restarted = [], 0
    previous_done = np.zeros(N, bool)
    for action in actions(300):
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs in env.observation_space and reward.shape == (N,)
        # NEXT_STEP: an environment done on the previous step restarts now, with reward 0
        assert np.all(reward[previous_done] == 0.0) and not (terminated | truncated)[previous_done].any()
        restarted += previous_done.sum()
        previous_done = terminated | truncated
        assert "episode" not in info  # RecordEpisodeStatistics' key
        if EPISODE_KEY in info:
            assert np.array_equal(info[f"_{EPISODE_KEY}"], previous_done)
            episodes.extend(info[EPISODE_KEY]["l"][previous_done].tolist())
    assert restarted > 0 and episodes
    assert max(episodes) <= 30  # 3 s at 10 Hz


def test_an_actor_that_reads_its_last_action_gets_it_in_its_observation_space():
    env = make(inputs=PolicyInputs(RowMapConfig(), last_command=True))
    obs, _ = env.reset(seed=3)
    assert obs.shape == (N, 2701) and env.single_observation_space.low[-1] == -1.0
    obs, *_ = env.step(np.full((N, 1), -0.4, np.float32))
    assert obs in env.observation_space and np.allclose(obs[:, -1], -0.4)


def test_gymnasium_env_checker_reset_checks():
    """The env checker's reset checks take a vector env as they are (its step checks assume one env's
    scalars, so the two tests below are their vector form)."""
    env = make()
    env_checker.check_reset_return_type(env)
    env_checker.check_reset_options(env)
    env_checker.check_reset_seed_determinism(env)


def test_same_seed_same_observations_and_rewards_within_one_instance():
    """The default world (range noise, dropout) over 40 steps, an autoreset included: the second
    reset(seed=3) replays the first exactly, so the LiDAR noise streams restart with the seed."""
    env = make(world="default")
    acts = actions(40)
    first = rollout(env, 3, acts)
    other = rollout(env, 4, acts)
    again = rollout(env, 3, acts)
    assert any((step[2] | step[3]).any() for step in first[1:]), "no episode ended: the autoreset is not exercised"
    assert env_checker.data_equivalence(first, again, exact=True)
    assert not env_checker.data_equivalence(first[0][0], other[0][0])


def test_nothing_returned_aliases_the_env_or_an_earlier_return():
    env = make(time_limit=0.3)  # 3 steps: a NEXT_STEP restart within the calls compared
    calls = [env.reset(seed=5)]
    calls += [env.step(a)[::4] for a in actions(5)]  # (obs, info)
    for first, second in combinations(calls, 2):
        assert not data_shares_objects(first, second)
    assert not np.shares_memory(calls[-1][0], env.env.history.numpy())
    # a user writing into what they were given changes nothing the env returns next
    acts = actions(6)
    clean = rollout(env, 5, acts)
    obs, _ = env.reset(seed=5)
    written = [deepcopy(obs)]
    obs[:] = 7.0
    for a in acts:
        obs, reward, *_ = env.step(a)
        written.append(deepcopy(obs))
        obs[:] = 7.0
        reward[:] = 7.0
    assert env_checker.data_equivalence(written, [call[0] for call in clean], exact=True)


def test_record_episode_statistics_wraps_it():
    env = RecordEpisodeStatistics(make())
    env.reset(seed=1)
    ends = 0
    for action in actions(70):
        *_, info = env.step(action)
        if "episode" in info:
            done = info["_episode"]
            ends += done.sum()
            # the wrapper's NEXT_STEP bookkeeping agrees with ours
            assert np.array_equal(done, info[f"_{EPISODE_KEY}"])
            assert np.allclose(info["episode"]["r"][done], info[EPISODE_KEY]["r"][done])
            assert np.array_equal(info["episode"]["l"][done], info[EPISODE_KEY]["l"][done])
    assert ends >= N and len(env.return_queue) == ends and max(env.length_queue) <= 30


def test_reset_mask_resets_only_those_environments():
    env = RecordEpisodeStatistics(make())
    env.reset(seed=2)
    for action in actions(5):
        before, *_ = env.step(action)
    inner = env.unwrapped.env
    pose, length = inner.pose.clone(), inner.episode_length_buf.clone()
    mask = np.array([True, False, True, False])
    obs, info = env.reset(options={"reset_mask": mask})
    assert info == {}
    assert np.array_equal(obs[~mask], before[~mask])
    assert not np.array_equal(obs[mask], before[mask])
    assert (pose[~mask] == inner.pose[~mask]).all() and (inner.pose[mask] != pose[mask]).any()
    assert (inner.episode_length_buf[~mask] == length[~mask]).all() and (inner.episode_length_buf[mask] == 0).all()
    # the wrapper saw the mask too (the adapter reads the option, it does not pop it)
    assert np.array_equal(env.episode_lengths, np.where(mask, 0, 5))
    env.step(actions(1)[0])
    for bad, error in [(mask.tolist(), TypeError), (mask[:2], ValueError), (np.zeros(N, bool), ValueError)]:
        with pytest.raises(error):
            env.reset(options={"reset_mask": bad})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"typo": 1})


@pytest.mark.parametrize("seed", [2**64, 2**63, -1, 1.5, True, "3"])
def test_a_seed_the_field_hashing_cannot_take_is_refused_and_the_env_goes_on(seed):
    env = make()
    first, _ = env.reset(seed=2**63 - 1)  # the largest seed an int64 field seed holds
    with pytest.raises(ValueError, match=r"reset: seed must be a whole number in \[0, 2\*\*63\)"):
        env.reset(seed=seed)
    again, _ = env.reset(seed=2**63 - 1)
    assert np.array_equal(first, again)  # still usable: the same seed replays the same observations


def test_a_closed_env_raises():
    env = make()
    env.reset(seed=0)
    env.close()
    env.close()  # closing twice is fine
    with pytest.raises(gym.error.ClosedEnvironmentError):
        env.step(actions(1)[0])
    with pytest.raises(gym.error.ClosedEnvironmentError):
        env.reset()


# -- gym.make_vec, render, and Gymnasium's wrappers ----------------------------------------------


def test_make_vec_builds_it_in_a_world_with_a_preset_s_env_settings():
    envs = gym.make_vec("croprl/CropRow-v0", num_envs=3, world="clean", preset="no-history")
    assert isinstance(envs, CropRowVectorEnv) and envs.num_envs == 3 and envs.spec.id == "croprl/CropRow-v0"
    assert envs.env.world.name == "clean" and envs.single_observation_space.shape == (900,)  # tau = 1
    robust = gym.make_vec("croprl/CropRow-v0", num_envs=2, preset="robust", last_command=True)
    assert robust.env.world.name == "robust" and robust.single_observation_space.shape == (2701,)
    mine = make_world("clean")
    assert gym.make_vec("croprl/CropRow-v0", num_envs=1, world=mine).env.world == mine
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        gym.make_vec("croprl/CropRow-v0", preset="fast")
    with pytest.raises(ValueError, match="unknown world 'moon'"):
        gym.make_vec("croprl/CropRow-v0", world="moon")


def test_make_vec_s_module_prefix_imports_and_registers_it(tmp_path):
    import subprocess
    import sys

    code = (
        "import gymnasium as gym\n"
        "envs = gym.make_vec('croprl.sim.gym_env:croprl/CropRow-v0', num_envs=2, world='clean')\n"
        "print(envs.num_envs, envs.single_observation_space.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.splitlines()[-1] == "2 (2700,)", out.stderr


def test_render_draws_each_environment_s_top_view_as_rgb():
    env = make(render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] == 10
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == N and frames[0].shape == (288, 360, 3) and frames[0].dtype == np.uint8
    first = frames[0]
    for action in actions(5):
        env.step(action)
    later = env.render()
    assert np.array_equal(frames[0], first)  # a render is the state it was called in, whenever it is read
    assert not np.array_equal(later[0], first) and not np.array_equal(later[1], later[0])
    assert len(frames[-2:]) == 2 and np.array_equal(frames[-N], first)
    assert (first != 255).any(axis=2).mean() > 0.05  # stalks, hits, the robot and the axes: not a blank page


def test_render_without_a_render_mode_warns_and_a_wrong_one_is_refused():
    env = make()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match="render_mode must be None or one of rgb_array, got 'human'"):
        make(render_mode="human")


def test_record_video_records_env_0_s_first_episode(tmp_path, monkeypatch):
    """With MoviePy installed, an .mp4; without it a stand-in for its clip receives what would be written."""
    import importlib.util
    import sys
    import types

    from gymnasium.wrappers.vector import RecordVideo

    clips = []
    if importlib.util.find_spec("moviepy") is None:

        class ImageSequenceClip:
            def __init__(self, frames, fps):
                clips.append((np.array(frames), fps))

            def write_videofile(self, path, logger=None):
                Path(path).write_bytes(b"")

        for name in ("moviepy", "moviepy.video", "moviepy.video.io", "moviepy.video.io.ImageSequenceClip"):
            monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
        sys.modules["moviepy.video.io.ImageSequenceClip"].ImageSequenceClip = ImageSequenceClip
    env = make(render_mode="rgb_array")
    folder = tmp_path / "videos"
    recorded = RecordVideo(env, str(folder), record_first_only=True, episode_trigger=lambda episode: episode == 0)
    recorded.reset(seed=0)
    for action in actions(40):  # past env 0's first episode (at most 30 steps)
        recorded.step(action)
    recorded.close()
    assert [p.name for p in folder.iterdir()] == ["rl-video-episode-0.mp4"]
    if clips:
        ((frames, fps),) = clips
        assert fps == 10 and frames.dtype == np.uint8 and frames.shape[1:] == (288, 360, 3)  # even sides, for codecs
        assert 2 <= len(frames) <= 31 and not np.array_equal(frames[0], frames[-1])


def test_numpy_to_torch_wraps_it():
    import torch
    from gymnasium.wrappers.vector import NumpyToTorch

    env = NumpyToTorch(make())
    obs, _ = env.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.shape == (N, 2700)
    obs, reward, terminated, truncated, _ = env.step(torch.zeros(N, 1))
    assert isinstance(reward, torch.Tensor) and reward.shape == (N,) and terminated.dtype == torch.bool
