"""A Gymnasium `VectorEnv` over CropRowEnv, for CleanRL, skrl or any Gymnasium vector-env user.

NumPy in and out; autoreset mode NEXT_STEP (Gymnasium's default): the step on which an episode ends
returns its final observation, and the next step resets that environment (its action is ignored)
and returns the new episode's first observation with reward 0. (Stable-Baselines3 resets on the same
step instead: `croprl.sim.sb3`.)

The contract it keeps: `reset(seed=s)` replays the same observations and rewards within one
instance; nothing returned shares memory with the simulator or with an earlier return; episode
statistics sit under `croprl_episode`, so Gymnasium's `RecordEpisodeStatistics` can write `episode`;
`reset(options={"reset_mask": m})` resets only the environments in m; a closed env raises.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from croprl.config_spec import SEED, check_value
from croprl.sim.env import CropRowEnv, EnvConfig

EPISODE_KEY = "croprl_episode"  # not "episode": that one is RecordEpisodeStatistics'


def training_env(num_envs: int, **env_kwargs) -> CropRowEnv:
    """A training-mode CropRowEnv whose finished environments wait (frozen) until the adapter resets
    them: only then is an episode's last observation scanned before its successor's first."""
    cfg = EnvConfig(num_envs=num_envs, autoreset=False, **env_kwargs)
    if cfg.mode != "train":
        raise ValueError("the NumPy adapters wrap training-mode environments (mode='train')")
    return CropRowEnv(cfg)


def single_spaces(env: CropRowEnv) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation, action) space of one environment of `env`."""
    size = env.get_observations()["policy"].shape[1]
    low = np.full(size, 0.0 if env.cfg.observation == "row_map" else -1.0, dtype=np.float32)
    if env.cfg.last_command:
        low[-1] = -1.0  # the last action, clipped to [-1, 1]
    return gym.spaces.Box(low, 1.0, (size,), np.float32), gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def to_numpy(tensor: torch.Tensor) -> np.ndarray:
    """A NumPy copy: on the CPU `.numpy()` alone shares the env's buffer, so a write by the user would
    reach the frame history and the next observation."""
    return tensor.detach().cpu().numpy().copy()


def transition(env: CropRowEnv, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step of `env`: (observations, rewards float64, terminated, truncated), NumPy copies."""
    actions = np.asarray(actions, dtype=np.float32).reshape(env.num_envs, 1)
    obs, reward, dones, extras = env.step(torch.from_numpy(actions))
    truncated = to_numpy(extras["time_outs"])
    terminated = to_numpy(dones) & ~truncated
    return to_numpy(obs["policy"]), to_numpy(reward).astype(np.float64), terminated, truncated


def reset_mask_of(options: dict | None, num_envs: int) -> np.ndarray | None:
    """The validated `reset_mask` of reset's options (None: reset all), as Gymnasium's vector envs check it."""
    options = options or {}
    unknown = set(options) - {"reset_mask"}
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; the one option is 'reset_mask'")
    mask = options.get("reset_mask")
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise TypeError(f"options['reset_mask'] must be a NumPy bool array, got {type(mask).__name__}")
    if mask.shape != (num_envs,):
        raise ValueError(f"options['reset_mask'] must have shape ({num_envs},), got {mask.shape}")
    if not mask.any():
        raise ValueError("options['reset_mask'] must select at least one environment")
    return mask.copy()


class CropRowVectorEnv(gym.vector.VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, **env_kwargs):
        self.env = training_env(num_envs, **env_kwargs)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = single_spaces(self.env)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._episode_return = np.zeros(num_envs)
        self._episode_length = np.zeros(num_envs, dtype=np.int64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every environment, or those of `options["reset_mask"]` (the others keep their state and
        observation). `seed` reseeds the whole batch's streams: CropRowEnv draws every environment from one."""
        self._check_open()
        if seed is not None:
            check_value("reset: seed", seed, SEED)
        mask = reset_mask_of(options, self.num_envs)  # read, not popped: a wrapper above reads it too
        super().reset(seed=seed)
        if seed is not None:
            self.env.reseed(seed)
        if mask is None:
            obs = self.env.reset()
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            obs = self.env.reset_envs(torch.from_numpy(np.flatnonzero(mask)))
        self._needs_reset[mask] = False
        self._episode_return[mask] = 0.0
        self._episode_length[mask] = 0
        return to_numpy(obs["policy"]), {}

    def step(self, actions):
        self._check_open()
        restart = self._needs_reset.copy()
        # finished environments are frozen in the env: this step moves only the live ones
        obs, reward, terminated, truncated = transition(self.env, actions)
        if restart.any():
            obs = to_numpy(self.env.reset_envs(torch.from_numpy(np.flatnonzero(restart)))["policy"])
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
            self._episode_return[restart] = 0.0
            self._episode_length[restart] = 0
        live = ~restart
        self._episode_return[live] += reward[live]
        self._episode_length[live] += 1
        done = (terminated | truncated) & live
        infos = {}
        if done.any():
            infos[EPISODE_KEY] = {
                "r": np.where(done, self._episode_return, 0.0),
                "l": np.where(done, self._episode_length, 0),
            }
            infos[f"_{EPISODE_KEY}"] = done.copy()
        self._needs_reset = done
        return obs, reward, terminated & live, truncated & live, infos

    def _check_open(self):
        if self.closed:
            raise gym.error.ClosedEnvironmentError("CropRowVectorEnv is closed")

    def close_extras(self, **kwargs):
        self.env.close()
