"""A Stable-Baselines3 `VecEnv` over CropRowEnv (SB3 2.x takes no Gymnasium `VectorEnv`).

SB3's reset semantics, exactly: when an environment's episode ends at step t, step t already returns
the new episode's first observation; the last one is in `infos[i]["terminal_observation"]`, and
`infos[i]["TimeLimit.truncated"]` says whether the episode was cut by its time limit (or the end of
the row) rather than ended by a collision, so PPO bootstraps from the terminal observation. For
SB3's episode logs (`rollout/ep_rew_mean`), wrap it in `VecMonitor`.

The N robots are one batched simulator, not N objects: `get_attr` reads the batched CropRowEnv's
attribute (the same value for every index), `set_attr` and `env_method` act on the whole batch only,
and `seed(s)` seeds the batch's streams with s at the next reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

try:
    from stable_baselines3.common.vec_env import VecEnv
except ModuleNotFoundError as error:  # SB3 is a dev dependency, not the simulator's (docs/training.md)
    raise ModuleNotFoundError(
        'croprl.sim.sb3 needs Stable-Baselines3: pip install "croprl[dev]" (or stable-baselines3)', name=error.name
    ) from error

from croprl.sim.gym_env import single_spaces, to_numpy, training_env, transition


class CropRowSB3VecEnv(VecEnv):
    def __init__(self, num_envs: int = 8, **env_kwargs):
        self.env = training_env(num_envs, **env_kwargs)
        observation_space, action_space = single_spaces(self.env)
        self._actions: np.ndarray | None = None
        self.closed = False
        super().__init__(num_envs, observation_space, action_space)

    def reset(self) -> np.ndarray:
        self._check_open()
        if any(self._options):
            raise ValueError(f"CropRowSB3VecEnv takes no reset options, got {self._options[0]!r}")
        # one batched simulator, one seed: the env draws every environment from its own streams
        if self._seeds[0] is not None:
            self.env.reseed(self._seeds[0])
        obs = to_numpy(self.env.reset()["policy"])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._actions = None
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._check_open()
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self):
        self._check_open()
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        # the env freezes finished environments instead of resetting them, so this observation is
        # their last one; restarting them here puts the new episodes' first in its place
        obs, reward, terminated, truncated = transition(self.env, actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(t)} for t in truncated]
        if done.any():
            ids = np.flatnonzero(done)
            for i in ids:
                infos[i]["terminal_observation"] = obs[i].copy()
            obs = to_numpy(self.env.reset_envs(torch.from_numpy(ids))["policy"])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        if not self.closed:
            self.env.close()
            self.closed = True

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":  # SB3 asks at construction; the simulator does not render
            value = None
        else:
            value = getattr(self.env, attr_name)
        return [value] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._whole_batch(indices, "set_attr")
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        self._whole_batch(indices, "env_method")
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))  # no Gymnasium wrappers inside

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    def _whole_batch(self, indices, what: str) -> None:
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise NotImplementedError(
                f"CropRowSB3VecEnv.{what} acts on the whole batch (indices=None): its environments are one simulator"
            )

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("CropRowSB3VecEnv is closed")
